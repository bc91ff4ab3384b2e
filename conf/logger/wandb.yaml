backend: wandb   # metrics.csv plus wandb files in the run folder
project: physdreamer
mode: offline    # set logger.mode=online to sync
