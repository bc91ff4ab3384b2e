"""The results tables: runs split into groups by the config values they differ in, and per
group and condition the statistics of every seed's evaluation (``results.csv``,
``results.md``, the hairpin episodes' table).

Runs are never pooled silently: the config keys (flattened, dotted) whose values differ between
runs, leaving out the seed, bookkeeping (:data:`BOOKKEEPING`, ``report.ignore``) and the
perturbation (the condition; it is kept when runs trained under different perturbations are
also evaluated under others), split them into *groups* named by the agent and those values,
e.g. ``physdreamer[dynamics=analytic,agent.model.laser_input=both]``. A config group's other keys
that its ``name`` determines (``dynamics.model.*`` once ``dynamics`` differs) are left out.
"""

from __future__ import annotations

import csv
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from physdreamer.results.folders import (
    _NOT_APPLICABLE,
    HAIRPIN,
    METRICS,
    Evaluation,
    RunFolder,
    step_stats,
)

#: config groups whose ``name`` stands for the keys of the group it determines, in the order
#: their names appear in a group's label
NAMED_GROUPS = ("robot", "dynamics", "transfer", "perturbation", "agent")
#: the conditions' order in tables and figures (others follow, sorted)
CONDITION_ORDER = ("nominal", "damping_x2", "current", "damping_x2_current", "sensor_noise")
POOLED = "all"  # the ``seed`` of the rows pooled over every seed's steps
_ABSENT = "<absent>"  # a key one run's config lacks (an older run)
_LABELS = {"perturbation": "train_perturbation"}  # a named group's label, where not its name




@dataclass
class Group:
    """Runs that share every config value but the seed and the condition. ``values``: the
    splitting keys' labels → value (what names the group; columns of results.csv)."""

    agent: str
    values: dict[str, str] = field(default_factory=dict)

    @property
    def name(self) -> str:
        shown = [f"{k}={v}" for k, v in self.values.items() if v != _NOT_APPLICABLE]
        return f"{self.agent}[{','.join(shown)}]" if shown else self.agent


def splitting_keys(flats: list[dict[str, Any]]) -> list[str]:
    """The keys whose values differ between the ``flats`` (a key some lack differs too; one
    that does not apply to some, a baseline's dynamics keys, differs only among the others), in
    config order, less a named group's keys that its ``<group>.name`` determines."""
    keys = list(dict.fromkeys(k for flat in flats for k in flat))
    differing = [
        k for k in keys if len({flat.get(k, _ABSENT) for flat in flats} - {_NOT_APPLICABLE}) > 1
    ]
    for group in NAMED_GROUPS:
        name_key = f"{group}.name"
        if name_key not in differing:
            continue
        for key in [k for k in differing if k.startswith(f"{group}.") and k != name_key]:
            by_name: dict[Any, set] = defaultdict(set)
            for flat in flats:
                by_name[flat.get(name_key, _ABSENT)].add(flat.get(key, _ABSENT))
            if all(len(values) == 1 for values in by_name.values()):
                differing.remove(key)
    return differing


def _label(key: str) -> str:
    group = key.removesuffix(".name")
    return _LABELS.get(group, group) if key.endswith(".name") and group in NAMED_GROUPS else key


def assign_groups(
    runs: list[RunFolder], evaluations: list[Evaluation]
) -> tuple[dict[Path, Group], list[str]]:
    """Each run's :class:`Group` (by run path) and the splitting keys' labels, ``mode`` and the
    named groups first. The training perturbation splits runs only when some run is evaluated
    under another perturbation than it trained under (otherwise it is the condition)."""
    cross = any(e.condition != e.run.perturbation for e in evaluations)
    flats = [
        {k: v for k, v in r.flat.items() if cross or not k.startswith("perturbation.")}
        for r in runs
    ]
    keys = splitting_keys(flats)
    first = ["mode", *(f"{g}.name" for g in NAMED_GROUPS)]
    keys = [k for k in first if k in keys] + [k for k in keys if k not in first]
    keys = [k for k in keys if k != "agent.name"]  # the agent prefixes every group's name
    groups = {
        run.path: Group(run.agent, {_label(k): str(flat.get(k, _ABSENT)) for k in keys})
        for run, flat in zip(runs, flats, strict=True)
    }
    return groups, [_label(k) for k in keys]


def order_conditions(conditions: Iterable[str]) -> list[str]:
    """:data:`CONDITION_ORDER` first, the others sorted."""
    conditions = set(conditions)
    known = [c for c in CONDITION_ORDER if c in conditions]
    return known + sorted(conditions - set(known))


def cells(
    evaluations: list[Evaluation], groups: Mapping[Path, Group]
) -> dict[tuple[str, str], list[Evaluation]]:
    """``{(group name, condition): evaluations}`` sorted by group name, then condition order,
    each list by seed then run path."""
    out: dict[tuple[str, str], list[Evaluation]] = defaultdict(list)
    for e in evaluations:
        out[groups[e.run.path].name, e.condition].append(e)
    rank = {c: i for i, c in enumerate(order_conditions(c for _, c in out))}
    return {
        key: sorted(out[key], key=lambda e: (e.run.seed, str(e.run.path)))
        for key in sorted(out, key=lambda k: (k[0], rank[k[1]]))
    }


