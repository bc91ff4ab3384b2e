"""The one entry point: ``python launch.py [group=option ...] [key=value ...]`` (docs/design.md §1).

Validates the composed config, then dispatches on ``mode``: train (default), eval,
pretrain_dynamics, transfer. Each run writes into its own Hydra run folder under ``outputs/``.
"""

from __future__ import annotations

import errno
import sys

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from physdreamer import config as schema


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    try:
        schema.validate(cfg)
    except ValueError as error:
        sys.exit(f"config error: {error}")
    torch.set_num_threads(cfg.threads)
    run_dir = HydraConfig.get().runtime.output_dir
    from physdreamer.runs import modes

    try:
        modes.MODES[cfg.mode.value](cfg, run_dir)
    except OSError as error:
        if error.errno != errno.ENOSPC:
            raise
        sys.exit(f"disk full: {error.strerror}")


if __name__ == "__main__":
    schema.register()  # the schema and the resume_or resolver, before Hydra composes
    main()
