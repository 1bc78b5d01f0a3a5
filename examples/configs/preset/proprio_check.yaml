# @package _global_
# A proprioceptive learning check on CPU: cartpole_swingup from the state vector,
# the "tiny" model, one env, a lower train ratio and a faster learning rate.
env:
  task: cartpole_swingup
  from_pixels: false
  num_envs: 1
model:
  size: tiny
  lr: 3.0e-4
  warmup_updates: 50
train:
  steps: 30000
  batch_length: 32
  train_ratio: 64
  steps_per_collect: 16
  replay_capacity: 100000
eval:
  every: 5000
  episodes: 5
logger:
  log_every: 2500
checkpoint:
  every: 10000
threads: 1
