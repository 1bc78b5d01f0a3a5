# @package _global_
# A short Crafter run on a 2-core CPU (it selects env=crafter): crafter_reward from pixels, the "tiny"
# model with TorchRL's stride-2 encoder, one env, 2000 frames at a train ratio of 32 instead of 512
# (125 updates) and a faster learning rate than the paper's. It ends with 10 evaluation episodes
# (achievement rates and Crafter score) and the random policy on the same seeds. Far too short to
# learn much: it shows the pipeline (benchmarks/results_crafter.md has its measured time).
defaults:
  - cpu_pixels
  - override /env: crafter
train:
  steps: 2000
  train_ratio: 32
eval:
  every: 1000
  episodes: 1
  random_baseline: true
  video_every: 0
logger:
  log_every: 1000
checkpoint:
  every: 2000
