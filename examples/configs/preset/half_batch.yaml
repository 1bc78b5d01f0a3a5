# @package _global_
# The paper's "R2-Dreamer (half batch)" ablation: B = 8 sequences per update instead of 16
# (the train ratio is unchanged, so there are twice as many updates per environment step).
train:
  batch_size: 8
