"""Launch checks: every key a command line names is in the schema, the machine has what the
config asks for (CUDA, a logger's package), and the whole config is validated before Hydra
creates the run folder (:class:`LaunchCheck`, a Hydra callback in ``conf/config.yaml``), so a
refused launch is one line (``config error: ...``) and leaves no folder behind."""

from __future__ import annotations

import copy
import dataclasses
import importlib.util
import shutil
import sys
import typing
from functools import cache
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf, open_dict, read_write

from physdreamer.config.schema import Config, DynamicsConf

#: extras of pyproject.toml that install a logger backend's package
LOGGER_PACKAGES = {"wandb": ("wandb", "wandb"), "tensorboard": ("tensorboard", "tensorboard")}
#: what Hydra writes into a run folder before the run starts: a folder holding nothing else
#: holds no results
HYDRA_FILES = (".hydra", "launch.log")


@cache
def schema_keys(schema: type) -> dict[str, Any]:
    """``{key: type}`` of a schema dataclass (its string annotations resolved)."""
    hints = typing.get_type_hints(schema)
    return {f.name: hints[f.name] for f in dataclasses.fields(schema)}


def _unknown(key: str, part: str, where: str, keys: dict[str, Any]) -> ValueError:
    return ValueError(
        f"{key}: unknown key {part!r} in {where or 'the config'}; accepted: "
        f"{', '.join(sorted(keys))}"
    )


def check_schema_key(key: str) -> None:
    """A dotted key (a command-line override's) names a key of the schema; keys under a
    free-form node (``agent.model``, ``dynamics.model``, ...) are checked once the config is
    composed (:func:`check_schema_keys`). ValueError naming the accepted keys."""
    schema: type = Config
    parts = key.split(".")
    for i, part in enumerate(parts):
        keys = schema_keys(schema)
        where = ".".join(parts[:i])
        if part not in keys:
            raise _unknown(key, part, where, keys)
        kind = keys[part]
        if dataclasses.is_dataclass(kind):
            schema = kind
            continue
        if i < len(parts) - 1 and kind is not Any:
            raise ValueError(f"{key}: {'.'.join(parts[: i + 1])} is a value, not a group of keys")
        return


def check_command_line(
    args: list[str], groups: set[str], conf_dir: Path | None = None
) -> None:
    """Each ``key=value`` override of ``args`` (with or without ``+``/``++``) whose key is not a
    config group (``groups``) or under ``hydra`` names a key of the schema: Hydra's own hint
    for an unknown key (``+key=...``) would add it unread. Arguments Hydra cannot parse are
    left to Hydra. With ``conf_dir``, a ``<group>.model.<key>`` must be a keyword of one of the
    group's ``_target_`` classes."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    candidates = [a for a in args if "=" in a and not a.startswith("-")]
    try:
        overrides = OverridesParser.create().parse_overrides(candidates)
    except Exception:  # noqa: BLE001 - Hydra reports its own syntax errors
        return
    for override in overrides:
        key = override.key_or_group
        if override.package or key.split(".")[0] == "hydra" or key.split("/")[0] == "hydra":
            continue
        if override.is_delete():
            continue
        if key in groups:
            value = override.value()
            if conf_dir is not None and isinstance(value, str) and value != "null":
                options = sorted(p.stem for p in (conf_dir / key).glob("*.yaml"))
                if value not in options:
                    raise ValueError(
                        f"{key}={value}: Could not find '{key}/{value}'; the options are "
                        f"{', '.join(options)}"
                    )
            continue
        check_schema_key(key)
        parts = key.split(".")
        if len(parts) == 3 and parts[1] == "model" and conf_dir is not None:
            _check_model_key(key, conf_dir)


def _check_model_key(key: str, conf_dir: Path) -> None:
    """``<group>.model.<name>``: a keyword one of the group's ``_target_`` classes accepts (the
    option's own is checked once the config is composed)."""
    from hydra.utils import get_method

    from physdreamer.config.validation import accepted_kwargs

    group, _, name = key.split(".")
    accepted: set[str] = set()
    for path in sorted((conf_dir / group).glob("*.yaml")):
        target = OmegaConf.select(OmegaConf.load(path), "model._target_")
        if target is None:
            continue
        params = accepted_kwargs(get_method(target))
        if params is None:
            return
        accepted |= set(params) - {"self"}
    if accepted and name not in accepted:
        raise ValueError(
            f"{key}: unknown key {name!r} for {group}.model; accepted: "
            f"{', '.join(sorted(accepted))}"
        )


