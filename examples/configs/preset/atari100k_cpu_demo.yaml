# @package _global_
# A short Atari run on a 2-core CPU (it selects env=atari100k): Breakout with the suite's settings
# (action repeat 4, max-pool, 64x64, no-op starts, no sticky actions), the "tiny" model with TorchRL's
# stride-2 encoder, a train ratio of 64 with 32-step slices and a faster learning rate than the paper's.
# Episodes are capped at 4,000 frames (1,000 agent steps): an evaluation policy that never presses FIRE
# would otherwise play Breakout's full 108,000 frames. It ends with 10 evaluation episodes and the random
# policy on the same seeds ("final return A +- s (n) vs random B +- s (n)"). Measured:
# benchmarks/results_atari.md.
defaults:
  - cpu_pixels
  - override /env: atari100k
env:
  task: atari_breakout
  time_limit: 4000
train:
  steps: 10000
  train_ratio: 64
eval:
  every: 5000
  episodes: 2
  final_episodes: 10
  random_baseline: true
  video_every: 1
logger:
  log_every: 2000
checkpoint:
  every: 10000
