# @package _global_
# The CPU presets from pixels: cpu_base plus TorchRL's stride-2 image encoder (model.encoder=torchrl),
# about 4x fewer convolution FLOPs than the authors' stride-1 encoder with max-pooling.
defaults:
  - cpu_base
model:
  encoder: torchrl
