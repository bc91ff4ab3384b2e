"""``mode=report report.dir=<folder>``: the results table and the paper's figures over every run
folder under a folder (searched recursively).

A *run folder* has ``.hydra/config.yaml`` and ``metrics.csv`` or ``eval/*.json``: training runs,
transfer runs, and training runs that ``mode=eval`` evaluated further. Its *evaluations*, each
under a *condition* (the perturbation evaluated under):

- ``eval/eval_<condition>.npz`` (and ``.json``) of ``mode=eval`` (or of ``eval.conditions``
  after training), with the condition's name and warm-up of its ``.settings.yaml`` (older
  folders: the perturbation's name and the run's ``eval.warmup``); a ``.json`` alone gives the
  summary it holds (no per-step values);
- the run's own final evaluation under its training perturbation, when ``mode=eval`` wrote none
  for it: the last ``eval/step_XXXXXX.npz`` of a training run, ``eval/transfer.npz`` of a
  transfer run.

Runs are never pooled silently: the config keys (flattened, dotted) whose values differ between
runs, leaving out the seed, bookkeeping (:data:`BOOKKEEPING`, ``report.ignore``) and the
perturbation (the condition; it is kept when runs trained under different perturbations are
also evaluated under others), split them into *groups* named by the agent and those values,
e.g. ``physdreamer[dynamics=analytic,agent.model.laser_input=both]``. A config group's other keys
that its ``name`` determines (``dynamics.model.*`` once ``dynamics`` differs) are left out.

Written into the folder: ``results.csv``, ``results.md`` (also printed; with a table of the
runs' hairpin episodes, ``eval/hairpin.npz``, where there are any), ``fig4_robustness.png``,
``fig5_transfer.png`` (transfer runs only), ``fig2_prediction.png`` and ``fig2_prediction.csv``
(runs with a dynamics slot; ``report.prediction=false`` skips them).
"""

from __future__ import annotations

import csv
import json
import tempfile
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from physdreamer.config import group_option, run_folder_config, with_groups
from physdreamer.results.plots import prediction_errors_plot, robustness_boxplot, transfer_figure
from physdreamer.runs.evaluate import COMPONENTS
from physdreamer.runs.prediction import (
    error_curves,
    fresh_sequences,
    prediction_errors,
    trained_dynamics,
)
from physdreamer.runs.transfer import target_config

#: config keys (a prefix covers its subtree) that never split runs into groups
BOOKKEEPING = (
    "seed",
    "run_dir",
    "resume",
    "resume_fresh",
    "progress",
    "threads",
    "device",
    "logger",
    "hydra",
    "report",
    "collector.backend",
    "collector.num_collectors",
    "train.plots",
    "train.checkpoint_every_updates",
    "transfer.source_run",  # paths: one per source or online run, i.e. per seed
    "transfer.online_run",
    "dynamics.checkpoint",  # a frozen slot's file, one per seed; its model node's copy too
    "dynamics.model.checkpoint",
    "eval.conditions",  # what a run was evaluated under after training: its conditions
    "transfer_comparison",  # the steps of the Fig. 5 orchestrator, not what a step trained
)
#: config groups whose ``name`` stands for the keys of the group it determines, in the order
#: their names appear in a group's label
NAMED_GROUPS = ("robot", "dynamics", "transfer", "perturbation", "agent")
#: per-step metrics of the table: the reward components, |distance - 10 m|, forward speed u
METRICS = (*COMPONENTS, "distance_error", "forward_speed")
STATS = ("mean", "std", "q10", "q90")
#: the conditions' order in tables and figures (others follow, sorted)
CONDITION_ORDER = ("nominal", "damping_x2", "current", "damping_x2_current", "sensor_noise")
SETTINGS_SUFFIX = ".settings.yaml"  # beside eval/eval_<perturbation>.npz: what mode=eval used
POOLED = "all"  # the ``seed`` of the rows pooled over every seed's steps
_ABSENT = "<absent>"  # a key one run's config lacks (an older run)
_NOT_APPLICABLE = "-"  # dynamics keys of an agent without a dynamics slot
_LABELS = {"perturbation": "train_perturbation"}  # a named group's label, where not its name


class ReportError(ValueError):
    """A folder the report cannot read (no run folders, no evaluations)."""


