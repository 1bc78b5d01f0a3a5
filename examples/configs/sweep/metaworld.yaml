# @package _global_
# The paper's Meta-World grid (its Sec. 4.3): the 50 MT1 tasks of the authors'
# runs/metaworld.sh (torchrl_r2.envs.METAWORLD_TASKS) x the four methods x the reference's five seeds,
# 1000 runs of the suite's setting (env=metaworld: corner2 camera, 500-frame episodes, 1.01M frames,
# scored by success rate), under sweeps/metaworld/<task>/<method>/seed<seed>.
# resume=auto: rerunning the command skips finished runs and continues the others.
defaults:
  - override /env: metaworld
device: cuda
resume: auto
hydra:
  sweep:
    dir: sweeps/metaworld
  sweeper:
    params:
      env.task: assembly-v3,basketball-v3,bin-picking-v3,box-close-v3,button-press-topdown-v3,button-press-topdown-wall-v3,button-press-v3,button-press-wall-v3,coffee-button-v3,coffee-pull-v3,coffee-push-v3,dial-turn-v3,disassemble-v3,door-close-v3,door-lock-v3,door-open-v3,door-unlock-v3,hand-insert-v3,drawer-close-v3,drawer-open-v3,faucet-open-v3,faucet-close-v3,hammer-v3,handle-press-side-v3,handle-press-v3,handle-pull-side-v3,handle-pull-v3,lever-pull-v3,pick-place-wall-v3,pick-out-of-hole-v3,pick-place-v3,plate-slide-v3,plate-slide-side-v3,plate-slide-back-v3,plate-slide-back-side-v3,peg-insert-side-v3,peg-unplug-side-v3,soccer-v3,stick-push-v3,stick-pull-v3,push-v3,push-wall-v3,push-back-v3,reach-v3,reach-wall-v3,shelf-place-v3,sweep-into-v3,sweep-v3,window-open-v3,window-close-v3
      model/method: r2dreamer,dreamer,infonce,dreamerpro
      seed: 0,100,200,300,400
