# @package _global_
# Every part exercised in a minute or two: tiny networks, few steps, an action every env step
# (the default's repeat of 5: tests/test_action_repeat.py). Not for results.
agent:
  model:
    action_repeat: 1
    env_stoch: 4
    env_deter: 16
    env_hidden: 16
    cnn_depth: 4
    reward_units: 32
    value_units: 32
    actor_units: 32
    horizon: 5
robot:
  n_beams: 64
dynamics:
  train_every: 2
  train_steps: 2
train:
  env_steps: 1000
  prefill_episodes: 1
  updates_per_episode: 4
  batch_size: 4
  seq_len: 20          # > the default preset's distance_overshoot (15) + 1, for [fig4_robustness,smoke]
  eval_every_episodes: 1
  checkpoint_every_updates: 2
eval:
  episodes: 1
  max_steps: 100
  warmup: 10
pretrain:
  env_steps: 500
  updates: 5
  batch_size: 4
  seq_len: 50         # 5 observed + the frozen slot's 45-step pretraining overshoot
transfer:
  updates: 5
