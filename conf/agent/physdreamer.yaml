# PhysDreamer (the paper): environment RSSM over the laser driven by x, dynamics slot driven by the action.
name: physdreamer
uses_dynamics: true
model:
  _target_: physdreamer.agent.PhysDreamerAgent
  env_stoch: 30
  env_deter: 300
  env_hidden: 300
  cnn_depth: 32
  reward_input: env_and_dyn   # or env_and_x: transfer then needs no reward retraining
  horizon: 15
  gamma: 0.97
  lmbda: 0.95
  init_std: 5.0
  free_nats_env: 3.0
  free_nats_dyn: 1.5
  imagine_subsample: null
  explore_noise: 0.3
