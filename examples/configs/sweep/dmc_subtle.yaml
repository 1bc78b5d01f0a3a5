# @package _global_
# The paper's DMC-Subtle grid (Sec. 4.4; the authors' runs/dmc_subtle.sh): the five subtle tasks
# (torchrl_r2.envs.DMC_SUBTLE_TASKS) x the four methods x the reference's five seeds, 100 runs at the
# DMC vision setting (as the reference runs them), under sweeps/dmc_subtle/<task>/<method>/seed<seed>.
# resume=auto: rerunning the command skips finished runs and continues the others.
device: cuda
resume: auto
hydra:
  sweep:
    dir: sweeps/dmc_subtle
  sweeper:
    params:
      env.task: ball_in_cup_catch_subtle,cartpole_swingup_subtle,finger_turn_subtle,point_mass_subtle,reacher_subtle
      model/method: r2dreamer,dreamer,infonce,dreamerpro
      seed: 0,100,200,300,400
