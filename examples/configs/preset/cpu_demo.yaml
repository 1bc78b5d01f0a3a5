# @package _global_
# A short real run on a 2-core CPU (about 15 minutes): pixel cartpole_balance, the "tiny"
# model, one env, a lower train ratio and a faster learning rate than the paper's.
env:
  task: cartpole_balance
  num_envs: 1
model:
  size: tiny
  lr: 3.0e-4
  warmup_updates: 50
train:
  steps: 10000
  batch_size: 8
  batch_length: 32
  train_ratio: 32
  steps_per_collect: 16
  replay_capacity: 100000
eval:
  every: 5000
  episodes: 3
  video_every: 1
logger:
  log_every: 1000
checkpoint:
  every: 5000
threads: 1
