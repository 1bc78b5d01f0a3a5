# @package _global_
# A short Memory Maze run on a 2-core CPU (it selects env=memorymaze): memory_maze_9x9 from pixels,
# 250-step episodes instead of 1000 (a reset builds a new maze, about 1.2 s here), the "tiny" model with
# TorchRL's stride-2 encoder, a train ratio of 32 (125 updates) and a faster learning rate than the
# paper's. A step renders one frame (about 25 ms here). It only shows that the loop runs: 2000 steps are
# far too few to learn the task (the paper trains for 5.005e7). Measured: 706 s (123 updates) on the
# shared 2-core CPU under load 5-7 (benchmarks/results_memorymaze.md).
defaults:
  - cpu_pixels
  - override /env: memorymaze
env:
  time_limit: 250
train:
  steps: 2000
  train_ratio: 32
eval:
  every: 1000
  episodes: 1
  final_episodes: 2
  video_every: 1
logger:
  log_every: 500
checkpoint:
  every: 2000
