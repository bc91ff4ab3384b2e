"""A run's learning curves (``plots/learning_curves.png``): one panel per metric family, in
groups (world model, dynamics slot, actor-critic, evaluation, collection, time), the KL panels
with their free-bits floor."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from physdreamer.results.folders import read_metrics
from physdreamer.results.plots import save_figure
from physdreamer.results.style import metric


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
        if name.endswith("_worst"):
            return "its worst episode (mean)"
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
    evaluation's mean reward components (q10-q90 shaded) and their worst episode's, with the
    collected steps' and the time metrics against env steps; each panel a y label with its
    unit (:mod:`style`), the KL panels their free-bits floor (dashed, from the run's config
    when the folder holds it). A file with no train or no eval rows yet gives the panels it has
    (one saying "no metrics yet" when none). ``columns``: panels a row (default: the largest
    group's, at most 6)."""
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
        # + its worst episode's, and the training steps'
        for name in (f"eval/{component}_mean", f"eval/{component}_worst", f"collect/{component}"):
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
        return save_figure(fig, path)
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
    return save_figure(fig, path, layout=False)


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
