"""``validate``: the checks that need the whole config (a schema checks each key alone);
ValueError naming the problem."""

from __future__ import annotations

import inspect
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from hydra.utils import get_method
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from physdreamer.config.checks import check_machine, check_schema_keys
from physdreamer.config.folders import (
    PRETRAIN,
    condition,
    group_option,
    pretrained_dynamics,
    pretrains_dynamics,
    set_values,
)
from physdreamer.config.resume import check_resume
from physdreamer.config.schema import EPISODE_STEPS, HELD_SEGMENT, Mode

#: the pretraining policies with held random segments of HELD_SEGMENT steps
SEGMENTED_POLICIES = ("held", "mixed")


def accepted_kwargs(target: Any) -> dict[str, inspect.Parameter] | None:
    """The keywords ``target`` accepts; a class whose ``__init__`` forwards ``**kwargs`` to its
    bases accepts theirs too. None if it accepts anything."""
    params: dict[str, inspect.Parameter] = {}
    bases = [c.__init__ for c in target.__mro__ if "__init__" in vars(c)] if inspect.isclass(
        target
    ) else [target]
    for function in bases:
        own = inspect.signature(function).parameters
        params |= {k: p for k, p in own.items() if p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)}
        if not any(p.kind is p.VAR_KEYWORD for p in own.values()):
            return params
    return None


def check_target_kwargs(node: DictConfig, where: str, provided: tuple[str, ...] = ()) -> None:
    """Fail early if a ``_target_`` node names a key its callable does not accept."""
    params = accepted_kwargs(get_method(node._target_))
    if params is None:
        return
    unknown = sorted(set(node.keys()) - {"_target_", *params} - set(provided))
    if unknown:
        raise ValueError(
            f"{where}: unknown key(s) {unknown} for {node._target_}; "
            f"accepted: {sorted(k for k in params if k not in ('self', *provided))}"
        )


_MISSING_HINTS = {
    "dynamics.checkpoint": "dynamics=frozen needs dynamics.checkpoint=<path to dynamics.pt> "
    "(written by mode=pretrain_dynamics), or dynamics.checkpoint=pretrain to pretrain it first",
    "transfer.source_run": "transfer needs transfer.source_run=<a PhysDreamer run folder on the "
    "source robot>",
}


def _missing_keys(node: DictConfig, prefix: str = ""):
    """Dotted keys whose value is ``???``, without resolving interpolations."""
    for key in node.keys():
        if OmegaConf.is_missing(node, key):
            yield f"{prefix}{key}"
        else:
            child = node._get_node(key)
            if isinstance(child, DictConfig) and not child._is_interpolation():
                yield from _missing_keys(child, f"{prefix}{key}.")


def _floats(node: DictConfig | ListConfig, prefix: str = "") -> Iterator[tuple[str, float]]:
    """Dotted keys and values of every float in ``node``; ``???`` values and interpolations
    are left out (an interpolation's source is checked where it is set)."""
    keys = node.keys() if isinstance(node, DictConfig) else range(len(node))
    for key in keys:
        if OmegaConf.is_missing(node, key) or OmegaConf.is_interpolation(node, key):
            continue
        value = node[key]
        if isinstance(value, DictConfig | ListConfig):
            yield from _floats(value, f"{prefix}{key}.")
        elif isinstance(value, float):
            yield f"{prefix}{key}", value


#: (dotted key, lower bound, whether the bound itself is allowed)
_BOUNDS = (
    ("seed", 0, True),
    ("threads", 1, True),
    ("train.env_steps", 0, False),
    ("train.batch_size", 1, True),
    ("train.seq_len", 1, True),
    ("train.prefill_hold", 1, True),
    ("agent.model.action_repeat", 1, True),
    ("train.disk_reserve_mb", 0, True),
    ("train.updates_per_episode", 0, True),
    ("train.model_warmup_updates", 0, True),
    ("train.mirror_share", 0, True),
    ("train.peninsula_share", 0, True),
    ("train.spawn_reversed_share", 0, True),
    ("agent.model.explore_segments", 0, True),
    ("agent.model.explore_correlation", 0, True),
    ("train.eval_every_episodes", 1, True),
    ("train.checkpoint_every_updates", 1, True),
    ("eval.episodes", 1, True),
    ("dynamics.overshoot", 0, True),
    ("learner.model_lr", 0, False),
    ("learner.actor_lr", 0, False),
    ("learner.value_lr", 0, False),
    ("learner.grad_clip", 0, False),
)


#: (dotted key, upper bound, whether the bound itself is allowed); the lower bounds are in
#: ``_BOUNDS``
_UPPER_BOUNDS = (
    ("train.mirror_share", 1, True),
    ("train.peninsula_share", 1, True),
    ("train.spawn_reversed_share", 1, True),
    ("agent.model.explore_segments", 1, True),
    ("agent.model.explore_correlation", 1, False),
)


