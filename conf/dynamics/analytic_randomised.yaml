# The analytic slot with dynamics randomisation in imagination (paper's future work): each imagined
# trajectory draws its own damping scale and current (held for the rollout); the filters and the
# acting policy run nominal, and the drawn values are not features (physdreamer/dynamics/randomised.py).
name: analytic_randomised
checkpoint: null
train_every: 0
train_steps: 0
lr: 0.0
model:
  _target_: physdreamer.agent.dynamics.randomised.randomised_dynamics
  robot: ${robot.name}
  damping_scale: [1.0, 2.5]   # U[low, high]; the Husky's lag is scaled by it
  current_speed: [0.0, 0.5]   # m/s, U[low, high] (Heron only)
  current_direction: null     # rad from the heading at the imagination start, [low, high]; null: the whole circle
  straight_through: true      # surrogate gradient through the slew limit (as dynamics=analytic)
  control_steps: ${agent.model.action_repeat}  # control steps per agent step
