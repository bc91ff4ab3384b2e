# One workstation: jobs of a multirun in parallel worker processes (joblib/loky).
# python launch.py -m hydra/launcher=workstation seed=0,1,2
defaults:
  - joblib
n_jobs: 2          # parallel jobs; each job uses `threads` torch threads
backend: loky
prefer: processes