def _check_numbers(cfg: DictConfig) -> None:
    """Every float finite, and the counts, rates, shares and limits of ``_BOUNDS`` and
    ``_UPPER_BOUNDS`` in range."""
    for key, value in _floats(cfg):
        if not math.isfinite(value):
            raise ValueError(f"{key} must be finite, got {value}")
    for key, bound, inclusive in _BOUNDS:
        value = OmegaConf.select(cfg, key)
        if value is None and key == "threads":
            continue  # the job's CPU allocation
        if not (value >= bound if inclusive else value > bound):
            raise ValueError(f"{key} must be {'>=' if inclusive else '>'} {bound}, got {value}")
    for key, bound, inclusive in _UPPER_BOUNDS:
        value = OmegaConf.select(cfg, key)
        if not (value <= bound if inclusive else value < bound):
            raise ValueError(f"{key} must be {'<=' if inclusive else '<'} {bound}, got {value}")


def validate(cfg: DictConfig) -> None:
    """Checks that need the whole config; raises ValueError naming the problem."""
    check_resume(cfg)
    check_schema_keys(cfg)
    check_machine(cfg)
    _check_numbers(cfg)
    if cfg.mode == Mode.eval:
        if not cfg.run_dir:
            raise ValueError("mode=eval needs run_dir=<a run folder under outputs/>")
        return  # the run folder's own config is used
    if cfg.mode == Mode.report:
        _check_report(cfg.report)
        return  # each run folder's own config is used
    missing = [
        k for k in _missing_keys(cfg) if cfg.agent.uses_dynamics or k != "dynamics.checkpoint"
    ]
    if missing:
        raise ValueError("; ".join(_MISSING_HINTS.get(k, f"missing value: {k}") for k in missing))
    if pretrains_dynamics(cfg) and cfg.mode != Mode.train:
        raise ValueError(
            f"dynamics.checkpoint={PRETRAIN} pretrains the frozen slot inside a training run "
            f"(mode=train), not in mode={cfg.mode}: give a dynamics.pt path"
        )
    if cfg.mode in (Mode.transfer, Mode.transfer_comparison) and cfg.transfer.name == "none":
        raise ValueError(f"mode={cfg.mode} needs a transfer pairing, e.g. transfer=heron_to_husky")
    if cfg.mode == Mode.transfer_comparison:
        _check_transfer_comparison(cfg)
    for spec in cfg.eval.conditions:
        try:
            condition(spec)
        except (ValueError, OmegaConfBaseException) as error:
            raise ValueError(f"eval.conditions: {error}") from None
    if cfg.train.env_steps % EPISODE_STEPS or cfg.pretrain.env_steps % EPISODE_STEPS:
        raise ValueError(
            f"train.env_steps ({cfg.train.env_steps}) and pretrain.env_steps "
            f"({cfg.pretrain.env_steps}) must be whole episodes: multiples of {EPISODE_STEPS}"
        )
    overshoot = cfg.dynamics.overshoot
    if overshoot and not (cfg.agent.uses_dynamics and cfg.dynamics.name == "learned"):
        raise ValueError(
            f"dynamics.overshoot={overshoot} trains a learned dynamics slot; "
            f"dynamics={cfg.dynamics.name} with agent={cfg.agent.name} has none to train"
        )
    _check_overshoot_fits(
        "dynamics.overshoot",
        overshoot,
        min(cfg.train.seq_len, cfg.pretrain.seq_len),
        f"train.seq_len={cfg.train.seq_len} / pretrain.seq_len={cfg.pretrain.seq_len}",
    )
    _check_pretrained_slot(cfg)
    if not 0.0 <= cfg.pretrain.weight_average < 1.0:
        raise ValueError(
            f"pretrain.weight_average must be in [0, 1), got {cfg.pretrain.weight_average}"
        )
    if cfg.pretrain.action_noise < 0:
        raise ValueError(f"pretrain.action_noise must be >= 0, got {cfg.pretrain.action_noise}")
    if cfg.device not in ("auto", "cpu", "cuda") and not str(cfg.device).startswith("cuda:"):
        raise ValueError(f"device must be auto, cpu or cuda[:N], got {cfg.device!r}")
    for key, choices in (
        ("pretrain.policy", ("scripted", "mixed", "noisy", "random", "held")),
        ("train.prefill_policy", ("random", "mixed")),
        ("eval.lake", ("evaluation", "random", "held_out")),
        ("learner.precision", ("fp32", "bf16", "auto")),
    ):
        if OmegaConf.select(cfg, key) not in choices:
            raise ValueError(f"{key} must be one of {choices}, got {OmegaConf.select(cfg, key)!r}")
    _check_action_repeat(cfg)
    built_in = ("dynamics", "n_beams", "action_dim", "target_speed", "velocity_reward")
    check_target_kwargs(cfg.agent.model, "agent.model", provided=built_in)
    if cfg.agent.uses_dynamics:
        check_target_kwargs(cfg.dynamics.model, "dynamics.model")


