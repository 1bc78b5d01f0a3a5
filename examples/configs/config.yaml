# R2-Dreamer on pixel DMC. Every field maps onto torchrl_r2.R2DreamerConfig (model.*)
# or torchrl_r2.training.TrainConfig (the rest); their docstrings document each one.
# Defaults are the paper's; presets (preset=paper|cpu_demo|no_decoder|r2dreamer_da|half_batch)
# list only what differs.
defaults:
  - _self_
  - preset: null

env:
  task: walker_walk
  from_pixels: true
  image_size: 64
  action_repeat: 2
  num_envs: 16

model:
  size: 12M
  rep_loss: r2dreamer      # r2dreamer | dreamer | infonce | dreamerpro | none
  encoder: reference       # reference (authors') | torchrl (stride-2)
  straight_through: gumbel # latent gradient: gumbel (authors') | probs (DreamerV3, TorchRL)
  kl_unimix: 0.0           # KL of the raw logits (authors'); 0.01: DreamerV3's unimix KL
  discount_first_step: true  # first imagined weight gamma*c_0 (authors'); false: c_0 (TorchRL)
  optimizer: laprop        # laprop (authors', warm-up from lr/W) | torchrl (DreamerV3Optimizer)
  barlow_twins:
    lambda_barlow: 0.05
    redundancy_weight: 5.0e-4
  imagination_horizon: 15
  lr: 4.0e-5
  warmup_updates: 1000

train:
  steps: 1010000           # environment frames (agent steps x action_repeat)
  batch_size: 16
  batch_length: 64
  train_ratio: 512         # replayed steps per policy step
  steps_per_collect: 4     # agent steps per env between update phases
  replay_capacity: 500000
  replay_memmap: false
  random_shift: 0          # pixels; >0 shifts replay batches (R2-Dreamer + DA)
  latent_write_back: true
  slices: stream           # stream (across episode ends, the authors') | episode
  episode_starts: encode   # encode (first frame encoded, the authors') | torchrl (needs slices=episode)
  compile: false
  mixed_precision: false   # bfloat16 autocast of the learner's forward pass (CPU too)
  max_nonfinite_skips: 10  # non-finite updates in a row that stop the run (last good checkpoint kept)

eval:
  every: 10000             # frames
  episodes: 10
  final_episodes: 10       # at the end, on fresh envs: mean, std and stderr in summary.json
  random_baseline: false   # also the uniform random policy on the same env seeds and settings
  video_every: 5           # evaluations

logger:
  backend: csv             # csv | tensorboard | wandb | none
  wandb_mode: offline
  log_every: 5000          # frames

checkpoint:
  every: 50000             # frames
  keep: 2

resume: ""                 # a run directory or checkpoint directory
run_dir: null              # null: Hydra's output directory
device: cpu
seed: 0
threads: 0                 # torch threads (0: torch's default)
progress: true

hydra:
  run:
    dir: runs/${env.task}/${model.rep_loss}/seed${seed}_${now:%Y%m%d-%H%M%S}
  job:
    chdir: false
