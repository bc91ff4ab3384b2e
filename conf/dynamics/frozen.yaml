# A dynamics RSSM pretrained by mode=pretrain_dynamics, kept fixed (the paper's setting).
name: frozen
checkpoint: ???    # dynamics.checkpoint=outputs/.../dynamics.pt, or =pretrain: the training run
                   # pretrains it first into its own dynamics/ folder (pretrain.* settings)
train_every: 0
train_steps: 0
lr: 0.0
model:
  _target_: physdreamer.dynamics.learned.load_frozen_dynamics
  checkpoint: ${..checkpoint}
  robot: ${robot.name}
pretrain:          # with checkpoint=pretrain: the slot it pretrains; null keeps learned.yaml's value
  overshoot: null
  model:
    proprio_std: null
