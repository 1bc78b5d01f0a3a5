# DeepMind Control from pixels: the defaults (walker_walk, 64x64, action repeat 2, 1000-frame episodes,
# 16 envs). Any name of torchrl_r2.envs.DMC_TASKS or DMC_SUBTLE_TASKS goes in env.task.
