# physdreamer: the composition root. Groups say what varies; physdreamer/config/schema.py holds
# the schemas. What bare `python launch.py` (`make run`) trains: PhysDreamer (its values:
# conf/agent/physdreamer.yaml) on the analytic slot, learning from its own experience: it acts
# every 5 env steps (agent.model.action_repeat); a prefill of twenty 500-step episodes of uniform
# random actions, each held 25 steps, then 100 updates of 16 x 50 agent steps per episode; the
# critic and actor learn 10x and 3.75x faster than Dreamer v1's, the model at 2e-3.
# experiment=demonstrations prefills with the scripted controller instead; experiment=paper is
# the paper's setting, experiment=smoke a quick check of every part.
defaults:
  - physdreamer_schema
  - robot: heron
  - perturbation: nominal
  - agent: physdreamer
  - dynamics: analytic
  - transfer: none
  - logger: csv
  - _self_
  - experiment: null
  - override hydra/help: physdreamer

velocity_reward: analytic     # r_velocity from the imagined velocity (learned: the reward head's)
train:
  env_steps: 60000   # room for 10,000 steps of hold after competence at up to 50,000
  prefill_episodes: 20
  prefill_policy: random
  prefill_hold: 25
  updates_per_episode: 100
  batch_size: 16
  seq_len: 50
  eval_every_episodes: 2
  checkpoint_every_updates: 100
learner:
  model_lr: 2.0e-3
  value_lr: 8.0e-4
  actor_lr: 3.0e-4
  precision: fp32   # bf16: autocast where the CPU has AVX-512-BF16 or AMX; auto: bf16 where it has
eval:
  episodes: 3

hydra:
  job:
    name: launch  # the log file: launch.log in the run folder
    chdir: false
  callbacks:
    launch_check:  # validates the config before the run folder exists (a refusal writes nothing)
      _target_: physdreamer.config.checks.LaunchCheck
  run:
    dir: ${resume_or:${resume},outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${mode}_${agent.name}_${robot.name}_${perturbation.name}_s${seed}}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${agent.name}_${robot.name}_${perturbation.name}_s${seed}
