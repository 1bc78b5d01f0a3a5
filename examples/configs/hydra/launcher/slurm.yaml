# SLURM through submitit (hydra/launcher=submitit_slurm, the hydra-submitit-launcher plugin), sized for
# one paper run per job: 1 GPU, 16 CPUs (the 16 training envs), 64 GB. Set the partition (and account,
# qos) for your cluster: hydra.launcher.partition=gpu. A job that reaches its time limit or is preempted
# is requeued by submitit (up to max_num_timeout times for time-outs; preemptions always) and, with the
# sweep presets' resume=auto, continues from its newest checkpoint.
defaults:
  - submitit_slurm
  - _self_
timeout_min: 2880          # 48 h per allocation; a longer run continues in its requeued job
cpus_per_task: 16
gpus_per_node: 1
mem_gb: 64
max_num_timeout: 20        # requeues after a time-out
array_parallelism: 256     # jobs of the array running at once
