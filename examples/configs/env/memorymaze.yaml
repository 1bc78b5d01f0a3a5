# @package _global_
# Memory Maze from pixels with the authors' settings (their configs/env/memorymaze.yaml); the 12M model and the
# train ratio 512 are the defaults. The suite gives one Memory Maze step per agent step (action repeat 1:
# the authors' wrapper applies none) and 2000-step episodes (env.time_limit unset; 9x9 ends itself at
# 1000). A frame is one Memory Maze step: the authors count 2 per step, so their 1.001e8 frames are
# 5.005e7 here, their evaluations every 1e4 frames every 5000 here, their logs every 5e3 every 2500
# (torchrl_r2/envs/memory_maze.py explains the count). The 10 evaluation envs (the default, as the
# authors') hold about 0.85 GB each with CPU rendering.
env:
  task: memory_maze_9x9    # any of torchrl_r2.envs.MEMORY_MAZE_TASKS (11x11, 13x13, 15x15)
  num_envs: 1
train:
  steps: 50050000
eval:
  every: 5000
logger:
  log_every: 2500
hydra:
  run:
    dir: runs/memorymaze/${env.task}/${model.method.name}/seed${seed}_${now:%Y%m%d-%H%M%S}
