"""What a run says on the console besides its progress: the summary at the end of a training
(the final evaluation, the time to competence, where the plots and the checkpoint are)."""

from __future__ import annotations

from pathlib import Path

from physdreamer.results.folders import read_metrics
from physdreamer.runs.run import Run

#: competence: an evaluation at least this good (r_distance, r_velocity) ...
COMPETENT = (2.0, 0.8)
#: ... that every later evaluation keeps at least at this
KEPT = (1.5, 0.7)
_DISTANCE, _VELOCITY = "eval/reward_distance_mean", "eval/reward_velocity_mean"


def evaluations(metrics: Path) -> list[dict[str, float]]:
    """The training evaluations of ``metrics.csv`` in step order: ``step``, ``updates``, the
    mean rewards and ``wall_s`` (the training wall time at that evaluation, when logged)."""
    rows: dict[int, dict[str, float]] = {}
    for row in read_metrics(metrics):
        if row["name"] in (_DISTANCE, _VELOCITY, "time/wall_s"):
            step = row["step"]
            entry = rows.setdefault(step, {"step": step, "updates": row["updates"]})
            entry[row["name"]] = row["value"]
    return [rows[s] for s in sorted(rows) if _DISTANCE in rows[s] and _VELOCITY in rows[s]]


def competence(evals: list[dict[str, float]]) -> dict[str, float] | None:
    """The first evaluation with r_distance >= 2.0 and r_velocity >= 0.8 that every later one
    keeps at >= 1.5 and >= 0.7 (:data:`COMPETENT`, :data:`KEPT`); None if there is none."""
    for i, entry in enumerate(evals):
        if entry[_DISTANCE] >= COMPETENT[0] and entry[_VELOCITY] >= COMPETENT[1]:
            later = evals[i + 1:]
            if all(e[_DISTANCE] >= KEPT[0] and e[_VELOCITY] >= KEPT[1] for e in later):
                return entry
    return None


def training_summary(run: Run) -> str:
    """The lines printed at the end of a training: the final evaluation, the time to
    competence (env steps, updates, wall time) if reached, the plots and the checkpoint."""
    lines = [f"[physdreamer] done: {run.root}"]
    evals = evaluations(run.metrics) if run.metrics.is_file() else []
    if evals:
        last = evals[-1]
        lines.append(
            f"  final evaluation at {last['step']} env steps, {last['updates']} updates: "
            f"r_distance {last[_DISTANCE]:.3f}, r_velocity {last[_VELOCITY]:.3f}"
        )
        reached = competence(evals)
        if reached is None:
            lines.append(
                f"  competence (r_distance >= {COMPETENT[0]}, r_velocity >= {COMPETENT[1]}, kept "
                f">= {KEPT[0]} / {KEPT[1]}): not reached"
            )
        else:
            wall = reached.get("time/wall_s")
            when = f", {wall / 60:.1f} min of training" if wall is not None else ""
            lines.append(
                f"  competent from {reached['step']} env steps, {reached['updates']} updates{when}"
            )
    plots = sorted(run.plots.glob("*.png")) if run.plots.is_dir() else []
    for plot in plots:
        lines.append(f"  plot: {plot}")
    if run.checkpoint.is_file():
        lines.append(f"  checkpoint: {run.checkpoint}")
    return "\n".join(lines)
