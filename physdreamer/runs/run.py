"""The run folder: where a run keeps its checkpoint, replay, metrics, evaluations and plots, and
the checks that guard it (free disk space, a replay left without a checkpoint)."""

from __future__ import annotations

import errno
import shutil
from pathlib import Path


class Run:
    """The run folder: checkpoint, replay, metrics, eval trajectories, plots."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.checkpoint = self.root / "checkpoint.pt"
        self.replay = self.root / "replay"
        self.metrics = self.root / "metrics.csv"
        self.evals = self.root / "eval"
        self.plots = self.root / "plots"


def check_free_space(run: Run, reserve_mb: int) -> None:
    """Refuse to write (replay memmaps grow into a full disk as a SIGBUS, with no message) when
    less than ``reserve_mb`` MB are free where ``run`` lives; the last checkpoint is intact."""
    free = shutil.disk_usage(run.root).free
    if free < reserve_mb * 2**20:
        raise OSError(
            errno.ENOSPC,
            f"only {free / 2**20:.0f} MB free on the disk of {run.root}, less than "
            f"train.disk_reserve_mb={reserve_mb}: stopped before writing the next episode; the "
            f"last checkpoint is intact. Free some space, then continue with resume={run.root}",
        )


def discard_orphan_replay(run: Run, fresh: bool) -> None:
    """A replay with data but no checkpoint (deleted, or the run died before its first one)
    cannot be resumed: refuse, keeping it, unless ``fresh`` (``resume_fresh=true``) says to
    delete it (the metrics restart too: there are no checkpointed rows to keep)."""
    if not fresh:
        raise FileNotFoundError(
            f"{run.root} has a replay but no checkpoint.pt (deleted, or the run died before its "
            f"first checkpoint), so it cannot be resumed; the replay was left untouched. Restore "
            f"checkpoint.pt, or rerun with resume_fresh=true to discard {run.replay} and the "
            f"metrics and train afresh in this folder, or start a new run folder"
        )
    print(f"[physdreamer] resume_fresh: discarding {run.replay} and the metrics, training afresh")
    shutil.rmtree(run.replay)
