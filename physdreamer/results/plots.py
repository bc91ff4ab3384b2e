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
from physdreamer.results.style import (  # noqa: E402
    BOX_METRICS,
    apply_style,
    condition_name,
    metric,
)

apply_style()

PROPRIO_NAMES = ("forward u [m/s]", "lateral v [m/s]", "angular r [rad/s]")


def _save(fig, path: str | Path, layout: bool = True) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if layout:
        fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def metric_family(name: str) -> str:
    """The learning-curve panel of a ``metrics.csv`` name: each ``train/loss_*`` its own
    (their scales differ by orders of magnitude: the value loss runs in the hundreds), a raw KL
    with its KL loss (``kl_env`` with ``loss_model_kl``, ``kl_dyn`` with ``loss_dyn_kl``), the
    gradient norms together, the ``time/*_share`` together, any other metric its own; the
    evaluation's ``r_distance`` and ``r_velocity`` one panel each (mean with its q10-q90
    band)."""
    key = name.split("/", 1)[-1]
    if name.startswith("eval/"):
        return "eval " + key.rsplit("_", 1)[0]
    if key in KL_LOSS:
        return KL_LOSS[key]
    if key.startswith("grad_norm_"):
        return "grad_norm"
    if name.startswith("time/") and key.endswith("_share"):
        return "time shares"
    return key


#: the evaluation's panels of :func:`learning_curves`
EVAL_CURVES = ("reward_distance", "reward_velocity")
#: a raw KL → the panel of its KL loss (the loss is the KL clamped at the free-bits floor)
KL_LOSS = {"kl_env": "loss_model_kl", "kl_dyn": "loss_dyn_kl"}
#: a KL loss → the config key of its free-bits floor (``agent.model.<key>``)
FREE_NATS = {"loss_model_kl": "free_nats_env", "loss_dyn_kl": "free_nats_dyn"}
#: the learning curves' panel groups, in the figure's order (:func:`panel_group`)
PANEL_GROUPS = (
    "world model",
    "dynamics slot",
    "actor-critic",
    "evaluation",
    "collection / diagnostics",
    "time",
)
_ACTOR_CRITIC = (
    "loss_actor",
    "loss_value",
    "loss_explore",
    "actor_entropy",
    "imagined_reward",
    "return_scale",
    "value_spread",
)


def panel_group(family: str) -> str:
    """The :data:`PANEL_GROUPS` heading of a :func:`metric_family` panel."""
    if family.startswith("eval "):
        return "evaluation"
    if family.startswith("loss_model"):
        return "world model"
    if family.startswith("loss_dyn"):
        return "dynamics slot"
    if family in _ACTOR_CRITIC:
        return "actor-critic"
    if family in ("wall_s", "time shares"):
        return "time"
    return "collection / diagnostics"


def _panel_title(family: str, names: list[str]) -> str:
    if family.startswith("eval "):
        return f"evaluation {metric(family.split(' ', 1)[1]).name}"
    if family == "grad_norm":
        return "gradient norms"
    if family in FREE_NATS:
        return "KL (environment RSSM)" if family == "loss_model_kl" else "KL (dynamics RSSM)"
    if family == "time shares":
        return "share of wall time per phase"
    return metric(names[0]).name


def _curve_label(name: str, family: str) -> str:
    key = name.split("/", 1)[-1]
    if family.startswith("eval "):
        return "evaluation (mean, q10-q90)" if name.startswith("eval/") else "collected steps"
    if family in FREE_NATS:
        return "raw KL" if key in KL_LOSS else "KL loss"
    if family == "grad_norm":
        return key[len("grad_norm_") :]
    if family == "time shares":
        return key[: -len("_share")]
    return metric(name).name


def free_bits(run: Path) -> dict[str, float]:
    """``{KL loss: free-bits floor}`` from the run's ``.hydra/config.yaml``
    (``agent.model.free_nats_env`` / ``free_nats_dyn``); {} without the file or the keys."""
    config = run / ".hydra" / "config.yaml"
    if not config.is_file():
        return {}
    from omegaconf import OmegaConf

    model = OmegaConf.select(OmegaConf.load(config), "agent.model") or {}
    return {loss: float(model[key]) for loss, key in FREE_NATS.items() if key in model}