@dataclass
class RunFolder:
    """One run folder: its path, its effective config and that config flattened (dotted keys
    → values; lists as JSON text; the bookkeeping keys left out)."""

    path: Path
    cfg: DictConfig
    flat: dict[str, Any]

    @property
    def seed(self) -> int:
        return int(self.cfg.seed)

    @property
    def agent(self) -> str:
        return str(self.cfg.agent.name)

    @property
    def dynamics(self) -> str:
        return str(self.cfg.dynamics.name) if self.cfg.agent.uses_dynamics else "none"

    @property
    def robot(self) -> str:
        return str(self.cfg.robot.name)

    @property
    def mode(self) -> str:
        return str(self.cfg.get("mode", "train"))

    @property
    def perturbation(self) -> str:
        """The perturbation it trained under."""
        return str(self.cfg.perturbation.name)


@dataclass
class Evaluation:
    """One run evaluated under one condition. ``steps[metric]``: the per-step values ``[N]``
    after the warm-up (every episode; None for a JSON summary alone); ``stats[metric]``:
    mean, std, q10, q90 of them; ``pose``: ``[episodes, T, 3]``."""

    run: RunFolder
    condition: str
    source: Path
    steps: dict[str, np.ndarray] | None
    stats: dict[str, dict[str, float]]
    pose: np.ndarray | None = None
    episodes: int | None = None
    lake: str = "evaluation"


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


# ---------------------------------------------------------------- run folders and evaluations


def is_run_folder(path: Path) -> bool:
    """``.hydra/config.yaml`` and ``metrics.csv`` or ``eval/*.json``."""
    return (path / ".hydra" / "config.yaml").is_file() and (
        (path / "metrics.csv").is_file() or any((path / "eval").glob("*.json"))
    )


def find_run_folders(root: str | Path) -> list[Path]:
    """Every run folder at or under ``root``, sorted."""
    root = Path(root)
    found = {p.parent.parent for p in root.rglob("config.yaml") if p.parent.name == ".hydra"}
    return sorted(p for p in found if is_run_folder(p))


def flatten(node: Any, prefix: str = "") -> dict[str, Any]:
    """``{"a.b.c": value}`` of a nested dict (lists become JSON text, so values hash)."""
    if isinstance(node, Mapping):
        out: dict[str, Any] = {}
        for key, value in node.items():
            out |= flatten(value, f"{prefix}{key}.")
        return out
    value = json.dumps(node) if isinstance(node, list) else node
    return {prefix[:-1]: value}


def _ignored(key: str, ignore: Iterable[str]) -> bool:
    return any(key == k or key.startswith(f"{k}.") for k in ignore)


def effective_config(cfg: DictConfig) -> DictConfig:
    """What a run trained with: its own config, but for a transfer run its source run's
    (the agent's architecture and learner) with this run's robot, dynamics, perturbation, eval,
    transfer, mode and seed, as :func:`physdreamer.runs.transfer.transfer` builds it; its own
    config when the source run folder is gone."""
    if cfg.get("mode") != "transfer" or not cfg.transfer.get("source_run"):
        return cfg
    try:
        source = run_folder_config(cfg.transfer.source_run)
    except FileNotFoundError:
        return cfg
    own = target_config(cfg, source)
    return with_groups(own, transfer=cfg.transfer, mode=cfg.mode, seed=cfg.seed)


def with_option_defaults(cfg: DictConfig) -> DictConfig:
    """``cfg`` with the keys its robot, perturbation and dynamics nodes lack (a run older than
    the key) taken from their options' files as they are now: a new key's default keeps the
    behaviour from before it, so an old run does not split from a new one on it."""
    filled = {}
    for group in ("robot", "perturbation", "dynamics"):
        node = cfg.get(group)
        try:
            filled[group] = OmegaConf.merge(group_option(group, node.name), node)
        except (AttributeError, ValueError, OmegaConfBaseException):
            continue  # no such node, or an option since renamed or changed: as it was written
    return with_groups(cfg, **filled)


