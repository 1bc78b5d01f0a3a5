# @package _global_
# What every CPU preset shares (included through `defaults: [cpu_base]` or `[cpu_pixels]`, which adds
# TorchRL's stride-2 encoder for pixels): the "tiny" model with lr 3e-4 and a 50-update warm-up (the
# paper's 4e-5 learns nothing in a few hundred updates), one training env, 16 agent steps per
# collection, 32-step replayed segments, 100k frames of replay and one torch thread. A preset that
# includes it states only what differs, and its own values win.
env:
  num_envs: 1
model:
  size: tiny
  lr: 3.0e-4
  warmup_updates: 50
train:
  batch_length: 32
  steps_per_collect: 16
  replay_capacity: 100000
threads: 1
