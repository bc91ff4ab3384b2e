# A dynamics RSSM pretrained by mode=pretrain_dynamics, kept fixed (the paper's setting).
name: frozen
checkpoint: ???    # dynamics.checkpoint=outputs/.../dynamics.pt, or =pretrain: the training run
                   # pretrains it first into its own dynamics/ folder (pretrain.* settings)
train_every: 0
train_steps: 0
lr: 0.0
model:
  _target_: physdreamer.agent.dynamics.learned.load_frozen_dynamics
  checkpoint: ${..checkpoint}
  robot: ${robot.name}
  action_repeat: ${agent.model.action_repeat}
pretrain:          # with checkpoint=pretrain: the slot it pretrains, over learned.yaml (null keeps
                   # its value). Trained open loop: the x decoder also learns along 45-step prior
                   # rollouts, the Fig. 2 measure (its runs: README, "Learning on this machine";
                   # learned.yaml's values: 0, 1.0)
  overshoot: 45
  model:
    proprio_std: 0.3
