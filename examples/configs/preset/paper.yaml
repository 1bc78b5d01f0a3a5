# @package _global_
# The paper's setting (GPU-sized): the defaults are the paper's (12M model, walker_walk, 1.01M frames,
# 16 envs, train ratio 512), so only the device differs, and the periodic evaluations (10 episodes of
# 500 rendered steps) run in their own process instead of stopping training.
device: cuda
eval:
  background: true
