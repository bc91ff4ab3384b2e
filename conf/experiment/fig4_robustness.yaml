# @package _global_
# Paper Fig. 4 with the paper's protocol: every agent trained once, on nominal conditions, then
# its trained policy evaluated under nominal, damping x2, a 0.4 m/s current and both
# (eval.conditions). {physdreamer on the analytic slot, dreamer} x seeds {0, 1, 2}, with the
# default's agents and training (conf/config.yaml, conf/agent/*.yaml; add
# experiment=[demonstrations,fig4_robustness] for demonstrations in the prefill), as one
# multirun in a fixed folder:
#   python launch.py experiment=fig4_robustness [hydra/launcher=workstation|slurm]
# Rerunning the same command continues the figure: a finished training or evaluation is
# skipped, a killed one continues from its checkpoint (one killed before its first checkpoint
# starts again: resume_fresh). Once every member is done, the report of the folder is written
# (results.csv/.md, fig4_robustness.png): the callback below, or
#   python launch.py mode=report report.dir=multirun/fig4_robustness
# More conditions: eval.conditions=[nominal,damping_x2,sensor_noise,{name:current,current_speed:0.8}].
# A further swept key must also go into hydra.sweep.subdir, or its members share a folder.
defaults:
  - override /perturbation: nominal
  - override /dynamics: analytic   # the fixed slot (the paper: frozen pretrained; dynamics=frozen)
  - _self_
resume_fresh: true
eval:
  conditions: [nominal, damping_x2, current, damping_x2_current]
hydra:
  mode: MULTIRUN
  sweep:
    dir: multirun/fig4_robustness
    subdir: ${agent.name}_s${seed}
  sweeper:
    params:
      agent: physdreamer,dreamer
      seed: 0,1,2
  callbacks:
    report:
      _target_: physdreamer.runs.callbacks.ReportWhenDone
