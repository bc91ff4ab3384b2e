# @package _global_
# What bare `python launch.py` (`make run`) runs: the CPU preset (quick) with the scripted
# controller's demonstrations in its prefill (twenty 500-step episodes, half of each one's 25-step
# segments a held random action), so this is PhysDreamer with demonstrations, not from scratch
# (experiment=quick is that, and does not reach competence yet). Its critic and actor learn 10x
# and 3.75x faster than Dreamer v1's, and the model at 2e-3; the distance head's bins are linear;
# the imagination starts are drawn in proportion to exp(r / 5) of their real reward, and the
# decoder reconstructs every second step. Its times to competence per seed and slot, and the
# runs behind each setting: README, "Learning on this machine".
defaults:
  - quick
agent:
  model:
    laser_input: both
    distance_overshoot: 15
    distance_head: twohot_linear  # 0.12 m bins: the symexp ones are 1.7 m apart at the 10 m line
    start_temperature: 5.0        # fewer updates to competence on seeds 0-2 (null: uniform starts)
    decode_stride: 2              # the decoder's convolutions on half the steps
learner:
  model_lr: 2.0e-3
  value_lr: 8.0e-4
  actor_lr: 3.0e-4
train:
  prefill_policy: mixed
  prefill_episodes: 20
  env_steps: 30000
