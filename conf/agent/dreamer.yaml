# Dreamer v1 baseline (the paper's): one RSSM over the laser, driven by the action. The sizes and
# options of conf/agent/physdreamer.yaml; its reward reads the environment RSSM alone, and it
# has no dynamics slot (free_nats_dyn and x_hat_timing have no effect).
defaults:
  - physdreamer
  - _self_
name: dreamer
uses_dynamics: false
model:
  _target_: physdreamer.agent.DreamerAgent
  use_proprio: false
  reward_input: env
