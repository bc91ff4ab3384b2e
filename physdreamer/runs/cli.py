"""The command line (``launch.py``, the ``physdreamer`` console script): the command line's keys
checked against the schema, then Hydra's app over the package's ``conf/`` (docs/design.md §1)."""

from __future__ import annotations

import errno
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from physdreamer import config as schema
from physdreamer.config.checks import check_command_line, config_groups, discard_refused_folder

#: the configs, shipped inside the package (in a clone, ``physdreamer/conf`` links ``conf/``)
CONF_DIR = Path(__file__).resolve().parents[1] / "conf"


@hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")
def app(cfg: DictConfig) -> None:
    """One run of ``cfg.mode`` in Hydra's run folder. The config was validated before the
    folder existed (``LaunchCheck``); a multirun member is validated here, and a refused one's
    folder removed."""
    hydra_cfg = HydraConfig.get()
    run_dir = hydra_cfg.runtime.output_dir
    try:
        schema.validate(cfg)
    except ValueError as error:
        if hydra_cfg.mode == RunMode.MULTIRUN:
            discard_refused_folder(run_dir, cfg)
        sys.exit(f"config error: {error}")
    import torch

    from physdreamer.runs import modes
    from physdreamer.runs.runtime import job_threads

    print(f"[physdreamer] mode={cfg.mode.value}, run folder: {run_dir}", flush=True)
    cfg.threads = job_threads(cfg.threads)
    torch.set_num_threads(cfg.threads)
    try:
        modes.MODES[cfg.mode.value](cfg, run_dir)
    except OSError as error:
        if error.errno != errno.ENOSPC:
            raise
        sys.exit(f"disk full: {error.strerror}")


def main() -> None:
    """``python launch.py ...`` / ``physdreamer ...``: refuse a key the schema lacks in one
    line, register the schema and the ``resume_or`` resolver, then run Hydra's app."""
    try:
        check_command_line(sys.argv[1:], config_groups(CONF_DIR), CONF_DIR)
    except ValueError as error:
        sys.exit(f"config error: {error}")
    schema.register()  # the schema and the resume_or resolver, before Hydra composes
    app()
