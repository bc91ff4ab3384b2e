# @package _global_
# PhysDreamer on the Heron from scratch, sized for a 2-core CPU (0.4 s per update on one
# thread): networks of 128 units, 256 imagination starts per update, and the DreamerV2/V3
# remedies for the v1 learner's collapse (each one an agent option; conf/agent/*.yaml lists the
# v1 values, experiment=paper keeps them all). It does not reach competence yet (README,
# "Learning on this machine"); experiment=demonstrations (the default, `make run`) is this with
# demonstrations in the prefill, and does. The remedies:
#   bounded-normal actor + entropy 3e-4 + percentile return scale, two-hot reward and value heads,
#   slow (EMA) value target, free bits per step with KL balancing, a distance-sensitive laser
#   target, and a structured reward: r_velocity computed from the imagined velocity, r_distance
#   computed from a learned distance to the shore. The analytic slot by default.
defaults:
  - override /dynamics: analytic
velocity_reward: analytic
agent:
  model:
    env_deter: 128
    env_hidden: 128
    cnn_depth: 16
    reward_layers: 2
    reward_units: 128
    value_layers: 2
    value_units: 128
    actor_layers: 2
    actor_units: 128
    imagine_subsample: 256
    actor: bounded_normal
    entropy_scale: 3.0e-4
    return_norm: true
    reward_head: twohot
    value_head: twohot
    slow_value_rate: 0.02
    kl_free_mode: per_step
    kl_balance: 0.8
    free_nats_env: 1.0
    free_nats_dyn: 0.0            # the learned / frozen slot's prior (tests/bench/dynamics_prediction.py)
    laser_target: range
    laser_std: 0.1
    distance_reward: head
    explore_noise: 0.0
train:
  env_steps: 40000
  prefill_episodes: 5
  prefill_hold: 1
  updates_per_episode: 100
  batch_size: 16
  seq_len: 50
  eval_every_episodes: 2
  checkpoint_every_updates: 100
eval:
  episodes: 3
