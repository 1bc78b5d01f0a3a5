# @package _global_
# The authors' Crafter run (GPU-sized: the 200M model): env=crafter on CUDA, as preset=paper does for DMC.
defaults:
  - override /env: crafter
device: cuda
