# @package _global_
# A short real run on a 2-core CPU (about 15 minutes): pixel cartpole_swingup, the "tiny"
# model with TorchRL's stride-2 encoder (cheaper than the reference one), one env, a train
# ratio of 128 instead of 512 and a faster learning rate than the paper's.
env:
  task: cartpole_swingup
  num_envs: 1
model:
  size: tiny
  encoder: torchrl
  lr: 3.0e-4
  warmup_updates: 50
train:
  steps: 5000
  batch_size: 16
  batch_length: 32
  train_ratio: 128
  steps_per_collect: 16
  replay_capacity: 100000
eval:
  every: 2500
  episodes: 2
  video_every: 1
logger:
  log_every: 1000
checkpoint:
  every: 5000
threads: 1
