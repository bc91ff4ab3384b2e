"""Figures (PNG) of a run: reward-component box plots (paper Figs. 4-5),
trajectories on the evaluation lake (Fig. 5c), proprio prediction (Fig. 2); and of a report
over many runs (``mode=report``): grouped robustness boxes (Fig. 4), transfer (Fig. 5),
open-loop prediction errors (Fig. 2)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.patches  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from envs.lakes import sharpest_turn_index  # noqa: E402
from physdreamer.results.style import (  # noqa: E402
    BOX_METRICS,
    apply_style,
    condition_name,
    metric,
)

apply_style()

PROPRIO_NAMES = ("forward u [m/s]", "lateral v [m/s]", "angular r [rad/s]")


def save_figure(fig, path: str | Path, layout: bool = True) -> Path:
    """Write ``fig`` as a PNG at ``path`` (its folder made), then close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if layout:
        fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path



def reward_boxplot(
    conditions: Mapping[str, Mapping[str, np.ndarray]], path: str | Path, warmup: int = 50
) -> Path:
    """Box plots of ``reward_distance`` and ``reward_velocity`` (left to right), one box per
    condition, over every step after ``warmup`` (Figs. 4, 5 for one run).

    ``conditions`` maps a label (e.g. "physdreamer / damping_x2") to the arrays of an eval
    ``.npz``.
    """
    labels = list(conditions)
    fig, axes = plt.subplots(
        1, 2, figsize=(max(8, 1.6 * len(labels) + 5), 4.8), layout="constrained"
    )
    colors = group_colors(labels)
    notes = [f"every step after the {warmup}-step warm-up", BOX_NOTE]
    for ax, key in zip(axes, BOX_METRICS, strict=True):
        data = {c: {c: np.asarray(conditions[c][key])[:, warmup:].ravel()} for c in labels}
        notes += _grouped_boxes(ax, data, labels, metric(key).axis, colors)
        ax.set_title(f"{metric(key).name} per step")
    fig.suptitle("; ".join(notes), fontsize=10)
    return save_figure(fig, path, layout=False)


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
        axes[0].legend(loc="best")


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
    return save_figure(fig, path)


def _colors() -> list[str]:
    return plt.rcParams["axes.prop_cycle"].by_key()["color"]


#: what a box of :func:`_grouped_boxes` shows
BOX_NOTE = "boxes: 25-75 %, whiskers: 5-95 %, ◆ median"


def _grouped_boxes(
    ax,
    data: Mapping[str, Mapping[str, np.ndarray]],
    groups: list[str],
    metric_label: str,
    colors: Mapping[str, str],
    tick_names: Mapping[str, str] | None = None,
) -> list[str]:
    """On ``ax``: at each x tick (a key of ``data``, labelled by ``tick_names`` or itself), one
    box per group present there, side by side in ``groups``' order, in ``colors[group]``;
    whiskers at the 5th/95th percentiles, no fliers, the median a diamond (visible when a box
    collapses to a line). The y range covers the boxes and whiskers except a whisker reaching
    more than 1.5 times the boxes' span below or above them: that one is clipped at the edge
    and marked by a triangle; returns a note per clipped whisker ([] when none)."""
    ticks = list(data)
    width = 0.8 / max(1, max((len(data[t]) for t in ticks), default=1))
    boxes = []  # (position, label for notes, group, values)
    names = tick_names or {}
    for i, t in enumerate(ticks):
        present = [g for g in groups if g in data[t] and len(data[t][g])]
        for j, g in enumerate(present):
            label = g if g == t else f"{g}, {names.get(t, t)}"
            boxes.append((i - width * len(present) / 2 + width * (j + 0.5), label, g,
                          np.asarray(data[t][g], dtype=float)))
    for position, _, group, values in boxes:
        drawn = ax.boxplot(
            [values],
            positions=[position],
            widths=width * 0.85,
            whis=(5, 95),
            showfliers=False,
            patch_artist=True,
            manage_ticks=False,
        )
        drawn["boxes"][0].set(facecolor=colors[group], alpha=0.6, edgecolor="black")
        drawn["medians"][0].set(color="black")
        ax.plot(position, np.median(values), "D", ms=6, mfc=colors[group], mec="black", zorder=3)
    ax.set_xticks(range(len(ticks)), [names.get(t, t) for t in ticks],
                  rotation=20 if len(ticks) > 2 else 0, ha="right" if len(ticks) > 2 else "center")
    ax.set_xlim(-0.6, len(ticks) - 0.4)
    ax.set_ylabel(metric_label)
    ax.grid(axis="x", visible=False)
    return _clip_whiskers(ax, boxes)


