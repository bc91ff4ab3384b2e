# @package _global_
# The paper's setting: the Dreamer v1 sizes and options (300-unit RSSM, 400-unit heads, the
# tanh-normal actor, unit-Gaussian reward and value heads, a learned reward, an action every env
# step), the v1 learning rates, the learned slot, a 5-episode uniform random prefill, and the
# authors' train ratio of 100 updates of 50 x 50 per 500-step episode, 2 h of training. For a GPU; on a 2-core CPU an
# update takes ~2 s. python launch.py experiment=paper
defaults:
  - override /dynamics: learned
velocity_reward: learned
agent:
  model:
    env_deter: 300
    env_hidden: 300
    cnn_depth: 32
    reward_units: 400
    value_layers: 3
    value_units: 400
    actor_layers: 4
    actor_units: 400
    actor: tanh_normal
    reward_head: mse
    value_head: mse
    free_nats_env: 3.0
    free_nats_dyn: 1.5
    kl_free_mode: batch_mean
    kl_balance: null
    laser_input: inverse
    laser_target: inverse
    laser_std: 1.0
    distance_reward: learned
    action_repeat: 1
    distance_head: null
    distance_overshoot: 0
    decode_stride: 1
    imagine_subsample: null
    start_temperature: null
    entropy_scale: 0.0
    return_norm: false
    slow_value_rate: 0.0
    explore_noise: 0.3
learner:
  model_lr: 6.0e-4
  value_lr: 8.0e-5
  actor_lr: 8.0e-5
train:
  env_steps: 100000
  prefill_episodes: 5
  prefill_hold: 1
  prefill_policy: random
  updates_per_episode: 100
  batch_size: 50
  seq_len: 50
  eval_every_episodes: 10
  checkpoint_every_updates: 100
eval:
  episodes: 3
