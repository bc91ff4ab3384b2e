"""Run metrics: ``metrics.csv`` in the run folder (long format: step, updates, name, value),
mirrored to wandb (offline unless ``logger.mode=online``) through TorchRL's ``WandbLogger``."""

from __future__ import annotations

import csv
import hashlib
import os
from collections.abc import Mapping
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from physdreamer.results.folders import FIELDS


class MetricsLogger:
    """Append-only metrics of one run; ``rows`` is stored in checkpoints so a resume can
    drop what was logged after the last checkpoint (``keep_rows``: no duplicated rows). The
    header is on disk as soon as the logger exists; a file without one gets it back."""

    def __init__(self, run_dir: str | Path, cfg: DictConfig, keep_rows: int | None = None):
        self.path = Path(run_dir) / "metrics.csv"
        self.enabled = cfg.logger.backend != "none"
        self.rows = 0
        self._wandb = None
        if not self.enabled:
            return
        rows = self._existing_rows()[:keep_rows]  # keep_rows None: all of them
        with open(self.path, "w", newline="") as file:  # the header first, flushed at once
            csv.writer(file).writerow(FIELDS)
            file.writelines(rows)
        self.rows = len(rows)
        self._file = open(self.path, "a", newline="")
        self._writer = csv.writer(self._file)
        if cfg.logger.backend == "wandb":
            self._wandb = _wandb_logger(Path(run_dir), cfg)

    def _existing_rows(self) -> list[str]:
        """The data lines already in the file, without its header (a run killed before its
        first flush left none, or no header)."""
        if not self.path.exists():
            return []
        with open(self.path, newline="") as file:
            lines = file.read().splitlines(keepends=True)
        return lines[1:] if lines and _is_header(lines[0]) else lines

    def log(self, metrics: Mapping[str, float], step: int, updates: int) -> None:
        """Write one value per name at ``step`` env steps and ``updates`` world-model updates."""
        if not self.enabled:
            return
        for name, value in metrics.items():
            self._writer.writerow((step, updates, name, f"{float(value):.6g}"))
            if self._wandb is not None:
                self._wandb.log_scalar(name, float(value), step=step)
        self.rows += len(metrics)
        self._file.flush()

    def close(self) -> None:
        if self.enabled:
            self._file.close()


def _is_header(line: str) -> bool:
    return line.rstrip("\r\n") == ",".join(FIELDS)


def _wandb_logger(run_dir: Path, cfg: DictConfig):
    from torchrl.record.loggers.wandb import WandbLogger

    online = cfg.logger.mode == "online"
    os.environ.setdefault("WANDB_MODE", "online" if online else "offline")
    run_id = hashlib.sha1(str(run_dir.resolve()).encode()).hexdigest()[:12]  # stable on resume
    logger = WandbLogger(
        exp_name=run_dir.name,
        offline=not online,
        save_dir=str(run_dir),
        id=run_id,
        project=cfg.logger.project,
        log_env_packages=False,
    )
    logger.log_hparams(OmegaConf.to_container(cfg, resolve=True))
    return logger