def _clip_whiskers(ax, boxes: list[tuple[float, str, str, np.ndarray]]) -> list[str]:
    """The y range of :func:`_grouped_boxes`; the notes of the whiskers it clips."""
    if not boxes:
        return []
    q = np.array([np.percentile(v, (5, 25, 75, 95)) for *_, v in boxes])
    low, high = q[:, 1].min(), q[:, 2].max()
    span = max(high - low, 1e-6)
    bottom = max(q[:, 0].min(), low - 1.5 * span)
    top = min(q[:, 3].max(), high + 1.5 * span)
    pad = 0.06 * (top - bottom) or 0.05
    ax.set_ylim(bottom - pad, top + pad)
    notes = []
    for (position, label, *_), (q5, _, _, q95) in zip(boxes, q, strict=True):
        for value, edge, marker, sign in ((q5, bottom, "v", "▼"), (q95, top, "^", "▲")):
            if (marker == "v" and value < edge) or (marker == "^" and value > edge):
                ax.plot(position, edge - pad / 2 if marker == "v" else edge + pad / 2, marker,
                        color="black", ms=8, clip_on=False, zorder=4)
                notes.append(f"{sign} {label}: whisker to {value:.1f}, clipped at the edge")
    return notes


def _legend(fig, groups: list[str], colors: Mapping[str, str], title: str) -> None:
    """The groups' colours under the panels, the box note (``title``) above them."""
    handles = [
        matplotlib.patches.Patch(facecolor=colors[g], alpha=0.6, edgecolor="black", label=g)
        for g in groups
    ]
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=min(len(groups), 4),
                   title=title, title_fontsize=10)


def group_colors(groups: list[str]) -> dict[str, str]:
    """A colour per group, the colour cycle in ``groups``' order."""
    cycle = _colors()
    return {g: cycle[j % len(cycle)] for j, g in enumerate(groups)}


def robustness_boxplot(
    steps: Mapping[str, Mapping[str, Mapping[str, np.ndarray]]],
    path: str | Path,
    metrics: tuple[str, ...] = BOX_METRICS,
    seeds: str = "",
) -> Path:
    """Paper Fig. 4: per metric a panel (r_distance, then r_velocity) with the conditions on
    the x axis in ``steps``' order and, at each, one box per agent group (in the order they
    first appear). ``steps[condition][group][metric]``: the per-step values ``[N]`` (after the
    warm-up, every episode and seed pooled); ``seeds``: the number of seeds in words ("n = 3
    seeds"), in the title."""
    conditions = list(steps)
    groups = list(dict.fromkeys(g for c in conditions for g in steps[c]))
    colors = group_colors(groups)
    width = max(6.0, 0.5 * len(conditions) * len(groups) + 2.5)
    fig, axes = plt.subplots(
        1, len(metrics), figsize=(width * len(metrics), 5.6), squeeze=False, layout="constrained"
    )
    notes = []
    for ax, key in zip(axes[0], metrics, strict=True):
        data = {c: {g: v[key] for g, v in steps[c].items() if key in v} for c in conditions}
        names = {c: condition_name(c) for c in conditions}
        notes += _grouped_boxes(ax, data, groups, metric(key).axis, colors, names)
        ax.set_title(f"{metric(key).name} per step")
        ax.set_xlabel("evaluation condition")
    title = "Robustness: reward components per step under each condition"
    fig.suptitle(f"{title} ({seeds})" if seeds else title)
    _legend(fig, groups, colors, "; ".join([BOX_NOTE, *notes]))
    return save_figure(fig, path, layout=False)


