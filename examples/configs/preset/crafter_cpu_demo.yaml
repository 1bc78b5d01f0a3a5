# @package _global_
# A short Crafter run on a 2-core CPU (it selects env=crafter): crafter_reward from pixels, the "tiny"
# model with TorchRL's stride-2 encoder, one env, 2000 frames at a train ratio of 32 instead of 512
# (125 updates) and a faster learning rate than the paper's. It ends with 10 evaluation episodes
# (achievement rates and Crafter score) and the random policy on the same seeds. Far too short to
# learn much: it shows the pipeline (benchmarks/results_crafter.md has its measured time).
defaults:
  - override /env: crafter
model:
  size: tiny
  encoder: torchrl
  lr: 3.0e-4
  warmup_updates: 50
train:
  steps: 2000
  batch_length: 32
  train_ratio: 32
  steps_per_collect: 16
  replay_capacity: 100000
eval:
  every: 1000
  episodes: 1
  random_baseline: true
  video_every: 0
logger:
  log_every: 1000
checkpoint:
  every: 2000
threads: 1
