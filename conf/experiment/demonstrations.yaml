# @package _global_
# PhysDreamer learning with demonstrations: the default (conf/config.yaml, conf/agent/*.yaml)
# with the scripted controller's demonstrations in its prefill (twenty 500-step episodes, half of
# each one's 25-step segments a held random action) instead of held random actions alone, an
# action every env step (the controller's rate), and 30,000 steps. The times to competence of
# both: README, "Install and run".
agent:
  model:
    action_repeat: 1   # the controller acts every env step
train:
  prefill_policy: mixed
  env_steps: 30000
