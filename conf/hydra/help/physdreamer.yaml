# python launch.py --help (physdreamer --help): what the app does, its modes, groups and keys
app_name: physdreamer
header: |
  physdreamer: Dreamer with its world model split in two, an environment RSSM over the laser scan
  and a dynamics slot for the robot's own motion (learned, frozen or the analytic equations),
  trained on a simulated shore-following USV (Heron) or UGV (Husky). Every run writes into its own
  run folder (outputs/<date>/<time>_<mode>_<agent>_<robot>_<perturbation>_s<seed>/).

  Usage: python launch.py [group=option ...] [key=value ...]   (or: physdreamer ...)
         python launch.py -m key=a,b ...                       (a sweep, one folder per member)
footer: |
  Modes (mode=...):
    train                train online (the default), then evaluate under eval.conditions
    eval                 evaluate run_dir=<run folder> under this perturbation and eval.*
    pretrain_dynamics    pretrain the learned dynamics slot (dynamics.pt) on scripted data
    transfer             move a run's environment model to another robot (transfer=heron_to_husky)
    transfer_comparison  the paper's Fig. 5: the transfer with each slot, and the direct agent
    report               results.csv, results.md and figures of every run under report.dir

  Keys users change most:
    experiment=smoke|demonstrations|paper|fig4_robustness|fig5_transfer   a preset
    seed=0                       the run's seed
    train.env_steps=60000        environment steps in all (whole 500-step episodes)
    resume=<run folder>          continue a run with its own settings
    run_dir=<run folder>         the run mode=eval evaluates
    eval.lake=evaluation         evaluation | held_out | random lakes
    eval.episodes=3              episodes per evaluation
    device=auto                  auto | cpu | cuda
    threads=null                 torch threads of updates (null: SLURM_CPUS_PER_TASK, else 2)
    progress=null                tqdm bar (null: only on a TTY); progress_every_s=60 otherwise
    logger=csv                   csv | wandb | tensorboard | none (metrics.csv always, unless none)
    report.dir=<folder>          the folder mode=report reads
    hydra/launcher=workstation   sweeps in parallel processes; slurm for a cluster (docs/cluster.md)
    hydra.run.dir=<folder>       where a single run writes

  Show the composed config: python launch.py [overrides] --cfg job
  Design: docs/design.md; cluster runs: docs/cluster.md
template: |
  ${hydra.help.header}
  == Config groups (group=option) ==
  $APP_CONFIG_GROUPS
  ${hydra.help.footer}
  == Hydra flags ==
  $FLAGS_HELP
