"""Figures of a run (PNG): learning curves, reward-component box plots (paper Figs. 4-5),
trajectories on the evaluation lake (Fig. 5c), proprio prediction (Fig. 2)."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from physdreamer.logging import read_metrics  # noqa: E402

PROPRIO_NAMES = ("forward u [m/s]", "lateral v [m/s]", "angular r [rad/s]")


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def learning_curves(metrics_csv: str | Path, path: str | Path) -> Path:
    """Train losses against updates (left) and eval reward components against env steps;
    a panel with nothing to show (no train or no eval rows yet) stays empty."""
    series: dict[str, list[tuple[int, float]]] = defaultdict(list)
    for row in read_metrics(metrics_csv):
        x = row["updates"] if row["name"].startswith("train/") else row["step"]
        series[row["name"]].append((x, row["value"]))
    losses = sorted(k for k in series if k.startswith("train/loss"))
    evals = [f"eval/{c}_mean" for c in ("reward_distance", "reward_velocity")]
    fig, (ax_l, ax_e) = plt.subplots(1, 2, figsize=(11, 4))
    for name in losses:
        x, y = zip(*series[name], strict=True)
        ax_l.plot(x, y, label=name.removeprefix("train/"))
    ax_l.set(xlabel="updates", ylabel="loss", title="training losses")
    if losses:
        ax_l.legend(fontsize=7)
    evals = [name for name in evals if series.get(name)]
    for name in evals:
        x, y = zip(*series[name], strict=True)
        ax_e.plot(x, y, marker="o", label=name.removeprefix("eval/"))
    ax_e.set(xlabel="env steps", ylabel="reward (mean after warm-up)", title="evaluation")
    if evals:
        ax_e.legend(fontsize=8)
    return _save(fig, path)


def reward_boxplot(
    conditions: Mapping[str, Mapping[str, np.ndarray]], path: str | Path, warmup: int = 50
) -> Path:
    """Box plots of ``reward_velocity`` and ``reward_distance`` per condition (Figs. 4, 5).

    ``conditions`` maps a label (e.g. "physdreamer / damping_x2") to the arrays of an eval ``.npz``.
    """
    labels = list(conditions)
    fig, axes = plt.subplots(1, 2, figsize=(max(6, 1.4 * len(labels) + 3), 4.2))
    for ax, key in zip(axes, ("reward_velocity", "reward_distance"), strict=True):
        data = [np.asarray(conditions[c][key])[:, warmup:].ravel() for c in labels]
        ax.boxplot(data, showfliers=False)
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=30, ha="right", fontsize=8)
        ax.set_title(key)
        ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


def sharpest_turn(line: np.ndarray, window: int = 10) -> np.ndarray:
    """The point of a closed polyline ``[K, 2]`` where it turns most within ``window`` vertices
    (the hairpin of the evaluation lake)."""
    heading = np.unwrap(np.arctan2(*np.diff(np.vstack([line, line[:1]]), axis=0).T[::-1]))
    turn = np.abs(np.roll(heading, -window) - heading)
    turn[-window:] = 0.0
    return line[(int(np.argmax(turn)) + window // 2) % len(line)]


def trajectories(
    runs: Mapping[str, np.ndarray],
    shore: np.ndarray,
    follow_line: np.ndarray,
    path: str | Path,
    zoom: float = 18.0,
) -> Path:
    """Robot paths ``{label: pose [episodes, T, 3]}`` on the whole lake (left) and around its
    sharpest turn, ``zoom`` m either side (right: the hairpin, paper Fig. 5c)."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 6))
    ring = np.vstack([shore, shore[:1]])
    line = np.vstack([follow_line, follow_line[:1]])
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax in axes:
        ax.fill(ring[:, 0], ring[:, 1], color="#cfe3f5", zorder=0)
        ax.plot(ring[:, 0], ring[:, 1], color="#5b4a2f", lw=1.5, label="shore")
        ax.plot(line[:, 0], line[:, 1], "--", color="grey", lw=1, label="follow line (10 m)")
        for color, (label, pose) in zip(colors, runs.items(), strict=False):
            for i, episode in enumerate(np.asarray(pose)):
                ax.plot(
                    episode[:, 0],
                    episode[:, 1],
                    color=color,
                    lw=1,
                    alpha=0.8,
                    label=label if i == 0 else None,
                )
        ax.set_aspect("equal")
        ax.set(xlabel="x [m]", ylabel="y [m]")
    x, y = sharpest_turn(follow_line)
    axes[1].set_xlim(x - zoom, x + zoom)
    axes[1].set_ylim(y - zoom, y + zoom)
    axes[1].set_title("sharpest turn")
    axes[0].legend(fontsize=8, loc="best")
    return _save(fig, path)


def proprio_prediction(
    observed: np.ndarray,
    predicted: np.ndarray,
    truth: np.ndarray,
    path: str | Path,
    dt: float = 1.0 / 12.0,
) -> Path:
    """Fig. 2: ``observed [T0, 3]`` steps, then ``predicted`` vs ``truth`` ``[H, 3]`` open loop."""
    t0 = len(observed)
    t_obs = np.arange(t0) * dt
    t_pred = (t0 + np.arange(len(predicted))) * dt
    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(t_obs, observed[:, i], "k.-", label="observed")
        ax.plot(t_pred, truth[:, i], "k-", alpha=0.5, label="true")
        ax.plot(t_pred, predicted[:, i], "C3-", label="imagined")
        ax.axvline(t_pred[0] - dt / 2, color="grey", lw=0.8)
        ax.set_ylabel(PROPRIO_NAMES[i], fontsize=8)
    axes[0].legend(fontsize=8, ncol=3)
    axes[-1].set_xlabel("time [s]")
    return _save(fig, path)
