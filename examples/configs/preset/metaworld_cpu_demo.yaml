# @package _global_
# A short Meta-World run on a 2-core CPU (it selects env=metaworld): reach-v3 from
# pixels, the "tiny" model with TorchRL's stride-2 encoder, one env, a train ratio of 128 and a
# faster learning rate than the paper's. Rendering (about 8 frames/s here) dominates the time.
defaults:
  - cpu_pixels
  - override /env: metaworld
env:
  task: reach-v3
train:
  steps: 5000
  train_ratio: 128
eval:
  every: 2500
  episodes: 2
  final_episodes: 2        # 250 rendered steps, about 25 s an episode here: 10 would add over 3 minutes
  video_every: 1
logger:
  log_every: 1000
checkpoint:
  every: 5000
