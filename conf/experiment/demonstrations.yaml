# @package _global_
# The CPU preset (quick) with the session-5 settings that first reached competence here, on one
# seed of three so far (README, "Learning on this machine"). The prefill is the scripted
# controller's demonstrations (half of its 25-step segments a held random action), so
# this is Dreamer with demonstrations, not from scratch.
defaults:
  - quick
agent:
  model:
    laser_input: both
    distance_overshoot: 15
learner:
  model_lr: 2.0e-3
  value_lr: 8.0e-4
train:
  prefill_policy: mixed
  env_steps: 20000
