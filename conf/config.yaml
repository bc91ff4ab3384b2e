# physdreamer: the composition root. Groups say what varies; physdreamer/config.py holds the schemas.
defaults:
  - physdreamer_schema
  - robot: heron
  - perturbation: nominal
  - agent: physdreamer
  - dynamics: learned
  - transfer: none
  - logger: csv
  - _self_
  - experiment: demonstrations

hydra:
  job:
    chdir: false
  run:
    dir: ${resume_or:${resume},outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${mode}_${agent.name}_${robot.name}_${perturbation.name}_s${seed}}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${agent.name}_${robot.name}_${perturbation.name}_s${seed}
