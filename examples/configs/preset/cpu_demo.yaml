# @package _global_
# The main job: a short real R2-Dreamer run from pixels that learns on every seed measured (10 of
# 10). On 2 idle cores: 9.7 min on an AMD EPYC Zen 5 (AVX-512 with bf16, measured); about 13 on a
# Zen 3 and 25 on a Zen 1 (AVX2, float32, derived). Why each setting (measured in
# benchmarks/RESULTS.md, "The main job on every CPU" and "How many updates the main job needs"):
# - pixel cartpole_swingup: the DMC task a small model learns soonest from pixels;
# - one env, action repeat 4 (PlaNet's choice for cartpole; the paper uses 2): twice the task time
#   per rendered frame;
# - the "tiny" model with TorchRL's stride-2 encoder and 3x3 kernels, and 16x16 replayed
#   segments: on AVX2 in float32 the convolutions are half the update and run at the CPU's peak,
#   so only fewer FLOPs help; 3x3 instead of 5x5 and 16 instead of 32 steps per segment cut the
#   update from 1.68 s to 0.74 s (eager, one thread) with learning intact;
# - 30k frames at a train ratio of 64 (1,869 updates): at 15k frames (933 updates) the actor is
#   still close to random on about one seed in four and its mode, the evaluated policy, a fixed
#   push; twice the updates pass on every seed measured (benchmarks/RESULTS.md, "How many updates
#   the main job needs");
# - lr 3e-4 with a 50-update warm-up: the paper's 4e-5 learns nothing in 933 updates, 2e-4 less
#   than 3e-4;
# - train.mixed_precision stays "auto" (bf16 only where the CPU computes it natively: on AVX2 a
#   bf16 matmul is 35x slower than float32) and regional compilation of the learner's per-step
#   cells (faster than eager on both classes once compiled; 35-75 s of TorchInductor compile
#   on the first update, which needs the C++ compiler scripts/setup.sh installs;
#   train.compile=off runs eager);
# - collection in its own process (train.collection=async, the weights sent after every batch's
#   4 updates): the one training env renders on the second core while the learner trains on the
#   first, so the 7,500 training frames (50 ms each on the AVX2 machine) no longer add to the
#   learner's time; the collector renders with one llvmpipe thread, which leaves the learner alone;
# - env.shadow_size=512 instead of dm_control's 2048: the shadow map is most of a frame's cost on
#   Mesa's software renderer (cartpole 41 -> 25 ms a frame), and on a 64x64 frame a 512 map moves
#   shadow edges on about 0.4 pixels a frame.
# It ends with 10 evaluation episodes and the random policy on the same seeds, printed as
# "learned: final return A (se s, 10 episodes) vs random B (se s, 100 episodes), z Z, ..." or
# "not above random yet: ..." (the random policy on the state vector, no rendering, in a
# low-priority process while the run trains). A rendered evaluation episode costs about 7 s
# (a GIF 2.5 s more), so the evaluations during training are 1 episode at 0, 10k and 20k
# frames; the curve also shows every training episode's return.
defaults:
  - cpu_pixels
env:
  task: cartpole_swingup
  action_repeat: 4
  shadow_size: 512
model:
  cnn_kernel: 3
train:
  steps: 30000
  batch_length: 16
  train_ratio: 64
  collection: async
  weight_sync_every: 4
  compile: regional
eval:
  episodes: 1              # every 10k frames, the recipe's eval.every
  random_baseline: true
  video_every: 1           # frames 0, 10k, 20k and the final evaluation
logger:
  log_every: 1000
checkpoint:
  every: 5000
