# The Hydra recipe of examples/r2dreamer_dmc.py. No setting is written here: "recipe" is the schema
# torchrl_r2.training.recipe.register_recipe() stores from the dataclasses, each default in one place:
# model.* are the fields of torchrl_r2.R2DreamerConfig, model/method=<name> is the config group of the
# registered methods (its options are their settings dataclasses: model/method=dreamerpro
# model.method.num_prototypes=64), the other groups are torchrl_r2.training.RunConfig's, under the same paths in Python
# (cfg.env.task, cfg.train.steps, cfg.eval.every, cfg.logger.backend, cfg.seed, ...);
# their docstrings document each field. env=dmc|metaworld|atari100k|crafter|memorymaze picks the
# suite and preset=paper|cpu_demo|subtle|no_decoder|r2dreamer_da|half_batch|proprio_check
# |metaworld_cpu_demo|atari100k|atari100k_cpu_demo|crafter|crafter_cpu_demo|memorymaze
# |memorymaze_cpu_demo adds a preset; both list only what differs from the defaults (the CPU presets
# share preset/cpu_base.yaml, and from pixels preset/cpu_pixels.yaml).
# sweep=dmc_vision|dmc_subtle|metaworld is one of the paper's grids for a multirun (-m), with
# resume=auto; hydra/launcher=submitit_slurm|submitit_local|ray (the plugins') or slurm|ray_cluster
# (ours, sized for the paper's runs) runs its jobs. A multirun puts each run in
# <hydra.sweep.dir>/<task>/<method>/seed<seed>, no timestamp: rerunning a command with resume=auto
# skips its finished runs and continues the others (torchrl_r2/training/autoresume.py).
defaults:
  - recipe
  - _self_
  - env: dmc
  - preset: null
  - sweep: null

hydra:
  run:
    dir: runs/${env.task}/${model.method.name}/seed${seed}_${now:%Y%m%d-%H%M%S}
  sweep:
    dir: sweeps/${now:%Y%m%d-%H%M%S}
    subdir: ${env.task}/${model.method.name}/seed${seed}
  job:
    chdir: false
