# @package _global_
# Atari 100k from pixels with the R2-Dreamer authors' settings (their configs/env/atari100k.yaml and
# runs/atari.sh): the suite's own 108,000-frame episodes and action repeat 4 (env.time_limit and
# env.action_repeat unset), one training env, 410k frames (the authors' steps=4.1e5: the benchmark's 100k
# agent steps = 400k frames, plus 10k as for DMC's 1.01M), train ratio 128, the 200M model, 100 evaluation
# episodes (also at the end).
# It is GPU-sized: preset=atari100k adds device=cuda, preset=atari100k_cpu_demo is a short CPU run.
env:
  task: atari_pong         # any of torchrl_r2.envs.ATARI100K_TASKS ("atari_<ALE ROM id>")
  num_envs: 1
model:
  size: 200M
train:
  steps: 410000
  train_ratio: 128
eval:
  episodes: 100
  final_episodes: 100
hydra:
  run:
    dir: runs/atari100k/${env.task}/${model.method.name}/seed${seed}_${now:%Y%m%d-%H%M%S}
