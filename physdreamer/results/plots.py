"""Figures (PNG) of a run: learning curves, reward-component box plots (paper Figs. 4-5),
trajectories on the evaluation lake (Fig. 5c), proprio prediction (Fig. 2); and of a report
over many runs (``mode=report``): grouped robustness boxes (Fig. 4), transfer (Fig. 5),
open-loop prediction errors (Fig. 2)."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.patches  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from envs.lakes import sharpest_turn_index  # noqa: E402
from physdreamer.results.folders import read_metrics  # noqa: E402

PROPRIO_NAMES = ("forward u [m/s]", "lateral v [m/s]", "angular r [rad/s]")


def _save(fig, path: str | Path, layout: bool = True) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if layout:
        fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def metric_family(name: str) -> str:
    """The learning-curve panel of a ``metrics.csv`` name: each ``train/loss_*`` its own
    (their scales differ by orders of magnitude: the value loss runs in the hundreds), the KLs
    together, the gradient norms together, any other train metric its own; the evaluation's
    ``r_distance`` and ``r_velocity`` one panel each (mean with its q10-q90 band)."""
    key = name.split("/", 1)[-1]
    if name.startswith("eval/"):
        return "eval " + key.rsplit("_", 1)[0]
    for family in ("kl_", "grad_norm_"):
        if key.startswith(family):
            return family.rstrip("_")
    return key


#: the evaluation's panels of :func:`learning_curves`
EVAL_CURVES = ("reward_distance", "reward_velocity")


def learning_curves(metrics_csv: str | Path, path: str | Path, columns: int = 4) -> Path:
    """One panel per metric family (:func:`metric_family`): train metrics against updates,
    the evaluation's mean reward components (q10-q90 shaded) and the collected steps' against
    env steps. A file with no train or no eval rows yet gives the panels it has (an empty one
    when none)."""
    series: dict[str, list[tuple[int, float]]] = defaultdict(list)
    for row in read_metrics(metrics_csv):
        x = row["updates"] if row["name"].startswith("train/") else row["step"]
        series[row["name"]].append((x, row["value"]))
    panels: dict[str, list[str]] = defaultdict(list)
    train = sorted(k for k in series if k.startswith("train/"))
    for name in sorted(train, key=lambda k: (not k.startswith("train/loss"), k)):  # losses first
        panels[metric_family(name)].append(name)
    for component in EVAL_CURVES:
        for name in (f"eval/{component}_mean", f"collect/{component}"):  # + the training steps'
            if series.get(name):
                panels[f"eval {component}"].append(name)
    rows = max(1, -(-len(panels) // columns))
    fig, axes = plt.subplots(rows, columns, figsize=(3.4 * columns, 2.6 * rows), squeeze=False)
    for ax, (title, names) in zip(axes.flat, panels.items(), strict=False):
        for name in names:
            x, y = map(np.asarray, zip(*series[name], strict=True))
            evaluation = name.startswith("eval/")
            label = name.split("/")[0] if title.startswith("eval") else name.split("/")[-1]
            ax.plot(x, y, marker="o" if evaluation else None, ms=3, label=label)
            low, high = (series.get(name.replace("_mean", q), []) for q in ("_q10", "_q90"))
            if evaluation and len(low) == len(high) == len(x):
                ax.fill_between(x, [v for _, v in low], [v for _, v in high], alpha=0.25)
        if title == "grad_norm" and all(v > 0 for n in names for _, v in series[n]):
            ax.set_yscale("log")  # the model's norm is 100x the others'
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("env steps" if title.startswith("eval") else "updates", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        if len(names) > 1:
            ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(panels) :]:
        ax.axis("off")
    if not panels:
        axes.flat[0].set_title("no metrics yet", fontsize=9)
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


def draw_trajectories(
    axes,
    runs: Mapping[str, np.ndarray],
    shore: np.ndarray,
    follow_line: np.ndarray,
    zoom: float = 18.0,
    colors: Mapping[str, str] | None = None,
    legend: bool = True,
) -> None:
    """Robot paths ``{label: pose [episodes, T, 3]}`` on two axes: the whole lake, and its
    sharpest turn ``zoom`` m either side (the hairpin, paper Fig. 5c). ``colors``: a colour per
    label (default: the colour cycle in order)."""
    ring = np.vstack([shore, shore[:1]])
    line = np.vstack([follow_line, follow_line[:1]])
    cycle = _colors()
    colors = colors or {label: cycle[i % len(cycle)] for i, label in enumerate(runs)}
    for ax in axes:
        ax.fill(ring[:, 0], ring[:, 1], color="#cfe3f5", zorder=0)
        ax.plot(ring[:, 0], ring[:, 1], color="#5b4a2f", lw=1.5, label="shore")
        ax.plot(line[:, 0], line[:, 1], "--", color="grey", lw=1, label="follow line (10 m)")
        for label, pose in runs.items():
            for i, episode in enumerate(np.asarray(pose)):
                ax.plot(
                    episode[:, 0],
                    episode[:, 1],
                    color=colors[label],
                    lw=1,
                    alpha=0.8,
                    label=label if i == 0 else None,
                )
        ax.set_aspect("equal")
        ax.set(xlabel="x [m]", ylabel="y [m]")
    x, y = follow_line[sharpest_turn_index(follow_line)]
    axes[1].set_xlim(x - zoom, x + zoom)
    axes[1].set_ylim(y - zoom, y + zoom)
    axes[1].set_title("sharpest turn")
    if legend:
        axes[0].legend(fontsize=8, loc="best")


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
    draw_trajectories(axes, runs, shore, follow_line, zoom)
    return _save(fig, path)


def _colors() -> list[str]:
    return plt.rcParams["axes.prop_cycle"].by_key()["color"]


def _grouped_boxes(
    ax,
    data: Mapping[str, Mapping[str, np.ndarray]],
    groups: list[str],
    metric_label: str,
) -> None:
    """On ``ax``: at each x tick (a key of ``data``), one box per group present there,
    in the colours of ``groups``' order; whiskers at the 5th/95th percentiles, no fliers."""
    colors = _colors()
    ticks = list(data)
    width = 0.8 / max(1, len(groups))
    for j, group in enumerate(groups):
        positions = [i - 0.4 + width * (j + 0.5) for i, t in enumerate(ticks) if group in data[t]]
        values = [np.asarray(data[t][group]) for t in ticks if group in data[t]]
        if not values:
            continue
        boxes = ax.boxplot(
            values,
            positions=positions,
            widths=width * 0.85,
            whis=(5, 95),
            showfliers=False,
            patch_artist=True,
            manage_ticks=False,
        )
        for patch in boxes["boxes"]:
            patch.set(facecolor=colors[j % len(colors)], alpha=0.6, edgecolor="black")
        for median in boxes["medians"]:
            median.set(color="black")
    ax.set_xticks(range(len(ticks)), ticks, rotation=20, ha="right", fontsize=8)
    ax.set_xlim(-0.6, len(ticks) - 0.4)
    ax.set_ylabel(metric_label)
    ax.grid(axis="y", alpha=0.3)


