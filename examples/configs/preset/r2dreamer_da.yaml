# @package _global_
# The paper's "R2-Dreamer + DA" ablation: every replay batch is randomly shifted (up to 3 pixels,
# replicate padding, one shift per sequence, as DreamerPro's views) before the update.
train:
  random_shift: 3
