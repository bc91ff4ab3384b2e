"""Run metrics: ``metrics.csv`` in the run folder (long format: step, updates, name, value),
mirrored to wandb (offline unless ``logger.mode=online``) through TorchRL's ``WandbLogger``."""

from __future__ import annotations

import csv
import hashlib
import os
from collections.abc import Mapping
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

FIELDS = ("step", "updates", "name", "value")


class MetricsLogger:
    """Append-only metrics of one run; ``rows`` is stored in checkpoints so a resume can
    drop what was logged after the last checkpoint (no duplicated rows)."""

    def __init__(self, run_dir: str | Path, cfg: DictConfig, keep_rows: int | None = None):
        self.path = Path(run_dir) / "metrics.csv"
        self.enabled = cfg.logger.backend != "none"
        self.rows = 0
        self._wandb = None
        if not self.enabled:
            return
        if keep_rows is not None and self.path.exists():
            self._truncate(keep_rows)
        new = not self.path.exists()
        self._file = open(self.path, "a", newline="")
        self._writer = csv.writer(self._file)
        if new:
            self._writer.writerow(FIELDS)
        else:
            self.rows = sum(1 for _ in read_metrics(self.path))
        if cfg.logger.backend == "wandb":
            self._wandb = _wandb_logger(Path(run_dir), cfg)

    def _truncate(self, keep_rows: int) -> None:
        lines = self.path.read_text().splitlines(keepends=True)
        self.path.write_text("".join(lines[: keep_rows + 1]))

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


def read_metrics(path: str | Path) -> list[dict]:
    """Rows of a ``metrics.csv`` as dicts with numeric step, updates and value."""
    with open(path, newline="") as f:
        return [
            {
                "step": int(r["step"]),
                "updates": int(r["updates"]),
                "name": r["name"],
                "value": float(r["value"]),
            }
            for r in csv.DictReader(f)
        ]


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
