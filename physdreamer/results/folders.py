"""Reading run folders: every run folder under a folder (searched recursively), its effective
config, and its evaluations.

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
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from physdreamer.config import (
    SETTINGS_SUFFIX,
    CollectorConf,
    LearnerConf,
    TrainConf,
    group_option,
    run_folder_config,
    target_config,
    with_groups,
)

#: the columns of a run's ``metrics.csv`` (long format; written by ``runs/metrics.py``)
FIELDS = ("step", "updates", "name", "value")
#: the reward components an evaluation records per step (``eval/*.npz``)
COMPONENTS = ("reward_distance", "reward_velocity", "reward")
#: config keys (a prefix covers its subtree) that never split runs into groups
BOOKKEEPING = (
    "seed",
    "run_dir",
    "resume",
    "resume_fresh",
    "progress",
    "progress_every_s",
    "threads",
    "device",
    "logger",
    "hydra",
    "report",
    "collector.backend",  # removed keys, in older run folders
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
#: per-step metrics of the table: the reward components, |distance - 10 m|, forward speed u
METRICS = (*COMPONENTS, "distance_error", "forward_speed")
STATS = ("mean", "std", "q10", "q90")
HAIRPIN = "eval/hairpin.npz"  # a run's episode through the hairpin (mode=transfer_comparison)
_NOT_APPLICABLE = "-"  # dynamics keys of an agent without a dynamics slot


def read_metrics(path: str | Path) -> list[dict]:
    """Rows of a ``metrics.csv`` as dicts with numeric step, updates and value (an empty file,
    or one without its header, reads too)."""
    with open(path, newline="") as f:
        return [
            {
                "step": int(r[0]),
                "updates": int(r[1]),
                "name": r[2],
                "value": float(r[3]),
            }
            for r in csv.reader(f)
            if r and tuple(r) != FIELDS
        ]


def prediction_file(policy: str) -> str:
    """A run folder's Fig. 2 prediction errors on fresh ``policy`` sequences, relative to it
    (written by :func:`physdreamer.runs.prediction.predict_runs`)."""
    return f"eval/prediction_{policy}.npz"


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


#: the config nodes that no group selects: a key they lack takes the schema's default
_SCHEMA_NODES = {"train": TrainConf, "learner": LearnerConf, "collector": CollectorConf}


def with_option_defaults(cfg: DictConfig) -> DictConfig:
    """``cfg`` with the keys its robot, perturbation, dynamics and agent nodes lack (a run older
    than the key) taken from their options' files as they are now, and those its train, learner
    and collector nodes lack from the schema: a new key's default keeps the behaviour from
    before it, so an old run does not split from a new one on it."""
    filled = {}
    for name in ("robot", "perturbation", "dynamics", "agent", *_SCHEMA_NODES):
        node = cfg.get(name)
        try:
            base = (OmegaConf.structured(_SCHEMA_NODES[name]) if name in _SCHEMA_NODES
                    else group_option(name, node.name))
            filled[name] = OmegaConf.merge(base, node)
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


def load_runs(root: Path, ignore: Iterable[str] = ()) -> list[RunFolder]:
    """Every run folder under ``root``; ReportError naming the folder when there is none."""
    paths = find_run_folders(root)
    if not paths:
        raise ReportError(
            f"{root} holds no run folders (a folder with .hydra/config.yaml and metrics.csv or "
            f"eval/*.json); point report.dir at outputs/, a multirun folder or a run folder"
        )
    return [load_run(p, ignore) for p in paths]
