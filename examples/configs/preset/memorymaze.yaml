# @package _global_
# The paper's Memory Maze run (GPU-sized): env=memorymaze (the authors' settings, 5.005e7 Memory Maze
# steps = their 1.001e8 frames) on the GPU. Pick the maze with env.task=memory_maze_15x15.
defaults:
  - override /env: memorymaze
device: cuda
