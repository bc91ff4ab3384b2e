# @package _global_
# The CPU preset (quick) with the session-5 settings that first reached competence here (seed 0;
# seeds 1 and 2 did not; README, "Learning on this machine", has the session-6 variants). The
# prefill is the scripted controller's demonstrations (half of its 25-step segments a held
# random action), so this is Dreamer with demonstrations, not from scratch.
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
