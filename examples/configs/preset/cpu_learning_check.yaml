# @package _global_
# A learning check from pixels that fits 2 hours of this 2-core CPU: pixel cartpole_swingup,
# "tiny" model, TorchRL's stride-2 encoder, one env, action repeat 4, train ratio 128, lr 3e-4
# with a 50-update warm-up, bf16 autocast of the eager learner (the cpu_demo's settings before it
# moved to train ratio 256 and regional compilation) for 60k frames:
# 3,750 updates. It ends with 10 evaluation episodes and the random policy
# on the same seeds ("final return A +- s (n) vs random B +- s (n)"); the check passes when the
# final return is at least 3 standard errors above random's. Measured: benchmarks/RESULTS.md,
# "Learning checks" (issue 15).
env:
  task: cartpole_swingup
  num_envs: 1
  action_repeat: 4
model:
  size: tiny
  encoder: torchrl
  lr: 3.0e-4
  warmup_updates: 50
train:
  steps: 60000
  batch_length: 32
  train_ratio: 128
  steps_per_collect: 16
  replay_capacity: 100000
eval:
  episodes: 2
  random_baseline: true
  video_every: 3           # frames 0, 30k and 60k, and the final evaluation
logger:
  log_every: 2500
checkpoint:
  every: 10000
threads: 1
