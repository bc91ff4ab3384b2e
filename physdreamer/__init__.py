"""PhysDreamer: a Dreamer-style agent whose world model splits into an environment RSSM (the
lidar scan) and a dynamics slot (learned, frozen or analytic); see ``docs/design.md``.

- ``physdreamer.agent``: the algorithm (networks, RSSMs, world model, dynamics slot,
  imagination, losses, policy, learner). Imports nothing of the packages below.
- ``physdreamer.runs``: the run machinery (training, pretraining, transfer, evaluation, replay,
  checkpoints, metrics, the run folder) and the ``mode=...`` entry points.
- ``physdreamer.results``: the report over run folders (tables, figures); reads, never trains.
- ``physdreamer.config``: the Hydra schemas, validation, resume checks, run-folder configs.

Import arrows point one way: ``launch.py`` -> runs -> (agent, results, config); nothing runs
at import time.
"""
