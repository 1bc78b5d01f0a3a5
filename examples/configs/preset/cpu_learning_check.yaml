# @package _global_
# A longer learning check from pixels with the main job's settings (preset cpu_demo: pixel
# cartpole_swingup, "tiny" model, TorchRL's stride-2 encoder with 3x3 kernels, 16x16 replayed
# segments, one env, action repeat 4, train ratio 64, lr 3e-4 with a 50-update warm-up, a 512
# shadow map, collection in its own process, precision chosen by the machine, regional
# compilation) for 60k frames: 3,745 updates, 24.4 minutes of a
# 2-core AMD EPYC Zen 3 in float32 (loaded; about 50 on a Zen 1, derived): twice the main job's
# updates. It ends like the main job, with 10 evaluation episodes against 100 random-policy
# episodes and the line "learned: ..." or "not above random yet: ..."; the check passes when the
# final return is above random's mean by more than 3 of its standard errors. Measured:
# benchmarks/RESULTS.md, "Learning checks" and "How many updates the main job needs" (4 of 4
# seeds at 60k frames).
defaults:
  - cpu_pixels
env:
  task: cartpole_swingup
  action_repeat: 4
  shadow_size: 512
model:
  cnn_kernel: 3
train:
  steps: 60000
  batch_length: 16
  train_ratio: 64
  collection: async
  weight_sync_every: 4
  compile: regional
eval:
  episodes: 2
  random_baseline: true
  video_every: 3           # frames 0, 30k and 60k, and the final evaluation
logger:
  log_every: 2500
checkpoint:
  every: 10000
