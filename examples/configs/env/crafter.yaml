# @package _global_
# Crafter from pixels with the authors' settings (their configs/env/crafter.yaml, runs/crafter.sh):
# crafter_reward, 64x64 frames, action repeat 1 and 1000-frame episodes (both from the suite:
# env.action_repeat and env.time_limit unset; Crafter's own 10000-step limit stays behind them), 1 env,
# the 200M model; the other settings are the defaults: 1.01M frames, train ratio 512, 10 evaluation
# episodes, each evaluation reporting the 22 achievements' success rates and the Crafter score.
env:
  task: crafter_reward     # or crafter_noreward (reward 0, achievements still scored)
  num_envs: 1
model:
  size: 200M
hydra:
  run:
    dir: runs/crafter/${env.task}/${model.method.name}/seed${seed}_${now:%Y%m%d-%H%M%S}
