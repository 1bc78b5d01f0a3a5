#!/usr/bin/env bash
# Prepared check for a CUDA GPU (at most ~12 minutes, every case under a timeout): seconds per learner
# update at the paper's 12M size for R2-Dreamer and Dreamer (eager fp32, bf16, compiled + CUDA graphs +
# bf16), R2-Dreamer with regionally compiled, CUDA-graphed cells (bf16), InfoNCE and DreamerPro against
# R2-Dreamer (eager bf16), and the whole training loop on walker_walk pixels (bench_train.py: frames/s,
# overhead and the learner's busy share with async collection, parallel envs, replay on the GPU and
# background evaluations). Writes JSON files into $OUT (or ./gpu_check).
# Usage on a machine with a CUDA GPU: bash benchmarks/gpu_check.sh
set -uo pipefail
cd "$(dirname "$0")/.."
OUT="${OUT:-gpu_check}"
mkdir -p "$OUT"
export MUJOCO_GL="${MUJOCO_GL:-egl}" OMP_NUM_THREADS="${OMP_NUM_THREADS:-4}"
python3 -m pip install -q "torch==2.13.0" >/dev/null 2>&1 || true
python3 -m pip install -q -e ".[dmc]" >"$OUT/pip.log" 2>&1 || echo "pip install failed (see $OUT/pip.log)"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.csv" 2>&1
cat "$OUT/gpu.csv"
run() {  # name, timeout seconds, command...
  local name=$1 limit=$2; shift 2
  echo "== $name"; timeout "$limit" "$@" --out "$OUT/$name.json" > "$OUT/$name.log" 2>&1
  echo "rc=$? $(tail -c 300 "$OUT/$name.log" | tr '\n' ' ')"
}
common=(benchmarks/bench_update.py --methods r2dreamer,dreamer --size 12M --batch 16 --length 64
        --horizon 15 --device cuda --threads 4 --rounds 5 --warmup 2)
run update_eager_fp32 90 python3 "${common[@]}"
run update_eager_bf16 90 python3 "${common[@]}" --amp bf16
run update_compiled_cudagraph_bf16 180 python3 "${common[@]}" --amp bf16 --compile --cudagraph
# Regional compile (issue 15): the per-step cells under torch.compile(mode="reduce-overhead"), i.e. each cell
# CUDA-graphed, r2dreamer only (compare update_eager_bf16); warmup_s / first_update_s in its JSON.
run update_regional_cudagraph_bf16 120 python3 "${common[@]/r2dreamer,dreamer/r2dreamer}" --amp bf16 \
  --compile regional --cudagraph --rounds 3
run update_baselines_bf16 90 python3 "${common[@]/r2dreamer,dreamer/r2dreamer,infonce,dreamerpro}" --amp bf16
# Issue 13's GPU target: the learner busy >= 90 % of wall time at paper settings (12M, 16 envs, ratio 512)
# with env.backend=parallel, async collection, replay on the GPU and evaluations in their own process.
run train_loop_async_parallel 150 python3 benchmarks/bench_train.py --size 12M --device cuda --replay-device cuda \
  --cases async:parallel:16 --frames 3000 --batch 16 --length 64 --train-ratio 512 --steps-per-collect 4 \
  --eval-background --learner-updates 10 --threads 4 --task walker_walk
