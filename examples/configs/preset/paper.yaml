# @package _global_
# The paper's setting (GPU-sized): 12M model, walker_walk, 1.01M frames, 16 envs.
env:
  task: walker_walk
  num_envs: 16
model:
  size: 12M
train:
  steps: 1010000
device: cuda
