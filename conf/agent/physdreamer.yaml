# PhysDreamer (the paper): environment RSSM over the laser driven by x, dynamics slot driven by the
# action. Every size and option of physdreamer.agent.agents._Agent is listed (values: the paper / Dreamer
# v1); the CPU presets (conf/experiment/) override the learning options that make it learn here.
name: physdreamer
uses_dynamics: true
model:
  _target_: physdreamer.agent.PhysDreamerAgent
  env_stoch: 30
  env_deter: 300
  env_hidden: 300
  cnn_depth: 32
  embed_dim: null               # derived from n_beams and cnn_depth
  reward_layers: 2
  reward_units: 400
  value_layers: 3
  value_units: 400
  actor_layers: 4
  actor_units: 400
  actor: tanh_normal            # tanh_normal (v1) | bounded_normal (DreamerV3)
  init_std: 5.0                 # tanh_normal only
  reward_head: mse              # mse (v1 unit Gaussian) | symlog | twohot
  value_head: mse
  free_nats_env: 3.0
  free_nats_dyn: 1.5
  kl_free_mode: batch_mean      # batch_mean (v1) | per_step (free bits)
  kl_balance: null              # null (plain KL) | weight of the prior's term (DreamerV2: 0.8)
  laser_input: inverse          # inverse (1/r - 0.5, the paper) | both (+ r / r_max channel)
  laser_nearest: false          # append the nearest return (range, direction) to the laser embedding
  laser_target: inverse         # inverse (1/r - 0.5, v1) | range (r / r_max)
  laser_std: 1.0
  distance_reward: learned      # learned | head (a head learns the distance, r_distance computed)
  distance_head: null           # mse | symlog | twohot | twohot_linear (null: as reward_head)
  distance_overshoot: 0         # steps of open-loop prior rollout the distance head also learns on (0: none)
  decode_stride: 1              # the decoder reconstructs every k-th step of a sequence (1: all, v1)
  reward_input: env_and_dyn     # or env_and_x: transfer then keeps the reward head (no retraining).
                                # With velocity_reward=analytic and distance_reward=head (the CPU
                                # presets) imagination does not read the reward head at all
  x_hat_timing: previous        # previous (paper Eq. 3) | current
  horizon: 15
  gamma: 0.97
  lmbda: 0.95
  imagine_subsample: null       # imagination starts per update (null: all B x T)
  start_temperature: null       # null: uniform starts; tau: drawn in proportion to exp(r / tau) of their real reward
  imagine_env: sample           # sample (Dreamer) | mean: the environment prior state in imagination
  entropy_scale: 0.0
  return_norm: false            # DreamerV3 percentile return scale
  slow_value_rate: 0.0          # EMA rate of a slow value target (0: none)
  replay_value_scale: 0.0        # weight of the replay value loss on real rewards (0: none; DreamerV3: 0.3)
  explore_noise: 0.3
