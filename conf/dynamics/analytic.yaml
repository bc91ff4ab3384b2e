# The robot's equations in differentiable torch (envs/params.py); override to study model error.
name: analytic
checkpoint: null
train_every: 0
train_steps: 0
lr: 0.0
model:
  _target_: physdreamer.agent.dynamics.analytic.analytic_dynamics
  robot: ${robot.name}
  damping_scale: 1.0
  current_speed: 0.0
  straight_through: true   # surrogate gradient through the slew limit (false: the exact, often zero, one)
  control_steps: ${agent.model.action_repeat}  # control steps per agent step
