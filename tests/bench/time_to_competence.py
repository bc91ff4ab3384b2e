"""Time to competence (issue: the agent learns shore following on this machine).

Runs variants x seeds through ``launch.py`` (at most ``--parallel`` at a time, one torch thread
each), or only reads run folders that exist (``--read``), then prints one row per run: wall
minutes, env steps and updates to competence, and the final evaluation; and writes a learning
curve PNG with every run (``--plot``).

Competence: the first evaluation with r_distance >= 2.0 and r_velocity >= 0.8 (evaluation lake,
spawn on the line, 50-step warm-up), counted only if every later evaluation keeps r_velocity >= 0.7
and r_distance >= 1.5. Wall time is the run's ``time/wall_s`` (training, resumes included), plus
its pretraining's for a frozen slot pretrained in the run (``dynamics.checkpoint=pretrain``).

    python tests/bench/time_to_competence.py --out /tmp/ttc --seeds 0 1 2 \\
        --variant default= --variant frozen="dynamics=frozen dynamics.checkpoint=pretrain"
    python tests/bench/time_to_competence.py --read /tmp/ttc/*/ --plot curves.png
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from physdreamer.results.folders import read_metrics  # noqa: E402
from physdreamer.runs.console import COMPETENT, competence  # noqa: E402

R_DIST, R_VEL = "eval/reward_distance_mean", "eval/reward_velocity_mean"
#: the bar an evaluation meets (r_distance, r_velocity): ``physdreamer.runs.console``'s
BAR = dict(zip((R_DIST, R_VEL), COMPETENT, strict=True))


def pretrain_wall_s(run: Path) -> float:
    """Seconds the run's own pretraining took (``run/dynamics/``; 0 without one)."""
    path = run / "dynamics" / "metrics.csv"
    walls = [float(r["value"]) for r in read_metrics(path) if r["name"] == "time/wall_s"] \
        if path.exists() else []
    return walls[-1] if walls else 0.0


def evaluations(run: Path) -> list[dict[str, float]]:
    """Each evaluation of a run: env steps, updates, wall seconds (its pretraining's included),
    r_distance, r_velocity."""
    rows: dict[tuple[int, int], dict[str, float]] = defaultdict(dict)
    before = pretrain_wall_s(run)
    for row in read_metrics(run / "metrics.csv"):
        if row["name"] in (R_DIST, R_VEL, "time/wall_s"):
            rows[int(row["step"]), int(row["updates"])][row["name"]] = float(row["value"])
    config = run / ".hydra" / "config.yaml"
    out = []
    for (step, updates), values in sorted(rows.items()):
        if R_DIST in values:
            wall = values.get("time/wall_s", 0.0 if step == 0 else None)  # 0: the untrained agent
            saved = run / "eval" / f"step_{step:06d}.npz"
            if wall is None:  # a run from before time/wall_s: its evaluation file's age
                known = saved.exists() and config.exists()
                wall = saved.stat().st_mtime - config.stat().st_mtime if known else float("nan")
            out.append(dict(step=step, updates=updates, wall_s=before + wall,
                            **{R_DIST: values[R_DIST], R_VEL: values[R_VEL]}))
    return out


def launch(runs: list[tuple[str, str, int, Path]], parallel: int) -> None:
    """``(variant, overrides, seed, folder)``; folders with a finished run are skipped, killed
    ones resume."""
    pending, active = list(runs), []
    env = os.environ | {"WANDB_MODE": "offline", "OMP_NUM_THREADS": "1"}
    while pending or active:
        while pending and len(active) < parallel:
            name, overrides, seed, folder = pending.pop(0)
            if (folder / "plots" / "learning_curves.png").exists():
                continue
            command = [sys.executable, str(ROOT / "launch.py"), f"seed={seed}", "threads=1",
                       "progress=false", *overrides.split()]
            command.append(f"resume={folder}" if (folder / "checkpoint.pt").exists()
                           else f"hydra.run.dir={folder}")
            folder.parent.mkdir(parents=True, exist_ok=True)
            log = open(folder.parent / f"{folder.name}.log", "a")
            print(f"[ttc] start {name} seed {seed}: {' '.join(command[2:])}", flush=True)
            active.append(subprocess.Popen(command, cwd=ROOT, env=env, stdout=log, stderr=log))
        time.sleep(5)
        for process in [p for p in active if p.poll() is not None]:
            active.remove(process)
            if process.returncode:
                print(f"[ttc] exit {process.returncode}: {' '.join(process.args[2:])}", flush=True)


