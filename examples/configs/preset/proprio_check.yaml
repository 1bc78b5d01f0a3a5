# @package _global_
# A proprioceptive learning check on CPU: cartpole_swingup from the state vector,
# the "tiny" model, one env, a lower train ratio and a faster learning rate.
defaults:
  - cpu_base
env:
  task: cartpole_swingup
  from_pixels: false
train:
  steps: 30000
  train_ratio: 64
eval:
  every: 5000
  episodes: 5
logger:
  log_every: 2500
checkpoint:
  every: 10000