def load_run(path: Path, ignore: Iterable[str] = ()) -> RunFolder:
    """The :class:`RunFolder` at ``path`` (``ignore``: further keys left out of ``flat``)."""
    cfg = with_option_defaults(effective_config(run_folder_config(path)))
    try:
        container = OmegaConf.to_container(cfg, resolve=True)
    except Exception:  # an interpolation this process cannot resolve: compare it as written
        container = OmegaConf.to_container(cfg, resolve=False)
    flat = {k: v for k, v in flatten(container).items() if not _ignored(k, (*BOOKKEEPING, *ignore))}
    if not cfg.agent.uses_dynamics:  # the baselines have no slot and always learn r_velocity
        flat = {
            k: _NOT_APPLICABLE if _ignored(k, ("dynamics", "velocity_reward")) else v
            for k, v in flat.items()
        }
    return RunFolder(path, cfg, flat)


def metric_steps(arrays: Mapping[str, np.ndarray], warmup: int) -> dict[str, np.ndarray]:
    """The per-step values ``[episodes * (T - warmup)]`` of each of :data:`METRICS` in an
    eval ``.npz`` (``[episodes, T]`` arrays; ``proprio`` ``[episodes, T, 3]``), after the
    warm-up as :func:`physdreamer.runs.evaluate.summarize` takes it."""
    w = min(warmup, np.asarray(arrays["reward"]).shape[1] - 1)
    out = {
        k: np.asarray(arrays[k])[:, w:].ravel()
        for k in (*COMPONENTS, "distance_error")
        if k in arrays
    }
    if "proprio" in arrays:
        out["forward_speed"] = np.asarray(arrays["proprio"])[:, w:, 0].ravel()
    return out


def step_stats(values: np.ndarray) -> dict[str, float]:
    """Mean, std, q10, q90 of ``values`` ``[N]`` (:func:`physdreamer.runs.evaluate.summarize`'s)."""
    return {
        "mean": float(values.mean()),
        "std": float(values.std()),
        "q10": float(np.quantile(values, 0.1)),
        "q90": float(np.quantile(values, 0.9)),
    }


def _from_npz(run: RunFolder, condition: str, path: Path, eval_cfg: DictConfig) -> Evaluation:
    with np.load(path) as npz:
        arrays = dict(npz)
    steps = metric_steps(arrays, int(eval_cfg.warmup))
    return Evaluation(
        run,
        condition,
        path,
        steps,
        {k: step_stats(v) for k, v in steps.items()},
        pose=arrays.get("pose"),
        episodes=int(np.asarray(arrays["reward"]).shape[0]),
        lake=str(eval_cfg.get("lake", "evaluation")),
    )


def _from_json(run: RunFolder, condition: str, path: Path) -> Evaluation:
    """A summary alone: the statistics it holds (``eval/<metric>_<stat>``), nan for the rest."""
    summary = json.loads(path.read_text())
    stats = {}
    for metric in METRICS:
        values = {s: summary.get(f"eval/{metric}_{s}") for s in STATS}
        if any(v is not None for v in values.values()):
            stats[metric] = {s: float("nan") if v is None else float(v) for s, v in values.items()}
    return Evaluation(run, condition, path, None, stats)


def _final_evaluation(run: RunFolder) -> Path | None:
    """A transfer run's ``transfer.npz``; a training run's last ``step_XXXXXX.npz``."""
    evals = run.path / "eval"
    if run.mode == "transfer":
        path = evals / "transfer.npz"
        return path if path.is_file() else None
    steps = sorted(evals.glob("step_*.npz"), key=lambda p: int(p.stem.removeprefix("step_")))
    return steps[-1] if steps else None


def run_evaluations(run: RunFolder) -> list[Evaluation]:
    """Every evaluation of ``run``: one per ``mode=eval`` condition, and its final evaluation
    under its training perturbation unless ``mode=eval`` wrote that condition too."""
    evals, out = run.path / "eval", []
    for path in sorted(evals.glob("eval_*.json")):
        npz, settings_path = path.with_suffix(".npz"), path.with_name(path.stem + SETTINGS_SUFFIX)
        settings = OmegaConf.load(settings_path) if settings_path.is_file() else None
        condition = (
            str(settings.get("condition") or settings.perturbation.name)
            if settings
            else path.stem.removeprefix("eval_")
        )
        if npz.is_file():
            out.append(_from_npz(run, condition, npz, settings.eval if settings else run.cfg.eval))
        else:
            out.append(_from_json(run, condition, path))
    final = _final_evaluation(run)
    if final is not None and run.perturbation not in {e.condition for e in out}:
        out.append(_from_npz(run, run.perturbation, final, run.cfg.eval))
    return out


