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
    """A replay with data but no checkpoint. If no checkpoint was ever completed in the folder
    (no ``checkpoint.pt.prev`` either: the run died before or while writing its first one, as
    a preempted job can), nothing protected it: it is discarded and the run starts again, so a
    requeued job goes on by itself. A checkpoint that existed and is gone (its ``.prev`` is
    there) is refused, the replay kept, unless ``fresh`` (``resume_fresh=true``) says to discard
    it (the metrics restart too: there are no checkpointed rows to keep)."""
    ever = run.checkpoint.with_name(run.checkpoint.name + ".prev").exists()
    if ever and not fresh:
        raise FileNotFoundError(
            f"{run.root} has a replay but no checkpoint.pt, although it had one "
            f"({run.checkpoint.name}.prev is there), so it cannot be resumed; the replay was left "
            f"untouched. Restore checkpoint.pt (e.g. from its .prev), or rerun with "
            f"resume_fresh=true to discard {run.replay} and the metrics and train afresh in this "
            f"folder, or start a new run folder"
        )
    why = "resume_fresh" if ever else "no checkpoint was ever completed here"
    print(f"[physdreamer] {why}: discarding {run.replay} and the metrics, training afresh")
    shutil.rmtree(run.replay)
