# @package _global_
# Paper Fig. 5: a Heron PhysDreamer run's environment model + replay, the Husky's analytic
# dynamics, offline training, evaluation on the Husky against an online Husky run.
# python launch.py experiment=fig5_transfer transfer.source_run=outputs/... [transfer.online_run=...]
defaults:
  - override /transfer: heron_to_husky
  - override /robot: husky
  - override /dynamics: analytic
mode: transfer
transfer:
  updates: 5000
eval:
  episodes: 10