def learning_curves(
    metrics_csv: str | Path, path: str | Path, columns: int | None = None
) -> Path:
    """The learning curves of a run, one panel per metric family (:func:`metric_family`) in
    rows under the headings of :data:`PANEL_GROUPS`: train metrics against updates, the
    evaluation's mean reward components (q10-q90 shaded) with the collected steps' and the time
    metrics against env steps; each panel a y label with its unit (:mod:`style`), the KL panels
    their free-bits floor (dashed, from the run's config when the folder holds it). A file with
    no train or no eval rows yet gives the panels it has (one saying "no metrics yet" when
    none). ``columns``: panels a row (default: the largest group's, at most 6)."""
    series: dict[str, list[tuple[int, float]]] = defaultdict(list)
    for row in read_metrics(metrics_csv):
        x = row["updates"] if row["name"].startswith("train/") else row["step"]
        series[row["name"]].append((x, row["value"]))
    floors = free_bits(Path(metrics_csv).parent)
    panels: dict[str, list[str]] = defaultdict(list)
    train = sorted(k for k in series if k.startswith("train/"))
    for name in sorted(train, key=lambda k: (not k.startswith("train/loss"), k)):  # losses first
        panels[metric_family(name)].append(name)
    for component in EVAL_CURVES:
        for name in (f"eval/{component}_mean", f"collect/{component}"):  # + the training steps'
            if series.get(name):
                panels[f"eval {component}"].append(name)
    for name in ("collect/cruising_share", "replay/cruising_share", "time/wall_s"):
        if series.get(name):
            panels[metric_family(name)].append(name)
    for name in sorted(k for k in series if k.startswith("time/") and k.endswith("_share")):
        panels[metric_family(name)].append(name)
    grouped = {g: [f for f in panels if panel_group(f) == g] for g in PANEL_GROUPS}
    grouped = {g: f for g, f in grouped.items() if f}
    if not grouped:
        fig, ax = plt.subplots(figsize=(5, 3))
        ax.set_title("no metrics yet")
        ax.axis("off")
        return _save(fig, path)
    columns = columns or min(6, max(len(f) for f in grouped.values()))
    rows = {g: -(-len(f) // columns) for g, f in grouped.items()}
    fig = plt.figure(figsize=(3.9 * columns, 3.1 * sum(rows.values()) + 0.4 * len(rows)),
                     layout="constrained")
    subfigs = np.atleast_1d(fig.subfigures(len(rows), 1, height_ratios=list(rows.values())))
    for subfig, (group, families) in zip(subfigs, grouped.items(), strict=True):
        subfig.suptitle(group, x=0.005, ha="left", fontweight="bold")
        axes = subfig.subplots(rows[group], columns, squeeze=False)
        for ax, family in zip(axes.flat, families, strict=False):
            _curve_panel(ax, family, panels[family], series, floors.get(family))
        for ax in list(axes.flat)[len(families) :]:
            ax.axis("off")
    return _save(fig, path, layout=False)


def _curve_panel(
    ax, family: str, names: list[str], series: Mapping[str, list], floor: float | None
) -> None:
    """One panel of :func:`learning_curves`."""
    for name in names:
        x, y = map(np.asarray, zip(*series[name], strict=True))
        scale = metric(name).scale
        evaluation = name.startswith("eval/")
        raw = name.split("/", 1)[-1] in KL_LOSS  # dotted: it equals its KL loss above the floor
        ax.plot(x, y * scale, ":" if raw else "-", marker="o" if evaluation else None, ms=3,
                lw=2 if raw else 1.5, label=_curve_label(name, family))
        low, high = (series.get(name.replace("_mean", q), []) for q in ("_q10", "_q90"))
        if evaluation and len(low) == len(high) == len(x):
            ax.fill_between(x, [v for _, v in low], [v for _, v in high], alpha=0.25)
    if floor is not None:
        ax.axhline(floor, color="k", ls="--", lw=1, label="free-bits floor")
    if family == "grad_norm" and all(v > 0 for n in names for _, v in series[n]):
        ax.set_yscale("log")  # the model's norm is 100x the others'
    ax.set_title(_panel_title(family, names))
    ylabel = {"time shares": "fraction", "grad_norm": "gradient norm (L2)"}
    ylabel |= dict.fromkeys(FREE_NATS, "KL (nats)")
    ax.set_ylabel(ylabel.get(family, metric(names[0]).axis))
    ax.set_xlabel("updates" if names[0].startswith("train/") else "env steps")
    if len(names) > 1 or floor is not None:
        ax.legend()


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
    return _save(fig, path, layout=False)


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
    return _save(fig, path)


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
    return _save(fig, path, layout=False)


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
    return _save(fig, path)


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
    return _save(fig, path)
