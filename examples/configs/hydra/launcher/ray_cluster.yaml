# An existing Ray cluster (hydra/launcher=ray, the hydra-ray-launcher plugin), one GPU and 16 CPUs per
# run. address=auto joins the cluster this machine belongs to (started with `ray start --head`);
# hydra.launcher.ray.init.address=ray://<head>:10001 reaches a remote one through Ray Client. The run
# directories must be on storage every node sees (hydra.sweep.dir on a shared file system).
defaults:
  - ray
  - _self_
ray:
  init:
    address: auto
  remote:
    num_gpus: 1
    num_cpus: 16
