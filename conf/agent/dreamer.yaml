# Dreamer v1 baseline (the paper's): one RSSM over the laser, driven by the action.
# Same sizes and options as conf/agent/physdreamer.yaml, less those of the dynamics slot.
name: dreamer
uses_dynamics: false
model:
  _target_: physdreamer.agent.DreamerAgent
  use_proprio: false
  env_stoch: 30
  env_deter: 300
  env_hidden: 300
  cnn_depth: 32
  embed_dim: null
  reward_layers: 2
  reward_units: 400
  value_layers: 3
  value_units: 400
  actor_layers: 4
  actor_units: 400
  actor: tanh_normal
  init_std: 5.0
  reward_head: mse
  value_head: mse
  free_nats_env: 3.0
  kl_free_mode: batch_mean
  kl_balance: null
  laser_input: inverse          # inverse (1/r - 0.5, the paper) | both (+ r / r_max channel)
  laser_nearest: false          # append the nearest return (range, direction) to the laser embedding
  laser_target: inverse
  laser_std: 1.0
  distance_reward: learned
  distance_head: null           # mse | symlog | twohot | twohot_linear (null: as reward_head)
  distance_overshoot: 0         # steps of open-loop prior rollout the distance head also learns on (0: none)
  decode_stride: 1              # the decoder reconstructs every k-th step of a sequence (1: all, v1)
  horizon: 15
  gamma: 0.97
  lmbda: 0.95
  imagine_subsample: null
  start_temperature: null
  imagine_env: sample           # sample (Dreamer) | mean: the environment prior state in imagination
  entropy_scale: 0.0
  return_norm: false
  slow_value_rate: 0.0
  replay_value_scale: 0.0
  explore_noise: 0.3
