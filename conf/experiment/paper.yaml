# @package _global_
# The paper's setting: Dreamer v1 learner, paper sizes (conf/agent/*.yaml defaults), the
# authors' train ratio of 100 updates of 50 x 50 per 500-step episode, 2 h of training. For a
# GPU; on a 2-core CPU an update takes ~2 s. python launch.py experiment=paper
train:
  env_steps: 100000
  prefill_episodes: 5
  updates_per_episode: 100
  batch_size: 50
  seq_len: 50
  eval_every_episodes: 10
  checkpoint_every_updates: 100
eval:
  episodes: 3
