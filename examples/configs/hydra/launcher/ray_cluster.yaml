# An existing Ray cluster (hydra/launcher=ray, the hydra-ray-launcher plugin), one GPU and 16 CPUs per
# run. address=auto joins the cluster this machine belongs to (started with `ray start --head`);
# hydra.launcher.ray.init.address=ray://<head>:10001 reaches a remote one through Ray Client. Each node
# needs torchrl-r2 installed, and the run directories must be on storage every node sees: an absolute
# hydra.sweep.dir on a shared file system (a worker resolves a relative one from its own directory).
defaults:
  - ray
  - _self_
ray:
  init:
    address: auto
  remote:
    num_gpus: 1
    num_cpus: 16