# ---------------------------------------------------------------- groups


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


# ---------------------------------------------------------------- table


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


HAIRPIN = "eval/hairpin.npz"  # a run's episode through the hairpin (mode=transfer_comparison)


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


# ---------------------------------------------------------------- figures


def pooled_steps(members: list[Evaluation]) -> dict[str, np.ndarray]:
    """Each metric's per-step values of ``members`` concatenated (those that have them)."""
    with_steps = [e.steps for e in members if e.steps]
    return {
        m: np.concatenate([s[m] for s in with_steps])
        for m in METRICS
        if with_steps and all(m in s for s in with_steps)
    }


def robustness_figure(
    evaluations: list[Evaluation], groups: Mapping[Path, Group], path: Path
) -> Path:
    """Fig. 4: per condition a box per group, over every seed's steps."""
    steps: dict[str, dict[str, dict[str, np.ndarray]]] = defaultdict(dict)
    for (name, condition), members in cells(evaluations, groups).items():
        pooled = pooled_steps(members)
        if pooled:
            steps[condition][name] = pooled
    return robustness_boxplot({c: steps[c] for c in order_conditions(steps)}, path)


def with_hairpin(evaluation: Evaluation) -> np.ndarray:
    """The evaluation's paths ``[episodes, T, 3]`` and, where its run has one, the episode
    through the hairpin (``eval/hairpin.npz`` of ``mode=transfer_comparison``) after them."""
    hairpin = evaluation.run.path / HAIRPIN
    if not hairpin.is_file():
        return evaluation.pose
    with np.load(hairpin) as npz:
        extra = npz["pose"]
    steps = min(extra.shape[1], evaluation.pose.shape[1])
    return np.concatenate([evaluation.pose[:, :steps], extra[:, :steps]])


def transfer_comparison(
    evaluations: list[Evaluation], groups: Mapping[Path, Group], path: Path
) -> Path | None:
    """Fig. 5, when there are transfer runs: their groups and every other group on the same
    robot and condition, boxes over every seed's steps, and each one's lowest seed's paths on
    the evaluation lake (with its hairpin episode, :func:`with_hairpin`). None without
    transfer runs."""
    import envs

    targets = {(e.run.robot, e.condition) for e in evaluations if e.run.mode == "transfer"}
    if not targets:
        return None
    several = len({c for _, c in targets}) > 1
    steps, poses = {}, {}
    for (name, condition), members in cells(evaluations, groups).items():
        members = [e for e in members if (e.run.robot, e.condition) in targets]
        pooled = pooled_steps(members)
        if not pooled:
            continue
        label = f"{name} / {condition}" if several else name
        steps[label] = pooled
        shown = [e for e in members if e.pose is not None and e.lake == "evaluation"]
        if shown:
            poses[label] = with_hairpin(shown[0])
    lake = envs.evaluation_lake()
    return transfer_figure(steps, poses, lake.shore, lake.follow_line, path)