def result_rows(
    evaluations: list[Evaluation], groups: Mapping[Path, Group], root: Path
) -> list[dict[str, Any]]:
    """The rows of ``results.csv``: one per group × condition × seed × metric with columns
    group, agent, dynamics, robot, mode, the splitting keys' labels, condition, seed, metric,
    mean, std, q10, q90, n_steps, episodes, run, source (paths relative to ``root``); then per
    group × condition × metric a row with seed ``all`` pooled over every seed's steps (when
    each evaluation of the cell has per-step values)."""
    rows = []
    for (name, condition), members in cells(evaluations, groups).items():
        run = members[0].run
        common = {
            "group": name,
            "agent": run.agent,
            "dynamics": run.dynamics,
            "robot": run.robot,
            "mode": run.mode,
        }
        common |= {k: v for k, v in groups[run.path].values.items() if k not in common}
        common["condition"] = condition
        for e in members:
            for metric, stats in e.stats.items():
                rows.append(
                    common
                    | {"seed": e.run.seed, "metric": metric}
                    | stats
                    | {
                        "n_steps": len(e.steps[metric]) if e.steps else "",
                        "episodes": e.episodes or "",
                        "run": str(e.run.path.relative_to(root)),
                        "source": str(e.source.relative_to(root)),
                    }
                )
        if all(e.steps for e in members):
            for metric in [m for m in METRICS if all(m in e.steps for e in members)]:
                pooled = np.concatenate([e.steps[metric] for e in members])
                rows.append(
                    common
                    | {"seed": POOLED, "metric": metric}
                    | step_stats(pooled)
                    | {
                        "n_steps": len(pooled),
                        "episodes": sum(e.episodes or 0 for e in members),
                        "run": f"{len(members)} runs",
                        "source": "",
                    }
                )
    return rows


def write_csv(path: Path, rows: list[dict[str, Any]]) -> Path:
    """``rows`` as CSV, the columns in order of first appearance."""
    columns = list(dict.fromkeys(k for row in rows for k in row))
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, columns)
        writer.writeheader()
        writer.writerows(rows)
    return path


def _seed_summary(members: list[Evaluation], metric: str) -> str:
    means = np.array([e.stats[metric]["mean"] for e in members if metric in e.stats])
    if not len(means):
        return "–"
    return f"{np.median(means):.2f} [{means.min():.2f}, {means.max():.2f}]"


def results_markdown(
    evaluations: list[Evaluation], groups: Mapping[Path, Group], labels: list[str], root: Path
) -> str:
    """Rows = groups, columns = conditions; a cell: the median over seeds of each seed's
    mean r_distance and r_velocity after the warm-up, [min, max] over seeds, and the seed
    count n."""
    table = cells(evaluations, groups)
    conditions = order_conditions(c for _, c in table)
    names = list(dict.fromkeys(g for g, _ in table))
    lines = [
        f"# Results: {root}",
        "",
        "Each cell: median over seeds of the per-seed mean after the warm-up, "
        "[min, max] over seeds; r_d = reward_distance, r_v = reward_velocity, n = seeds "
        "(run folders).",
        "",
        "| group | " + " | ".join(conditions) + " |",
        "|---|" + "---|" * len(conditions),
    ]
    for name in names:
        row = []
        for condition in conditions:
            members = table.get((name, condition))
            row.append(
                "–"
                if not members
                else f"r_d {_seed_summary(members, 'reward_distance')} · "
                f"r_v {_seed_summary(members, 'reward_velocity')} · "
                f"n={len(members)}"
            )
        lines.append(f"| {name} | " + " | ".join(row) + " |")
    lines.append("")
    lines.append(
        "Groups differ in: "
        + (", ".join(labels) if labels else "nothing but the agent")
        + f". {len({e.run.path for e in evaluations})} run folders."
    )
    return "\n".join(lines) + "\n"


def hairpin_stats(path: Path) -> dict[str, float]:
    """Of a hairpin episode, every step: mean r_distance and r_velocity, mean and max error
    |distance - target| (``distance_error``), the nearest the robot came to the shore and the
    collision steps."""
    with np.load(path) as npz:
        return {
            "r_d": float(npz["reward_distance"].mean()),
            "r_v": float(npz["reward_velocity"].mean()),
            "mean error": float(npz["distance_error"].mean()),
            "max error": float(npz["distance_error"].max()),
            "nearest shore": float(npz["distance"].min()),
            "collisions": float(npz["collision"].sum()),
        }


def hairpin_markdown(runs: list[RunFolder], groups: Mapping[Path, Group]) -> str:
    """A table of the runs' hairpin episodes (:func:`hairpin_stats`), a row per group: median
    over its seeds; empty when no run has one."""
    by_group: dict[str, list[dict[str, float]]] = defaultdict(list)
    for run in sorted(runs, key=lambda r: (r.seed, str(r.path))):
        if run.path in groups and (run.path / HAIRPIN).is_file():
            by_group[groups[run.path].name].append(hairpin_stats(run.path / HAIRPIN))
    if not by_group:
        return ""
    columns = list(next(iter(by_group.values()))[0])
    lines = [
        "",
        "## Hairpin episodes (Fig. 5c)",
        "",
        "One episode per run from the line before the evaluation lake's sharpest turn, every "
        "step; median over seeds; error = |distance to the shore - 10 m|, in m.",
        "",
        "| group | " + " | ".join(columns) + " | n |",
        "|---|" + "---|" * (len(columns) + 1),
    ]
    for name in sorted(by_group):
        rows = by_group[name]
        medians = [float(np.median([r[c] for r in rows])) for c in columns]
        lines.append(
            f"| {name} | " + " | ".join(f"{m:.2f}" for m in medians) + f" | {len(rows)} |"
        )
    return "\n".join(lines) + "\n"
