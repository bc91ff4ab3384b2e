# @package _global_
# What bare `python launch.py` runs: a short but meaningful PhysDreamer training on the Heron
# (about 30 min on a 2-core CPU): 5 random prefill episodes, then 70 updates after each
# episode from the 5th to the 15th = 770 updates. Paper sizes; train ratio 70 (paper: 100).
train:
  env_steps: 7500
  prefill_episodes: 5
  updates_per_episode: 70
  batch_size: 16
  seq_len: 50
  eval_every_episodes: 5
  checkpoint_every_updates: 100
eval:
  episodes: 3