def _group_legend(fig, groups: list[str]) -> None:
    """The groups' colours under the panels, one group a line (names are long)."""
    colors = _colors()
    handles = [
        matplotlib.patches.Patch(facecolor=colors[j % len(colors)], alpha=0.6, label=g)
        for j, g in enumerate(groups)
    ]
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=1, fontsize=8)


def robustness_boxplot(
    steps: Mapping[str, Mapping[str, Mapping[str, np.ndarray]]],
    path: str | Path,
    metrics: tuple[str, ...] = ("reward_distance", "reward_velocity"),
) -> Path:
    """Paper Fig. 4: per metric a panel with the conditions on the x axis and, at each, one
    box per agent group. ``steps[condition][group][metric]``: the per-step values ``[N]``
    (after the warm-up, every episode and seed pooled)."""
    conditions = list(steps)
    groups = list(dict.fromkeys(g for c in conditions for g in steps[c]))
    width = max(5.0, 0.45 * len(conditions) * len(groups) + 1.5)
    height = 4.2 + 0.2 * len(groups)
    fig, axes = plt.subplots(
        1, len(metrics), figsize=(width * len(metrics), height), squeeze=False, layout="constrained"
    )
    for ax, metric in zip(axes[0], metrics, strict=True):
        data = {c: {g: v[metric] for g, v in steps[c].items()} for c in conditions}
        _grouped_boxes(ax, data, groups, metric)
        ax.set_title(f"{metric} per step (whiskers: 5-95 %)", fontsize=9)
    _group_legend(fig, groups)
    return _save(fig, path, layout=False)


def transfer_figure(
    steps: Mapping[str, Mapping[str, np.ndarray]],
    poses: Mapping[str, np.ndarray],
    shore: np.ndarray,
    follow_line: np.ndarray,
    path: str | Path,
    metrics: tuple[str, str] = ("reward_velocity", "reward_distance"),
) -> Path:
    """Paper Fig. 5: a box per group of each metric's per-step values (``steps[group]
    [metric]``: ``[N]``) above the paths ``poses[label]`` (``[episodes, T, 3]``, labels among
    the groups) on the lake and around its sharpest turn (left out when ``poses`` is empty)."""
    groups = list(steps)
    rows = 2 if poses else 1
    fig, axes = plt.subplots(
        rows,
        2,
        figsize=(11, 4.2 * rows + 0.2 * len(groups)),
        squeeze=False,
        layout="constrained",
    )
    for ax, metric in zip(axes[0], metrics, strict=True):
        _grouped_boxes(ax, {metric: {g: steps[g][metric] for g in groups}}, groups, metric)
        ax.set_xticks([])
        ax.set_title(f"{metric} per step (whiskers: 5-95 %)", fontsize=9)
    if poses:
        cycle = _colors()
        colors = {g: cycle[j % len(cycle)] for j, g in enumerate(groups)}
        draw_trajectories(axes[1], poses, shore, follow_line, colors=colors, legend=False)
        axes[1][0].set_title("first seed's paths", fontsize=9)
    _group_legend(fig, groups)
    return _save(fig, path, layout=False)


def prediction_errors_plot(
    model: Mapping[str, np.ndarray],
    constant: Mapping[str, np.ndarray],
    path: str | Path,
    dt: float = 1.0 / 12.0,
) -> Path:
    """Fig. 2 in numbers: mean absolute open-loop error per predicted step ``[H, 3]`` of each
    ``model[label]`` (solid) and constant velocity ``constant[label]`` (dashed), one panel per
    proprio component u, v, r."""
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, ax in enumerate(axes):
        for j, (label, errors) in enumerate(model.items()):
            t = (np.arange(len(errors)) + 1) * dt
            ax.plot(t, errors[:, i], color=colors[j % len(colors)], label=label)
        for j, (label, errors) in enumerate(constant.items()):
            t = (np.arange(len(errors)) + 1) * dt
            ax.plot(t, errors[:, i], "--", color="k", alpha=0.4 + 0.6 / (j + 1), label=label)
        ax.set(xlabel="time predicted [s]", title=f"|error| of {PROPRIO_NAMES[i]}")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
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