def _check_action_repeat(cfg: DictConfig) -> None:
    """An action repeat k > 1 needs episodes of whole decisions and held segments of whole
    decisions (the prefill's, and those of the data a frozen slot pretrains on); a transfer
    checks its source run's repeat when it opens it."""
    k = OmegaConf.select(cfg, "agent.model.action_repeat", default=1)
    if k == 1:
        return
    name = f"agent.model.action_repeat={k}"
    if EPISODE_STEPS % k:
        raise ValueError(f"{name} must divide the {EPISODE_STEPS}-step episode")
    if cfg.train.prefill_hold % k:
        raise ValueError(
            f"{name} needs a train.prefill_hold that is a multiple of {k}, got "
            f"{cfg.train.prefill_hold}"
        )
    segments = OmegaConf.select(cfg, "agent.model.explore_segments", default=0.0)
    segment_steps = OmegaConf.select(cfg, "agent.model.explore_segment_steps", default=k)
    if segments and (segment_steps < k or segment_steps % k):
        raise ValueError(
            f"{name} needs an agent.model.explore_segment_steps that is a positive multiple "
            f"of {k}, got {segment_steps}"
        )
    pretrains = (
        cfg.mode == Mode.pretrain_dynamics
        or pretrains_dynamics(cfg)
        or (cfg.mode == Mode.transfer_comparison
            and cfg.transfer_comparison.frozen_dynamics == PRETRAIN)
    )
    if pretrains and cfg.pretrain.policy in SEGMENTED_POLICIES and HELD_SEGMENT % k:
        raise ValueError(
            f"{name} pretrains on actions held whole decisions, so the repeat must divide "
            f"pretrain.policy={cfg.pretrain.policy}'s {HELD_SEGMENT}-step segments"
        )


def _check_transfer_comparison(cfg: DictConfig) -> None:
    """A PhysDreamer agent; the source robot is a robot option; ``frozen_dynamics`` is
    pretrain, null or a file."""
    if not cfg.agent.uses_dynamics:
        raise ValueError(
            f"mode=transfer_comparison transfers a PhysDreamer agent's environment model, "
            f"not agent={cfg.agent.name}"
        )
    group_option("robot", cfg.transfer.source_robot)
    frozen = cfg.transfer_comparison.frozen_dynamics
    if frozen not in (None, "pretrain") and not Path(frozen).is_file():
        raise ValueError(
            f"transfer_comparison.frozen_dynamics={frozen}: no such file (a dynamics.pt of "
            "mode=pretrain_dynamics, pretrain, or null)"
        )


def _check_report(report: DictConfig) -> None:
    """``mode=report``: ``report.dir`` names an existing folder; the test policy is known."""
    if not report.dir:
        raise ValueError(
            "mode=report needs report.dir=<a folder holding run folders, e.g. outputs/ or a "
            "multirun folder>"
        )
    if not Path(report.dir).is_dir():
        raise ValueError(f"report.dir={report.dir}: no such folder")
    policies = ("scripted", "mixed", "noisy", "random", "held")
    if report.prediction_policy not in policies:
        raise ValueError(
            f"report.prediction_policy must be one of {policies}, got {report.prediction_policy!r}"
        )
    if report.prediction_sequences < 1:
        raise ValueError(
            f"report.prediction_sequences must be >= 1, got {report.prediction_sequences}"
        )


def _changed_values(values: dict, defaults: dict, prefix: str = "") -> list[str]:
    """The dotted keys of ``values`` whose value differs from ``defaults`` (or is not in it)."""
    out = []
    for key, value in values.items():
        default = defaults.get(key)
        if isinstance(value, dict):
            nested = default if isinstance(default, dict) else {}
            out += _changed_values(value, nested, f"{prefix}{key}.")
        elif value != default:
            out.append(f"{prefix}{key}={value}")
    return out


def _check_overshoot_fits(key: str, overshoot: int, steps: int, slices: str) -> None:
    """An open-loop overshoot of 0 to ``steps``: the rollouts must fit in a replayed slice."""
    if not 0 <= overshoot <= steps:
        raise ValueError(f"{key}={overshoot} does not fit in a slice of {slices} steps")


def _check_pretrained_slot(cfg: DictConfig) -> None:
    """``dynamics.pretrain`` changed from the frozen option's values only where the run
    pretrains, and its overshoot fits."""
    if cfg.dynamics.name != "frozen":
        return
    if not pretrains_dynamics(cfg):
        changed = _changed_values(
            set_values(cfg.dynamics.get("pretrain") or {}),
            set_values(group_option("dynamics", "frozen").pretrain),
        )
        if changed:
            raise ValueError(
                f"dynamics.pretrain.{changed[0]} sets the slot a run pretrains (dynamics."
                f"checkpoint={PRETRAIN}); dynamics.checkpoint={cfg.dynamics.checkpoint} is "
                "already trained"
            )
        return
    learned = pretrained_dynamics(cfg)
    _check_overshoot_fits(
        "dynamics.pretrain.overshoot",
        learned.overshoot,
        cfg.pretrain.seq_len,
        f"pretrain.seq_len={cfg.pretrain.seq_len}",
    )
    check_target_kwargs(learned.model, "dynamics.pretrain.model")
