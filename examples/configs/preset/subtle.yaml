# @package _global_
# DMC-Subtle (paper Sec. 4.3) at the paper's setting (GPU-sized; the defaults): reacher_subtle with
# the 12M model, 1.01M frames and 16 envs, as the reference runs its subtle tasks with the
# dmc_vision config. Pick another subtle task with env.task=<name>; the five are
# torchrl_r2.envs.DMC_SUBTLE_TASKS (ball_in_cup_catch_subtle, cartpole_swingup_subtle,
# finger_turn_subtle, point_mass_subtle, reacher_subtle).
env:
  task: reacher_subtle
device: cuda