def table(runs: list[Path]) -> str:
    lines = [
        "| run | competent at (min) | env steps | updates | evals after | final r_distance "
        "| final r_velocity | last eval: min / env steps / updates |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        evals = evaluations(run)
        if not evals:
            lines.append(f"| {run.name} | no evaluation yet | | | | | | |")
            continue
        hit, last = competence(evals), evals[-1]
        later = sum(e["step"] > hit["step"] for e in evals) if hit else 0
        reached = (
            f"{hit['wall_s'] / 60:.1f} | {hit['step']} | {hit['updates']} | {later}"
            if hit else f"not reached by {last['wall_s'] / 60:.0f} min | - | - | - "
        )
        lines.append(
            f"| {run.name} | {reached} | {last[R_DIST]:.3f} | {last[R_VEL]:.3f} "
            f"| {last['wall_s'] / 60:.1f} / {last['step']} / {last['updates']} |"
        )
    return "\n".join(lines)


#: the learning-run curves' lowest y values (r_distance, r_velocity): lower ones are clipped
#: at the edge and marked (a triangle), as the figure's note says
PLOT_FLOOR = {R_DIST: -5.0, R_VEL: -0.5}


def run_label(run: Path, labels: dict[str, str]) -> str:
    """A run's name in the legend: ``labels[folder name]`` (``--label NAME=LABEL``), else the
    folder name with ``_s<seed>`` as ", seed <seed>" and underscores as spaces."""
    if run.name in labels:
        return labels[run.name]
    stem, _, seed = run.name.rpartition("_s")
    if stem and seed.isdigit():
        return f"{stem.replace('_', ' ')}, seed {seed}"
    return run.name.replace("_", " ")


def plot(runs: list[Path], path: Path, labels: dict[str, str] | None = None) -> None:
    """Each run's evaluations against wall minutes, r_distance and r_velocity side by side in
    the figures' style (``physdreamer.results.style``); the competence bar dashed; values under
    :data:`PLOT_FLOOR` drawn at the floor with a triangle."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from physdreamer.results.style import apply_style, metric

    apply_style()
    labels = labels or {}
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2), layout="constrained")
    clipped = False
    for i, run in enumerate(runs):
        evals = evaluations(run)
        minutes = np.array([e["wall_s"] / 60 for e in evals])
        color = f"C{i % 10}"
        for ax, key in zip(axes, (R_DIST, R_VEL), strict=True):
            values = np.array([e[key] for e in evals])
            low = values < PLOT_FLOOR[key]
            clipped |= bool(low.any())
            ax.plot(minutes, np.maximum(values, PLOT_FLOOR[key]), marker=".", color=color,
                    label=run_label(run, labels))
            ax.plot(minutes[low], np.full(low.sum(), PLOT_FLOOR[key]), "v", color=color, ms=8)
    bars = []
    for ax, key in zip(axes, (R_DIST, R_VEL), strict=True):
        bars.append(ax.axhline(BAR[key], color="k", ls="--", lw=1.2,
                               label=f"competence bar ({BAR[key]})"))
        ax.set(xlabel="wall time (min, 2-core CPU)", ylabel=metric(key).axis,
               title=f"evaluation {metric(key).name}")
        ax.set_ylim(PLOT_FLOOR[key] - 0.05 * (3 - PLOT_FLOOR[key]), None)
    axes[1].legend(loc="lower right")
    axes[0].legend(handles=bars[:1], loc="lower right")  # the runs' colours: on the right
    note = f"; ▼: below {PLOT_FLOOR[R_DIST]} / {PLOT_FLOOR[R_VEL]}, drawn at it" \
        if clipped else ""
    fig.suptitle(f"Learning runs: evaluation on the evaluation lake against wall time{note}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    print(f"[ttc] wrote {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--variant", action="append", default=[],
                        help="name=overrides (space-separated Hydra overrides; empty = default)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", type=Path, default=Path("/tmp/physdreamer-ttc"))
    parser.add_argument("--parallel", type=int, default=2)
    parser.add_argument("--read", type=Path, nargs="*", help="only read these run folders")
    parser.add_argument("--plot", type=Path, help="learning-curve PNG of every run")
    parser.add_argument("--label", action="append", default=[],
                        help="NAME=LABEL: the legend's name of run folder NAME (--plot)")
    args = parser.parse_args()
    if args.read:
        runs = [r for r in args.read if (r / "metrics.csv").exists()]
    else:
        variants = [v.split("=", 1) for v in (args.variant or ["default="])]
        jobs = [(name, overrides, seed, args.out / f"{name}_s{seed}")
                for name, overrides in variants for seed in args.seeds]
        launch(jobs, args.parallel)
        runs = [job[3] for job in jobs]
    print(table(runs))
    if args.plot:
        plot(runs, args.plot, dict(x.split("=", 1) for x in args.label))


if __name__ == "__main__":
    main()
