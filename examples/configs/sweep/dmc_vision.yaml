# @package _global_
# The paper's DMC vision grid (the authors' runs/dmc.sh): its 20 tasks (torchrl_r2.envs.DMC_TASKS)
# x the four methods x the reference's five seeds, 400 runs of the paper setting (12M model, 1.01M
# frames, 16 envs, on a GPU each), all under sweeps/dmc_vision/<task>/<method>/seed<seed>. Run it with
# -m and a launcher: python examples/r2dreamer_dmc.py -m sweep=dmc_vision hydra/launcher=slurm
# resume=auto makes a rerun of the same command skip finished runs and continue the others from their
# newest checkpoint. Narrow the grid on the command line (env.task=walker_walk,cheetah_run seed=0).
device: cuda
resume: auto
hydra:
  sweep:
    dir: sweeps/dmc_vision
  sweeper:
    params:
      env.task: acrobot_swingup,ball_in_cup_catch,cartpole_balance,cartpole_balance_sparse,cartpole_swingup,cartpole_swingup_sparse,cheetah_run,finger_spin,finger_turn_easy,finger_turn_hard,hopper_hop,hopper_stand,pendulum_swingup,quadruped_run,quadruped_walk,reacher_easy,reacher_hard,walker_run,walker_stand,walker_walk
      model/method: r2dreamer,dreamer,infonce,dreamerpro
      seed: 0,100,200,300,400
