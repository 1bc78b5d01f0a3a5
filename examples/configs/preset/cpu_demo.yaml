# @package _global_
# A short real run on a 2-core CPU (measured in benchmarks/RESULTS.md, "Learning checks" and issue 15):
# pixel cartpole_swingup with the "tiny" model and TorchRL's stride-2 encoder (cheaper than the
# reference one), one env, action repeat 4 (PlaNet's choice for cartpole; the paper uses 2),
# a train ratio of 256 instead of 512 (1,233 updates), a faster learning rate than the paper's, a
# bf16 autocast of the learner's forward pass and regional compilation of the learner's per-step
# cells (about 30 s of TorchInductor compile on the first update; needs a C++ compiler, which
# scripts/setup.sh installs; train.compile=off runs eager, train.train_ratio=128 halves the updates).
# It ends with 10 evaluation episodes and the random policy on the same seeds, printed as
# "final return A +- s (n) vs random B +- s (n)". A rendered evaluation episode costs 5-6 s
# of CPU (a GIF 2.5 s), so the evaluations during training are 1 episode at 0 and 5k frames.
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
  steps: 10000
  batch_length: 32
  train_ratio: 256
  steps_per_collect: 16
  replay_capacity: 100000
  compile: regional
eval:
  every: 5000
  episodes: 1
  random_baseline: true
  video_every: 1           # frames 0, 5k and the final evaluation
logger:
  log_every: 1000
checkpoint:
  every: 5000
threads: 1
