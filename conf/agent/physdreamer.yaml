# PhysDreamer: the environment RSSM over the laser driven by x, the dynamics slot driven by the
# action. Every size and option of physdreamer.agent.agents._Agent is listed, with the values the
# default (`make run`) trains: sized for a 2-core CPU (128 units, 256 imagination starts per
# update) and with the DreamerV2/V3 remedies for the v1 learner's collapse, each one an option:
# a bounded-normal actor with entropy 3e-4 and a percentile return scale, two-hot reward and
# value heads, a slow (EMA) value target, free bits per step with KL balancing, a
# distance-sensitive laser target, and a structured reward (r_velocity computed from the
# imagined velocity: velocity_reward=analytic in conf/config.yaml; r_distance from a learned
# distance to the shore). The paper's values (Dreamer v1 sizes and options): experiment=paper.
name: physdreamer
uses_dynamics: true
model:
  _target_: physdreamer.agent.PhysDreamerAgent
  env_stoch: 30
  env_deter: 128
  env_hidden: 128
  cnn_depth: 16
  embed_dim: null               # derived from n_beams and cnn_depth
  reward_layers: 2
  reward_units: 128
  value_layers: 2
  value_units: 128
  actor_layers: 2
  actor_units: 128
  actor: bounded_normal         # tanh_normal (v1) | bounded_normal (DreamerV3)
  init_std: 5.0                 # tanh_normal only
  reward_head: twohot           # mse (v1 unit Gaussian) | symlog | twohot
  value_head: twohot
  free_nats_env: 1.0
  free_nats_dyn: 0.0            # the learned / frozen slot's prior (tests/bench/dynamics_prediction.py)
  kl_free_mode: per_step        # batch_mean (v1) | per_step (free bits)
  kl_balance: 0.8               # null (plain KL) | weight of the prior's term (DreamerV2: 0.8)
  laser_input: both             # inverse (1/r - 0.5, the paper) | both (+ r / r_max channel)
  laser_nearest: false          # the nearest return's range and direction end the laser embedding
  laser_target: range           # inverse (1/r - 0.5, v1) | range (r / r_max)
  laser_std: 0.1
  distance_reward: head         # learned | head (a head learns the distance, r_distance computed)
  distance_head: twohot_linear  # mse | symlog | twohot | twohot_linear (0.12 m bins; null: as reward_head)
  distance_overshoot: 15        # steps of open-loop prior rollout the distance head also learns on (0: none)
  distance_scale: 1.0           # weight of the distance head's losses (both) in the world model's loss
  decode_stride: 2              # the decoder reconstructs every k-th step of a sequence (1: all, v1)
  reward_input: env_and_dyn     # or env_and_x: transfer then keeps the reward head (no retraining).
                                # With velocity_reward=analytic and distance_reward=head
                                # imagination does not read the reward head at all
  x_hat_timing: previous        # previous (paper Eq. 3) | current
  horizon: 15
  gamma: 0.97
  lmbda: 0.95
  imagine_subsample: 256        # imagination starts per update (null: all B x T)
  start_temperature: 5.0        # null: uniform starts; tau: drawn in proportion to exp(r / tau) of their real reward
  entropy_scale: 3.0e-4
  return_norm: true             # DreamerV3 percentile return scale
  slow_value_rate: 0.02         # EMA rate of a slow value target (0: none)
  value_gradient: true          # the actor's gradient also flows through the values in its return (v1)
  reinforce_scale: 0.0          # weight of a REINFORCE term, the critic as baseline (0: none, v1)
  actor_mean_penalty: 0.0       # weight of a penalty on the actor's pre-tanh mean beyond |m| = 2 (0: none, v1)
  explore_noise: 0.0            # Gaussian action noise while collecting (Dreamer v1: 0.3)
  explore_scale: 0.0            # weight of the ensemble-disagreement bonus (Plan2Explore) in imagination (0: none)
  explore_anneal_updates: 0     # updates over which that weight falls linearly to 0 (0: constant)
  explore_segments: 0.0         # chance per decision of starting a held uniform random action while collecting (ez-greedy; 0: none)
  explore_segment_steps: 25     # env steps each such action is held (a multiple of action_repeat)
  explore_correlation: 0.0      # correlation of the sampling noise between decisions while collecting (AR(1); 0: white, v1)
  action_repeat: 5              # env steps each decision is held: the model's, H's and gamma's step (1: every env step, v1)
