# @package _global_
# Paper Fig. 4: 2 agents x 4 perturbations x seeds on the Heron, as one multirun.
# python launch.py experiment=fig4_robustness   (add hydra/launcher=joblib or submitit_slurm)
defaults:
  - override /dynamics: learned
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      agent: physdreamer,dreamer
      perturbation: nominal,damping_x2,current,damping_x2_current
      seed: 0,1,2
train:
  env_steps: 100000
  updates_per_episode: 100
eval:
  episodes: 10
