# A SLURM cluster through submitit: one job per sweep point.
# python launch.py -m hydra/launcher=slurm hydra.launcher.partition=<yours> seed=0,1,2
defaults:
  - submitit_slurm
timeout_min: 240
cpus_per_task: 4
mem_gb: 16
gpus_per_node: 0
tasks_per_node: 1
nodes: 1
array_parallelism: 64