def prediction_report(
    runs: list[RunFolder],
    groups: Mapping[Path, Group],
    root: Path,
    policy: str = "noisy",
    sequences: int = 16,
) -> list[dict[str, Any]]:
    """Fig. 2: each training run with a dynamics slot and a checkpoint, its open-loop error
    (5 observed, 45 predicted) per component on ``sequences`` fresh sequences of ``policy`` per
    robot and training perturbation; writes ``fig2_prediction.csv`` (columns group, run, seed,
    robot, dynamics, condition, test_policy, component, model_error, constant_error, ratio) and
    ``fig2_prediction.png`` (error per predicted step, mean over each group's runs). Returns the
    rows ([] and no files when no run qualifies)."""
    chosen = [
        r
        for r in runs
        if r.cfg.agent.uses_dynamics and r.mode == "train" and (r.path / "checkpoint.pt").is_file()
    ]
    rows: list[dict[str, Any]] = []
    curves: dict[str, list[np.ndarray]] = defaultdict(list)
    constants: dict[str, np.ndarray] = {}
    batches: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="physdreamer_report_") as scratch:
        for run in chosen:
            key = OmegaConf.to_yaml({"robot": run.cfg.robot, "perturbation": run.cfg.perturbation})
            if key not in batches:
                folder = Path(scratch) / f"test_{len(batches)}"
                batches[key] = fresh_sequences(run.cfg, policy, folder, sequences=sequences)
            try:
                dynamics = trained_dynamics(run.cfg, run.path / "checkpoint.pt")
            except (OSError, ValueError, KeyError) as error:
                print(f"[report] Fig. 2 skips {run.path}: {error}")
                continue
            errors = prediction_errors(dynamics, batches[key])
            model, constant = error_curves(dynamics, batches[key])
            name = groups[run.path].name
            curves[name].append(model.numpy())
            constants[f"constant velocity ({run.robot}, {run.perturbation})"] = constant.numpy()
            for c in "uvr":
                rows.append(
                    {
                        "group": name,
                        "run": str(run.path.relative_to(root)),
                        "seed": run.seed,
                        "robot": run.robot,
                        "dynamics": run.dynamics,
                        "condition": run.perturbation,
                        "test_policy": policy,
                        "component": c,
                        "model_error": errors[f"model_{c}"],
                        "constant_error": errors[f"constant_{c}"],
                        "ratio": errors[f"ratio_{c}"],
                    }
                )
    if rows:
        write_csv(root / "fig2_prediction.csv", rows)
        prediction_errors_plot(
            {f"{name} (n={len(c)})": np.mean(c, 0) for name, c in curves.items()},
            constants,
            root / "fig2_prediction.png",
        )
    return rows


# ---------------------------------------------------------------- the report


def load_runs(root: Path, ignore: Iterable[str] = ()) -> list[RunFolder]:
    """Every run folder under ``root``; ReportError naming the folder when there is none."""
    paths = find_run_folders(root)
    if not paths:
        raise ReportError(
            f"{root} holds no run folders (a folder with .hydra/config.yaml and metrics.csv or "
            f"eval/*.json); point report.dir at outputs/, a multirun folder or a run folder"
        )
    return [load_run(p, ignore) for p in paths]


def write_report(report: DictConfig) -> Path:
    """The report of ``report.dir`` (``report``: the ``report`` config node): results.csv,
    results.md (printed too), fig4_robustness.png, fig5_transfer.png (transfer runs only),
    fig2_prediction.{png,csv} (``report.prediction``); returns the folder."""
    root = Path(report.dir)
    runs = load_runs(root, report.get("ignore") or ())
    runs = [r for r in runs if r.mode != "pretrain_dynamics"]  # a dynamics model, no policy
    evaluations, without = [], []
    for run in runs:
        found = run_evaluations(run)
        evaluations += found
        if not found:
            without.append(run.path)
    for path in without:
        print(f"[report] {path}: no evaluation yet, left out")
    if not evaluations:
        raise ReportError(f"none of the {len(runs)} run folders under {root} has an evaluation")
    evaluated = [r for r in runs if r.path not in without]
    groups, labels = assign_groups(evaluated, evaluations)
    for (name, condition), members in cells(evaluations, groups).items():
        seeds = [e.run.seed for e in members]
        for seed in sorted({s for s in seeds if seeds.count(s) > 1}):
            print(
                f"[report] warning: {name} / {condition}: seed {seed} is in {seeds.count(seed)} "
                "run folders (same config): counted as separate samples"
            )
    written = [write_csv(root / "results.csv", result_rows(evaluations, groups, root))]
    table = results_markdown(evaluations, groups, labels, root) + hairpin_markdown(
        evaluated, groups
    )
    (root / "results.md").write_text(table)
    print(table)
    written += [
        root / "results.md",
        robustness_figure(evaluations, groups, root / "fig4_robustness.png"),
    ]
    written.append(transfer_comparison(evaluations, groups, root / "fig5_transfer.png"))
    if report.get("prediction", True):
        policy = str(report.get("prediction_policy", "noisy"))
        sequences = int(report.get("prediction_sequences", 16))
        if prediction_report(evaluated, groups, root, policy, sequences):
            written += [root / "fig2_prediction.csv", root / "fig2_prediction.png"]
        else:
            print("[report] Fig. 2: no training run with a dynamics slot and a checkpoint")
    names = ", ".join(p.name for p in written if p is not None)
    print(f"[report] wrote {names} into {root}")
    return root
