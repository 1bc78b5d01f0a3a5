# @package _global_
# The authors' Atari 100k setting (it selects env=atari100k: 200M model, 410k frames, train ratio 128,
# one env, 100 evaluation episodes) on a GPU.
defaults:
  - override /env: atari100k
device: cuda
