"""The one style of every figure (a run's plots, the report's figures, the learning-run curves
of ``tests/bench/time_to_competence.py``): font sizes of 10 pt and more (:func:`apply_style`),
metric keys as words with their units (:func:`metric_label`), conditions and groups in one
order under short names (:data:`CONDITION_ORDER`, :func:`short_group_name`)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import matplotlib

#: rcParams of every figure: no font under 10 pt
RC = {
    "font.size": 11,
    "axes.titlesize": 12,
    "axes.labelsize": 11,
    "xtick.labelsize": 10,
    "ytick.labelsize": 10,
    "legend.fontsize": 10,
    "figure.titlesize": 13,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "savefig.dpi": 130,
}

#: the conditions of Figs. 4 and 5, in the order of every figure and table
CONDITION_ORDER = ("nominal", "damping_x2", "current", "damping_x2_current")
CONDITION_NAMES = {
    "nominal": "nominal",
    "damping_x2": "damping ×2",
    "current": "current",
    "damping_x2_current": "damping ×2 + current",
}
#: the panels of Figs. 4 and 5, left to right
BOX_METRICS = ("reward_distance", "reward_velocity")
#: the agents' names in figures
AGENT_NAMES = {"physdreamer": "PhysDreamer", "dreamer": "Dreamer"}
#: the groups' order in figures: Fig. 4's agents, then Fig. 5's steps; others after, sorted
GROUP_ORDER = (
    "PhysDreamer",
    "Dreamer",
    "online",
    "transfer (analytic)",
    "transfer (frozen)",
    "direct",
)


@dataclass(frozen=True)
class Label:
    """A metric in words: ``name`` (the panel's title), ``unit`` (the y label's) and ``scale``
    (what its values are multiplied by to be in ``unit``)."""

    name: str
    unit: str = ""
    scale: float = 1.0

    @property
    def axis(self) -> str:
        """The axis label: "name (unit)" or the name alone."""
        return f"{self.name} ({self.unit})" if self.unit else self.name


#: metric key (``metrics.csv`` name, or a per-step array's) → its :class:`Label`
LABELS: dict[str, Label] = {
    "reward_distance": Label("r_distance", "per step"),
    "reward_velocity": Label("r_velocity", "per step"),
    "reward": Label("reward", "per step"),
    "distance_error": Label("distance error", "m"),
    "forward_speed": Label("forward speed", "m/s"),
    "eval/reward_distance_mean": Label("r_distance", "mean per step"),
    "eval/reward_velocity_mean": Label("r_velocity", "mean per step"),
    "eval/reward_mean": Label("reward", "mean per step"),
    "eval/distance_error_mean": Label("distance error to the line", "m"),
    "eval/forward_speed_mean": Label("forward speed", "m/s"),
    "eval/yaw_rate_abs_mean": Label("|yaw rate|", "rad/s"),
    "eval/collisions": Label("collisions", "per evaluation"),
    "eval/shore_right_share": Label("steps with the shore on the right", "fraction"),
    "collect/reward_distance": Label("r_distance while collecting", "mean per step"),
    "collect/reward_velocity": Label("r_velocity while collecting", "mean per step"),
    "collect/cruising_share": Label("collected steps near the line, moving", "fraction"),
    "replay/cruising_share": Label("replayed steps near the line, moving", "fraction"),
    "time/wall_s": Label("wall time", "min", 1 / 60),
    "train/loss_model_reco": Label("lidar reconstruction loss", "NLL"),
    "train/loss_model_reward": Label("reward prediction loss", "NLL"),
    "train/loss_model_distance": Label("distance prediction loss", "NLL"),
    "train/loss_model_overshoot": Label("distance overshoot loss", "NLL"),
    "train/loss_model_kl": Label("KL loss (environment RSSM)", "nats"),
    "train/kl_env": Label("KL (environment RSSM)", "nats"),
    "train/loss_dyn_reco": Label("proprio reconstruction loss", "NLL"),
    "train/loss_dyn_overshoot": Label("proprio overshoot loss", "NLL"),
    "train/loss_dyn_kl": Label("KL loss (dynamics RSSM)", "nats"),
    "train/kl_dyn": Label("KL (dynamics RSSM)", "nats"),
    "train/loss_actor": Label("actor loss", "−scaled return"),
    "train/loss_value": Label("value loss", "NLL"),
    "train/loss_explore": Label("exploration ensemble loss", "NLL"),
    "train/actor_entropy": Label("actor entropy", "nats"),
    "train/imagined_reward": Label("imagined reward", "mean per step"),
    "train/return_scale": Label("return scale", "percentile range"),
    "train/value_spread": Label("value spread", "std over starts"),
    "train/grad_norm_model": Label("gradient norm", "L2"),
}


def metric(name: str) -> Label:
    """The :class:`Label` of a metric key; unknown keys are turned into words (``train/
    grad_norm_actor`` → "grad norm actor", ``time/update_share`` → "update share (fraction)")."""
    if name in LABELS:
        return LABELS[name]
    key = name.split("/", 1)[-1]
    if name.startswith("time/") and key.endswith("_share"):
        return Label(f"{key[: -len('_share')]} share of wall time", "fraction")
    if name.startswith("time/") and key.endswith("_s"):
        return Label(f"{key[:-2]} time", "min", 1 / 60)
    if key.startswith("grad_norm_"):
        return Label(f"gradient norm ({key[len('grad_norm_') :]})", "L2")
    return Label(key.replace("_", " "))


def metric_label(name: str) -> str:
    """The axis label of a metric key, with its unit (:func:`metric`)."""
    return metric(name).axis


def condition_name(condition: str) -> str:
    return CONDITION_NAMES.get(condition, condition.replace("_", " "))


def short_group_name(agent: str, values: Mapping[str, str]) -> str:
    """A report group in a few words, from what it differs in (``values``: splitting key →
    value, :class:`physdreamer.results.tables.Group`). Fig. 5's steps by name: ``mode=train`` on
    the Husky → "online", ``mode=transfer`` → "transfer (<dynamics>)", ``mode=eval`` with the
    Heron's dynamics model → "direct"; no values → the agent ("PhysDreamer", "Dreamer");
    otherwise the agent and the values that are not "n/a"."""
    name = AGENT_NAMES.get(agent, agent)
    mode = values.get("mode")
    robots = {values[k] for k in ("robot", "dynamics.model.robot") if k in values}
    if mode == "train" and robots == {"husky"}:
        return "online"
    if mode == "transfer" and "dynamics" in values:
        return f"transfer ({values['dynamics']})"
    if mode == "eval" and values.get("dynamics.model.robot") == "heron":
        return "direct"
    shown = [f"{k}={v}" for k, v in values.items() if v not in ("n/a", "none")]
    return f"{name} ({', '.join(shown)})" if shown else name


def order_groups(names: Iterable[str]) -> list[str]:
    """:data:`GROUP_ORDER` first (a name's part before " / " decides), the others sorted."""
    names = list(dict.fromkeys(names))
    rank = {g: i for i, g in enumerate(GROUP_ORDER)}
    return sorted(names, key=lambda n: (rank.get(n.split(" / ")[0], len(rank)), n))


def seeds_note(seeds: Mapping[str, int]) -> str:
    """"n = 3 seeds" when every group has as many, else "n = 2-3 seeds" (the range)."""
    counts = sorted(set(seeds.values()))
    if not counts:
        return ""
    word = "seed" if counts == [1] else "seeds"
    span = str(counts[0]) if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"
    return f"n = {span} {word}"


def apply_style() -> None:
    """Set :data:`RC` for the figures drawn after it (matplotlib's global rcParams)."""
    matplotlib.rcParams.update(RC)