def transfer_figure(
    steps: Mapping[str, Mapping[str, np.ndarray]],
    poses: Mapping[str, np.ndarray],
    shore: np.ndarray,
    follow_line: np.ndarray,
    path: str | Path,
    metrics: tuple[str, str] = BOX_METRICS,
    seeds: str = "",
    title: str = "Transfer: reward components per step on the target robot",
) -> Path:
    """Paper Fig. 5: per metric a panel (r_distance, then r_velocity) with a box per group (x
    tick labels: the groups, in ``steps``' order) of its per-step values (``steps[group]
    [metric]``: ``[N]``), above the paths ``poses[label]`` (``[episodes, T, 3]``, labels among
    the groups) on the lake and around its sharpest turn (left out when ``poses`` is empty);
    ``seeds``: the number of seeds in words, after ``title``."""
    groups = list(steps)
    colors = group_colors(groups)
    rows = 2 if poses else 1
    fig, axes = plt.subplots(
        rows, 2, figsize=(13, 5.2 * rows + 0.8), squeeze=False, layout="constrained"
    )
    notes = []
    for ax, key in zip(axes[0], metrics, strict=True):
        data = {g: {g: steps[g][key]} for g in groups if key in steps[g]}
        notes += _grouped_boxes(ax, data, groups, metric(key).axis, colors)
        ax.set_title(f"{metric(key).name} per step")
    if poses:
        draw_trajectories(axes[1], poses, shore, follow_line, colors=colors, legend=False)
        axes[1][0].set_title("paths on the evaluation lake (first seed)")
        axes[1][1].set_title("sharpest turn (first seed)")
    fig.suptitle(f"{title} ({seeds})" if seeds else title)
    _legend(fig, groups, colors, "; ".join([BOX_NOTE, *notes]))
    return save_figure(fig, path, layout=False)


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
    colors = _colors()
    for i, ax in enumerate(axes):
        for j, (label, errors) in enumerate(model.items()):
            t = (np.arange(len(errors)) + 1) * dt
            ax.plot(t, errors[:, i], color=colors[j % len(colors)], label=label)
        for j, (label, errors) in enumerate(constant.items()):
            t = (np.arange(len(errors)) + 1) * dt
            ax.plot(t, errors[:, i], "--", color="k", alpha=0.4 + 0.6 / (j + 1), label=label)
        name, unit = PROPRIO_NAMES[i].split(" [")
        ax.set(xlabel="time predicted (s)", ylabel=f"mean |error| ({unit[:-1]})",
               title=f"open-loop error of {name}")
    axes[0].legend()
    fig.suptitle("Open-loop prediction error: dynamics slot (solid) vs constant velocity (dashed)")
    return save_figure(fig, path)


def proprio_prediction(
    observed: np.ndarray,
    predicted: np.ndarray,
    truth: np.ndarray,
    path: str | Path,
    dt: float = 1.0 / 12.0,
    slot: str | None = None,
) -> Path:
    """Fig. 2: ``observed [T0, 3]`` steps, then ``predicted`` vs ``truth`` ``[H, 3]`` open loop;
    ``slot``: the dynamics slot that predicted (``cfg.dynamics.name``), in the title."""
    t0 = len(observed)
    t_obs = np.arange(t0) * dt
    t_pred = (t0 + np.arange(len(predicted))) * dt
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(t_obs, observed[:, i], "k.-", label="observed")
        ax.plot(t_pred, truth[:, i], "k-", alpha=0.5, label="true")
        ax.plot(t_pred, predicted[:, i], "C3-", label="imagined")
        ax.axvline(t_pred[0] - dt / 2, color="grey", lw=0.8)
        ax.set_ylabel(PROPRIO_NAMES[i].replace("[", "(").replace("]", ")"))
    axes[0].legend(ncol=3, loc="lower left", bbox_to_anchor=(0, 1.02), frameon=False)
    axes[-1].set_xlabel("time (s); grey line: the prediction starts")
    title = "Open-loop proprio prediction"
    fig.suptitle(f"{title}, slot: {slot}" if slot else title)
    return save_figure(fig, path)
