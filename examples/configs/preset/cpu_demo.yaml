# @package _global_
# A short real run on a 2-core CPU (14.3 minutes measured on an idle machine): pixel
# cartpole_swingup with the "tiny" model and TorchRL's stride-2 encoder (cheaper than the
# reference one), one env, action repeat 4 (PlaNet's choice for cartpole; the paper uses 2),
# a train ratio of 128 instead of 512, a faster learning rate than the paper's and a bf16
# autocast of the learner's forward pass. Measured: benchmarks/RESULTS.md, "Learning checks".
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
  batch_size: 16
  batch_length: 32
  train_ratio: 128
  steps_per_collect: 16
  replay_capacity: 100000
  mixed_precision: true
eval:
  every: 2500
  episodes: 2
  video_every: 2
logger:
  log_every: 1000
checkpoint:
  every: 5000
threads: 1
