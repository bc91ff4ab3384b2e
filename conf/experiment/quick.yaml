# @package _global_
# What bare `python launch.py` runs: a short but meaningful PhysDreamer training on the Heron
# (about 30 min on a 2-core CPU). Paper sizes; a lower train ratio than the paper's 100.
train:
  env_steps: 10000
  prefill_episodes: 5
  updates_per_episode: 70
  batch_size: 16
  seq_len: 50
  eval_every_episodes: 5
  checkpoint_every_updates: 100
eval:
  episodes: 3