def check_schema_keys(cfg: DictConfig) -> None:
    """Every key of the composed ``cfg`` is in the schema: ``+key=...`` adds keys Hydra's typed
    nodes would refuse otherwise. The free-form ``model`` nodes are checked against their
    ``_target_``'s keywords (``validate``), ``dynamics.pretrain`` against the dynamics schema."""

    def walk(node: DictConfig, schema: type, prefix: str) -> None:
        keys = schema_keys(schema)
        for key in node.keys():
            dotted = f"{prefix}{key}"
            if key not in keys:
                raise _unknown(dotted, str(key), prefix[:-1], keys)
            if OmegaConf.is_missing(node, key) or OmegaConf.is_interpolation(node, key):
                continue
            child = node[key]
            if dataclasses.is_dataclass(keys[key]) and isinstance(child, DictConfig):
                walk(child, keys[key], f"{dotted}.")

    walk(cfg, Config, "")
    pretrain = OmegaConf.select(cfg, "dynamics.pretrain")
    if isinstance(pretrain, DictConfig):
        walk(pretrain, DynamicsConf, "dynamics.pretrain.")


def check_machine(cfg: DictConfig) -> None:
    """What the config asks of this machine: CUDA for ``device=cuda``, bf16 arithmetic for
    ``learner.precision=bf16`` (as ``physdreamer.agent.precision`` detects it), the logger's
    package."""
    import torch

    device = str(cfg.device)
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device={device} but no CUDA device is available (device=auto or cpu)")
    on_cpu = not device.startswith("cuda") and not (device == "auto" and torch.cuda.is_available())
    bf16 = str(OmegaConf.select(cfg, "learner.precision", default="fp32")) == "bf16"
    if bf16 and on_cpu and not (
        torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()
    ):
        raise ValueError(
            "learner.precision=bf16 needs a CPU with AVX-512-BF16 or AMX; this one has neither "
            "(learner.precision=fp32 or auto)"
        )
    backend = str(cfg.logger.backend)
    if backend in LOGGER_PACKAGES:
        module, extra = LOGGER_PACKAGES[backend]
        if importlib.util.find_spec(module) is None:
            raise ValueError(
                f"logger={backend} needs the {module} package: pip install 'physdreamer[{extra}]'"
            )


def config_groups(conf_dir: Path) -> set[str]:
    """The config groups of ``conf_dir``: its folders, nested ones as ``hydra/launcher``."""
    return {p.relative_to(conf_dir).as_posix() for p in conf_dir.rglob("*") if p.is_dir()}


def task_config(config: DictConfig) -> DictConfig:
    """The job's config as the task function gets it: ``config`` without its ``hydra`` node."""
    task = copy.deepcopy(config)
    with read_write(task), open_dict(task):
        task.pop("hydra", None)
    return task


def discard_refused_folder(run_dir: str | Path, cfg: DictConfig) -> None:
    """Remove ``run_dir`` after a refused launch if it holds nothing but what Hydra wrote
    (:data:`HYDRA_FILES`): a folder with results, or the one ``resume=`` names, stays."""
    root = Path(run_dir)
    if cfg.get("resume") or not root.is_dir():
        return
    if all(p.name in HYDRA_FILES for p in root.iterdir()):
        shutil.rmtree(root)


class LaunchCheck(Callback):
    """Validates the composed config (``physdreamer.config.validate``) in ``on_run_start``,
    before Hydra creates the run folder, its ``.hydra/`` and ``launch.log``: a refused launch
    exits with one line, ``config error: ...``, and writes nothing. Members of a multirun are
    validated by ``launch.py``'s main, which removes a refused member's folder
    (:func:`discard_refused_folder`)."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        from physdreamer.config.validation import validate

        config = copy.deepcopy(config)
        OmegaConf.select(config, "hydra.run.dir")  # resume_or: a resumed run's files kept first
        HydraConfig.instance().set_config(config)  # check_resume reads this launch's overrides
        try:
            validate(task_config(config))
        except ValueError as error:
            sys.exit(f"config error: {error}")

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        """The checks no swept value can change (every key in the schema, the machine), before
        the sweep folder exists; each member is validated whole as it starts."""
        try:
            task = task_config(config)
            check_schema_keys(task)
            check_machine(task)
        except ValueError as error:
            sys.exit(f"config error: {error}")
