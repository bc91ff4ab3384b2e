# @package _global_
# Paper Fig. 5, transfer Heron -> Husky, as one resumable command (physdreamer/runs/comparison.py):
# per seed, a Heron PhysDreamer run (source/), a Husky run trained online (online/), the
# offline transfer of the Heron's environment model and replay with the Husky's analytic
# dynamics (transfer_analytic/) and with its pretrained frozen dynamics (dynamics/,
# transfer_frozen/), both with as many updates as the online run made, and the Heron agent
# applied unchanged to the Husky (direct/), with the default's agent and training
# (conf/config.yaml, conf/agent/physdreamer.yaml).
#   python launch.py experiment=fig5_transfer [hydra/launcher=workstation|slurm]
# Rerunning the same command continues: finished steps are skipped, a killed training continues
# from its checkpoint. Once every seed is done the report of the folder is written (results.md,
# fig5_transfer.png), or: python launch.py mode=report report.dir=multirun/fig5_transfer
# Reuse runs with transfer.source_run=... / transfer.online_run=... (one seed, then);
# transfer_comparison.frozen_dynamics=<dynamics.pt> or null; transfer_comparison.direct=false.
defaults:
  - override /robot: husky           # the target robot; transfer.source_robot is the source
  - override /transfer: heron_to_husky
  - override /dynamics: analytic     # the target's slot of the first offline transfer
  - _self_
mode: transfer_comparison
resume_fresh: true
transfer:
  source_run: null    # null: trained in the folder
  online_run: null
transfer_comparison:
  frozen_dynamics: pretrain
  direct: true
hydra:
  mode: MULTIRUN
  sweep:
    dir: multirun/fig5_transfer
    subdir: s${seed}
  sweeper:
    params:
      seed: 0,1,2
  callbacks:
    report:
      _target_: physdreamer.runs.callbacks.ReportWhenDone
