# A dynamics RSSM learned online, on its own slower schedule (paper §3).
name: learned
checkpoint: null
train_every: 10    # world-model updates between two dynamics training blocks
train_steps: 50    # dynamics updates per block
lr: 2.0e-4
overshoot: 0       # steps of open-loop prior rollout the x reconstruction also trains on (0: none)
model:
  _target_: physdreamer.agent.dynamics.learned.LearnedDynamics
  stoch: 5
  deter: 50
  hidden: 50
  proprio_std: 1.0   # the x decoder's Gaussian std in the reconstruction loss (v1: 1)
