"""``resume=<run folder>``: the run's own settings replace this launch's, and the learning
settings a checkpoint records (a resume or a figure's member is refused under others)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import is_dataclass
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf


def resume_or(resume: str | None, fresh: str) -> str:
    """``hydra.run.dir``: the run folder ``resume`` (which must exist), else ``fresh``.

    Hydra resolves it before it creates the folder, so a typo'd ``resume=`` exits here instead
    of starting a new run at that path. SystemExit, like launch.py's config errors: Hydra would
    bury any other exception raised here in a long traceback."""
    if not resume:
        return fresh
    if not Path(resume).is_dir():
        raise SystemExit(f"config error: resume={resume}: no such run folder")
    if not (Path(resume) / ".hydra" / "config.yaml").is_file():
        raise SystemExit(
            f"config error: resume={resume} is not a physdreamer run folder (no .hydra/config.yaml)"
        )
    hydra_dir = Path(resume) / ".hydra"
    if str(hydra_dir) not in _RESUMED:  # before Hydra writes this launch's files over them
        _RESUMED[str(hydra_dir)] = {f.name: f.read_bytes() for f in hydra_dir.glob("*.yaml")}
    return resume


#: ``.hydra`` folder of a ``resume=`` run -> its files as they were before this launch
_RESUMED: dict[str, dict[str, bytes]] = {}

#: config keys (a prefix covers its subtree) a resume may change: how the run is driven and
#: how long it goes on, not what it learns
RESUMABLE_CHANGES = (
    "resume", "resume_fresh", "progress", "progress_every_s", "threads", "device", "logger",
    "train.env_steps", "train.plots", "train.checkpoint_every_updates", "train.disk_reserve_mb",
    "eval.conditions",
)


def _leaves(node: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(node, dict):
        out = {}
        for key, value in node.items():
            out |= _leaves(value, f"{prefix}{key}.")
        return out
    return {prefix[:-1]: node}


def _command_line_keys() -> list[str]:
    """The keys this launch's command line overrides (``+``/``++``/``~`` stripped), ``resume``
    aside."""
    keys = (o.split("=", 1)[0].lstrip("+~") for o in HydraConfig.get().overrides.task)
    return [k for k in keys if k not in ("resume", "resume_fresh")]


def _under(key: str, prefixes: Iterable[str]) -> bool:
    return any(key == p or key.startswith(f"{p}.") for p in prefixes)


def check_resume(cfg: DictConfig) -> None:
    """``resume=<folder>`` continues that run with *its* settings: the run's own
    ``.hydra/config.yaml`` replaces this launch's composition (group options included), except
    for :data:`RESUMABLE_CHANGES` given on the command line (``train.env_steps=...`` to go on
    for longer); keys the run did not have yet keep their defaults. A command-line
    override that contradicts the run is refused: ValueError naming every such key with both
    values, after putting the folder's ``.hydra`` files back as they were, so the refused
    launch leaves the run untouched. An accepted resume leaves them as the run's, its
    ``config.yaml`` with the resumable changes."""
    if not cfg.get("resume"):
        return
    hydra_dir = Path(cfg.resume) / ".hydra"
    saved = _RESUMED.get(str(hydra_dir))
    if saved is None:
        return  # not launched through Hydra's run dir (a test calling train() directly)
    run_cfg = OmegaConf.create(saved["config.yaml"].decode())
    before = _leaves(OmegaConf.to_container(run_cfg))
    now = _leaves(OmegaConf.to_container(cfg, enum_to_str=True))
    explicit = _command_line_keys()
    allowed = [key for key in explicit if _under(key, RESUMABLE_CHANGES)]
    changed = sorted(  # back to the run's value: all but the resumable changes asked for
        key for key in before.keys() & now.keys()
        if before[key] != now[key] and not _under(key, allowed)
    )
    run_choices = OmegaConf.create(saved.get("hydra.yaml", b"{}").decode())
    run_choices = OmegaConf.select(run_choices, "hydra.runtime.choices", default={})
    choices = HydraConfig.get().runtime.choices
    refused = {key: (now[key], before[key]) for key in changed if _under(key, explicit)}
    refused |= {  # groups of the global package (experiment) have no keys of their own
        group: (choices[group], run_choices.get(group))
        for group in explicit
        if group in choices and group not in cfg and choices[group] != run_choices.get(group)
    }
    if refused:
        for name, data in saved.items():
            (hydra_dir / name).write_bytes(data)
        details = ", ".join(f"{k}={v!r} (run: {r!r})" for k, (v, r) in sorted(refused.items()))
        raise ValueError(
            f"resume={cfg.resume} with settings that differ from the run's: {details}. Resume "
            f"with the run's own settings (resume= alone takes them), or start a new run "
            f"folder for these"
        )
    for group, option in choices.items():  # another option's node: take the run's whole
        if group in cfg and group in run_cfg and not _under(group, RESUMABLE_CHANGES):
            if option != run_choices.get(group, option):  # typed like the schema's node
                schema = OmegaConf.get_type(cfg, group)
                typed = OmegaConf.structured(schema) if is_dataclass(schema) else {}
                cfg[group] = OmegaConf.merge(typed, run_cfg[group])
    for key in changed:
        OmegaConf.update(cfg, key, before[key], merge=False)
    for name, data in saved.items():
        (hydra_dir / name).write_bytes(data)
    (hydra_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg))


#: the subtrees that decide what a training run learns (its checkpoint records their values)
LEARNING_SETTINGS = (
    "seed", "velocity_reward", "robot", "perturbation", "agent", "dynamics", "learner", "train",
    "collector",
)
#: ... less these: where the slot's checkpoint lies (a copied run moves it), and the
#: resumable changes
NOT_LEARNING_SETTINGS = ("dynamics.checkpoint", *RESUMABLE_CHANGES)


def learning_settings(cfg: DictConfig) -> dict[str, Any]:
    """``{dotted key: value}`` of every setting that shapes what a training run learns
    (:data:`LEARNING_SETTINGS`, resolved): two runs that agree on these train the same agent."""
    tree = OmegaConf.to_container(cfg, resolve=True, enum_to_str=True)
    leaves = _leaves({key: tree[key] for key in LEARNING_SETTINGS if key in tree})
    return {k: v for k, v in leaves.items() if not _under(k, NOT_LEARNING_SETTINGS)}


def settings_differences(saved: dict[str, Any], cfg: DictConfig) -> dict[str, tuple[Any, Any]]:
    """``{key: (cfg's value, saved value)}`` where ``cfg``'s learning settings differ from
    ``saved`` (a checkpoint's); keys only one side has (a setting added or removed since) are
    not compared."""
    now = learning_settings(cfg)
    return {k: (now[k], saved[k]) for k in sorted(now.keys() & saved.keys()) if now[k] != saved[k]}
