# A SLURM cluster through submitit: one job per sweep point (docs/cluster.md).
# python launch.py -m hydra/launcher=slurm hydra.launcher.partition=<yours> seed=0,1,2
# A member that reaches its time limit or is preempted gets the scheduler's signal, checkpoints
# (the run checkpoints on SIGTERM, and after every episode), and submitit requeues it with the
# same arguments: it resumes from its checkpoint in the same folder, up to max_num_timeout times.
defaults:
  - submitit_slurm
timeout_min: 240
signal_delay_s: 120   # the signal this long before the time limit
max_num_timeout: 10   # requeues after a time-out (preemptions are requeued without a limit)
cpus_per_task: 4      # threads (null) follows it: SLURM_CPUS_PER_TASK
mem_gb: 16
gpus_per_node: 0
tasks_per_node: 1
nodes: 1
array_parallelism: 64
