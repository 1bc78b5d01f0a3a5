# @package _global_
# Meta-World MT1 from pixels (corner2 camera) with the authors' settings (their configs/env/metaworld.yaml),
# which are the defaults otherwise: Meta-World's own 500-frame episodes (env.time_limit unset), action
# repeat 2, 16 envs, 1.01M frames, 10 evaluation episodes scored by success rate, train ratio 512.
env:
  task: assembly-v3        # any of torchrl_r2.envs.METAWORLD_TASKS ("assembly" works too)
hydra:
  run:
    dir: runs/metaworld/${env.task}/${model.method.name}/seed${seed}_${now:%Y%m%d-%H%M%S}
