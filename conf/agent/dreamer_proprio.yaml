# Dreamer with x concatenated to the laser embedding (the obvious stronger baseline).
name: dreamer_proprio
uses_dynamics: false
model:
  _target_: physdreamer.agent.DreamerAgent
  use_proprio: true
  env_stoch: 30
  env_deter: 300
  env_hidden: 300
  cnn_depth: 32
  horizon: 15
  gamma: 0.97
  lmbda: 0.95
  init_std: 5.0
  free_nats_env: 3.0
  imagine_subsample: null
  explore_noise: 0.3
