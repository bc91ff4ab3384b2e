"""Run metrics: ``metrics.csv`` in the run folder (long format: step, updates, name, value), the
record the report reads, mirrored through TorchRL's loggers to wandb (``logger=wandb``, offline
unless ``logger.mode=online``, its files in the run folder) or TensorBoard
(``logger=tensorboard``: ``tb/`` in the run folder), figures included as images."""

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
        self._backend = None  # a TorchRL logger: WandbLogger or TensorboardLogger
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
            self._backend = _wandb_logger(Path(run_dir), cfg)
        elif cfg.logger.backend == "tensorboard":
            self._backend = _tensorboard_logger(Path(run_dir), cfg)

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
            if self._backend is not None:
                self._backend.log_scalar(name, float(value), step=step)
        self.rows += len(metrics)
        self._file.flush()

    @property
    def logs_images(self) -> bool:
        """Whether figures go anywhere (wandb or TensorBoard)."""
        return self._backend is not None

    def log_images(self, paths: Mapping[str, Path], step: int) -> None:
        """The PNG figures ``{name: path}`` as images at ``step`` env steps: ``wandb.Image``s,
        or ``SummaryWriter.add_image``; nothing without such a backend."""
        if self._backend is None or not paths:
            return
        experiment = self._backend.experiment
        if self._backend.__class__.__name__ == "WandbLogger":
            import wandb

            experiment.log({f"figures/{k}": wandb.Image(str(p)) for k, p in paths.items()})
            return
        from matplotlib.image import imread

        for name, path in paths.items():
            experiment.add_image(f"figures/{name}", imread(path)[..., :3], step, dataformats="HWC")
        experiment.flush()

    def close(self) -> None:
        """Close ``metrics.csv`` and finish the wandb run / close the TensorBoard writer
        (also on a SIGTERM: the loops close their logger before exiting)."""
        if self.enabled:
            self._file.close()
        if self._backend is not None:
            experiment, self._backend = self._backend.experiment, None
            if hasattr(experiment, "finish"):
                experiment.finish()
            else:
                experiment.close()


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


def _tensorboard_logger(run_dir: Path, cfg: DictConfig):
    from torchrl.record.loggers.tensorboard import TensorboardLogger

    logger = TensorboardLogger(exp_name="tb", log_dir=str(run_dir))  # run_dir/tb
    logger.log_hparams(_flat(OmegaConf.to_container(cfg, resolve=True, enum_to_str=True)))
    return logger


def _flat(tree: dict, prefix: str = "") -> dict[str, float | int | str | bool]:
    """Dotted leaves, as TensorBoard's hparams take them (lists and nulls as text)."""
    out: dict[str, float | int | str | bool] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out |= _flat(value, f"{prefix}{key}.")
        else:
            keep = isinstance(value, bool | int | float | str)
            out[f"{prefix}{key}"] = value if keep else str(value)
    return out


def evaluation_figures(run_root: Path, tag: str) -> dict[str, Path]:
    """The figures of evaluation ``eval/<tag>.npz`` for a logger's images: its robot paths on
    the evaluation lake (``plots/eval_trajectories.png``, redrawn at each evaluation), and every
    figure already in ``plots/``."""
    import numpy as np

    import envs
    from physdreamer.results.plots import trajectories

    plots = run_root / "plots"
    with np.load(run_root / "eval" / f"{tag}.npz") as arrays:
        pose = arrays["pose"]
    lake = envs.evaluation_lake()
    trajectories({tag: pose}, lake.shore, lake.follow_line, plots / "eval_trajectories.png")
    return {p.stem: p for p in sorted(plots.glob("*.png"))}
