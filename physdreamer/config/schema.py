"""Typed schemas of the Hydra config (DESIGN §8), registered in the ConfigStore.

``conf/config.yaml`` lists ``physdreamer_schema`` first in its defaults, so every YAML value is
merged into these dataclasses: a typo'd key or a wrong type fails at start, naming it. The
``model`` nodes carry ``_target_`` and are built with ``hydra.utils.instantiate``; their keys are
checked by the constructor they target when ``validate`` instantiates nothing but inspects them.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, is_dataclass
from enum import Enum
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from hydra.utils import get_method
from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

EPISODE_STEPS = 500  # max_episode_steps of the registered simulator ids
#: ``dynamics.checkpoint`` value: pretrain the frozen slot in the training run's own folder
PRETRAIN = "pretrain"


class Choice(str, Enum):
    """A string option that prints as its value (run folders read ``train``, not ``Mode.train``)."""

    def __str__(self) -> str:
        return self.value


class Mode(Choice):
    train = "train"
    eval = "eval"
    pretrain_dynamics = "pretrain_dynamics"
    transfer = "transfer"
    report = "report"
    transfer_comparison = "transfer_comparison"


class LoggerBackend(Choice):
    csv = "csv"
    wandb = "wandb"
    none = "none"


class VelocityReward(Choice):
    learned = "learned"
    analytic = "analytic"


class CollectorBackend(Choice):
    direct = "direct"
    process = "process"
    ray = "ray"


@dataclass
class RobotConf:
    name: str = MISSING
    env_id: str = MISSING
    n_beams: int = 256
    target_speed: float = MISSING


@dataclass
class PerturbationConf:
    name: str = MISSING
    damping_scale: float = 1.0
    current_speed: float = 0.0
    current_direction: float | None = None
    proprio_noise: float = 0.0
    laser_noise: float = 0.0
    laser_dropout: float = 0.0


@dataclass
class AgentConf:
    name: str = MISSING
    uses_dynamics: bool = MISSING
    model: Any = MISSING  # {_target_: ..., kwargs of the agent class}


@dataclass
class DynamicsConf:
    name: str = MISSING
    checkpoint: str | None = MISSING  # each option sets it (null, or ??? for frozen)
    train_every: int = 0  # learned only: world-model updates between dynamics sessions
    train_steps: int = 0  # learned only: dynamics updates per session
    overshoot: int = 0  # learned only: steps of open-loop prior rollout x is also decoded along
    lr: float = 0.0
    model: Any = MISSING
    # frozen with checkpoint=pretrain only: the pretrained slot's settings, over learned.yaml's
    pretrain: Any = field(default_factory=dict)


@dataclass
class TransferConf:
    name: str = "none"
    source_robot: str | None = None
    source_run: str | None = MISSING  # each option sets it (null, or ??? for a pairing)
    online_run: str | None = None
    updates: int = 0


@dataclass
class LoggerConf:
    backend: LoggerBackend = LoggerBackend.csv
    project: str = "physdreamer"
    mode: str = "offline"


@dataclass
class TrainConf:
    env_steps: int = 50_000  # total environment steps, prefill included
    prefill_episodes: int = 5  # random-policy episodes before the first update
    prefill_hold: int = 1  # steps each uniform random prefill action is held (1: the authors')
    # random (the agent's own exploration only) | mixed: a diagnostic that prefills with the
    # scripted controller's demonstrations (half its segments held random actions)
    prefill_policy: str = "random"
    disk_reserve_mb: int = 256  # stop (checkpoint intact) before a write leaves less free
    updates_per_episode: int = 100  # train ratio: updates per 500 collected steps (paper: 100)
    batch_size: int = 16
    seq_len: int = 50
    replay_capacity: int = 1_000_000
    eval_every_episodes: int = 5
    checkpoint_every_updates: int = 100
    plots: bool = True


@dataclass
class LearnerConf:
    model_lr: float = 6e-4
    actor_lr: float = 8e-5
    value_lr: float = 8e-5
    grad_clip: float = 100.0


@dataclass
class CollectorConf:
    num_envs: int = 1  # simulators batched in one process (SerialEnv)
    backend: CollectorBackend = CollectorBackend.direct
    num_collectors: int = 1  # workers for backend=process|ray


@dataclass
class EvalConf:
    episodes: int = 5
    warmup: int = 50  # steps of each episode left out of the statistics (DESIGN §7)
    lake: str = "evaluation"
    max_steps: int = 500
    # mode=train: after training, the trained agent evaluated under each of these conditions
    # (what mode=eval writes: eval/eval_<condition>.*; one already there is skipped). An item
    # is a perturbation option's name (conf/perturbation/) or a mapping merged onto the option
    # its ``name`` names, e.g. {name: damping_x2, damping_scale: 3.0}
    conditions: list[Any] = field(default_factory=list)


@dataclass
class PretrainConf:
    # mixed: the scripted controller with half of its 25-step segments replaced by a held
    # uniform random action (covers the actions an actor takes); scripted | noisy (scripted +
    # N(0, 0.3) on the actions) | random
    policy: str = "mixed"
    # std of Gaussian noise on the scripted controller's actions of scripted and mixed (clipped
    # to [-1, 1]; noisy keeps its 0.3): the step-to-step jitter a stochastic actor's thrust has
    action_noise: float = 0.0
    env_steps: int = 20_000
    updates: int = 3_000
    batch_size: int = 16
    seq_len: int = 50
    # decay of an exponential moving average of the weights, saved instead of the last
    # iterate (0: the last iterate; 0.999 over 9,000 updates: README, Fig. 2)
    weight_average: float = 0.0


@dataclass
class ReportConf:
    """``mode=report``: tables and figures over every run folder under ``dir``."""

    # the folder searched (recursively) for run folders; results.csv, results.md and the
    # figures are written into it
    dir: str | None = None
    # Fig. 2: open-loop proprio prediction (5 observed, 45 predicted) of each run's trained
    # dynamics slot on fresh sequences; false skips it (it builds every such agent)
    prediction: bool = True
    prediction_policy: str = "noisy"  # the test sequences' controller (a pretrain.policy)
    prediction_sequences: int = 16  # test sequences of 50 steps per robot and perturbation
    # further config keys (dotted; a prefix covers its subtree) never used to split runs into
    # groups, besides the bookkeeping keys of physdreamer.results.report.BOOKKEEPING
    ignore: list[str] = field(default_factory=list)


@dataclass
class TransferComparisonConf:
    """``mode=transfer_comparison`` (paper Fig. 5): besides the offline transfer with the
    ``dynamics`` slot, which further steps run (physdreamer/comparison.py)."""

    # a second offline transfer with a frozen pretrained dynamics model of the target robot
    # (the paper's setting): pretrain (mode=pretrain_dynamics in the folder), a dynamics.pt
    # path, or null (none)
    frozen_dynamics: str | None = "pretrain"
    # the source run's agent applied unchanged to the target robot (the paper: "completely
    # failed"), evaluated as a run folder of its own
    direct: bool = True
    # Fig. 5c: each compared agent once more (eval/hairpin.npz), spawned this many m of follow
    # line before the evaluation lake's sharpest turn, the hairpin; null: no such episode
    hairpin_lead: float | None = 12.0


@dataclass
class Config:
    mode: Mode = Mode.train
    seed: int = 0
    device: str = "auto"  # auto | cpu | cuda
    threads: int = 2  # torch intra-op threads of updates (acting runs on one)
    progress: bool | None = None  # tqdm bar; None = only when stdout is a TTY
    resume: str | None = None  # a run folder to continue (train mode); it must exist
    # a run folder with a replay but no checkpoint.pt is refused (its replay is kept); true
    # discards that replay and the metrics and trains afresh there (no effect with a checkpoint)
    resume_fresh: bool = False
    run_dir: str | None = None  # eval mode: the run folder to evaluate
    # r_velocity in imagination: learned by the reward head (Dreamer v1), or analytic from the
    # imagined velocity x_hat (agents with a dynamics slot; the baselines always learn it)
    velocity_reward: VelocityReward = VelocityReward.learned
    robot: RobotConf = field(default_factory=RobotConf)
    perturbation: PerturbationConf = field(default_factory=PerturbationConf)
    agent: AgentConf = field(default_factory=AgentConf)
    dynamics: DynamicsConf = field(default_factory=DynamicsConf)
    transfer: TransferConf = field(default_factory=TransferConf)
    logger: LoggerConf = field(default_factory=LoggerConf)
    train: TrainConf = field(default_factory=TrainConf)
    learner: LearnerConf = field(default_factory=LearnerConf)
    collector: CollectorConf = field(default_factory=CollectorConf)
    eval: EvalConf = field(default_factory=EvalConf)
    pretrain: PretrainConf = field(default_factory=PretrainConf)
    report: ReportConf = field(default_factory=ReportConf)
    transfer_comparison: TransferComparisonConf = field(default_factory=TransferComparisonConf)


def register_configs() -> None:
    """Put the schema in Hydra's ConfigStore (idempotent)."""
    ConfigStore.instance().store(name="physdreamer_schema", node=Config)


def _resume_or(resume: str | None, fresh: str) -> str:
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
    "resume", "resume_fresh", "progress", "threads", "device", "logger",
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


OmegaConf.register_new_resolver("resume_or", _resume_or, replace=True)
register_configs()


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
    ("train.disk_reserve_mb", 0, True),
    ("train.updates_per_episode", 0, True),
    ("train.eval_every_episodes", 1, True),
    ("train.checkpoint_every_updates", 1, True),
    ("eval.episodes", 1, True),
    ("dynamics.overshoot", 0, True),
    ("learner.model_lr", 0, False),
    ("learner.actor_lr", 0, False),
    ("learner.value_lr", 0, False),
    ("learner.grad_clip", 0, False),
)


def _check_numbers(cfg: DictConfig) -> None:
    """Every float finite, and the counts, rates and limits of ``_BOUNDS`` in range."""
    for key, value in _floats(cfg):
        if not math.isfinite(value):
            raise ValueError(f"{key} must be finite, got {value}")
    for key, bound, inclusive in _BOUNDS:
        value = OmegaConf.select(cfg, key)
        if not (value >= bound if inclusive else value > bound):
            raise ValueError(f"{key} must be {'>=' if inclusive else '>'} {bound}, got {value}")


def validate(cfg: DictConfig) -> None:
    """Checks that need the whole config; raises ValueError naming the problem."""
    check_resume(cfg)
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
        ("pretrain.policy", ("scripted", "mixed", "noisy", "random")),
        ("train.prefill_policy", ("random", "mixed")),
        ("eval.lake", ("evaluation", "random", "held_out")),
    ):
        if OmegaConf.select(cfg, key) not in choices:
            raise ValueError(f"{key} must be one of {choices}, got {OmegaConf.select(cfg, key)!r}")
    built_in = ("dynamics", "n_beams", "action_dim", "target_speed", "velocity_reward")
    check_target_kwargs(cfg.agent.model, "agent.model", provided=built_in)
    if cfg.agent.uses_dynamics:
        check_target_kwargs(cfg.dynamics.model, "dynamics.model")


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
    policies = ("scripted", "mixed", "noisy", "random")
    if report.prediction_policy not in policies:
        raise ValueError(
            f"report.prediction_policy must be one of {policies}, got {report.prediction_policy!r}"
        )
    if report.prediction_sequences < 1:
        raise ValueError(
            f"report.prediction_sequences must be >= 1, got {report.prediction_sequences}"
        )


def save_config(cfg: DictConfig, folder: Path) -> None:
    """``folder/.hydra/config.yaml``, as Hydra writes a run's (what the report, ``mode=eval``
    and ``mode=transfer`` read a run folder's config from)."""
    (folder / ".hydra").mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, folder / ".hydra" / "config.yaml")


def pretrains_dynamics(cfg: DictConfig) -> bool:
    """``dynamics=frozen dynamics.checkpoint=pretrain``: the training run pretrains its frozen
    slot first, into :func:`pretrained_checkpoint` of its folder."""
    return (
        bool(OmegaConf.select(cfg, "agent.uses_dynamics", default=False))
        and OmegaConf.select(cfg, "dynamics.name", default=None) == "frozen"
        and OmegaConf.select(cfg, "dynamics.checkpoint", default=None) == PRETRAIN
    )


def _set_values(node: Any) -> dict:
    """The leaves of a mapping that are not null (null: "the default"), nested as they were."""
    out = {}
    items = OmegaConf.to_container(node) if isinstance(node, DictConfig) else node
    for key, value in items.items():
        value = _set_values(value) if isinstance(value, dict) else value
        if value is not None and value != {}:
            out[key] = value
    return out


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


def pretrained_dynamics(cfg: DictConfig) -> DictConfig:
    """The learned slot a training run pretrains for its frozen slot (or a transfer comparison
    for the target robot): ``conf/dynamics/learned.yaml`` with the values ``dynamics.pretrain``
    sets (not null) over it."""
    overrides = _set_values(cfg.dynamics.get("pretrain") or {})
    return OmegaConf.merge(group_option("dynamics", "learned"), overrides)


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
            _set_values(cfg.dynamics.get("pretrain") or {}),
            _set_values(group_option("dynamics", "frozen").pretrain),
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


def pretrained_checkpoint(run_dir: str | Path) -> Path:
    """Where a run with :func:`pretrains_dynamics` keeps its slot: ``run_dir/dynamics/``."""
    return Path(run_dir) / "dynamics" / "dynamics.pt"


def run_folder_config(run_dir: str | Path) -> DictConfig:
    """The resolved config a run folder was started with (``.hydra/config.yaml``); a frozen
    slot the run pretrained itself names its file in the folder."""
    path = Path(run_dir) / ".hydra" / "config.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} is not a physdreamer run folder: {path} does not exist")
    cfg = OmegaConf.load(path)
    if pretrains_dynamics(cfg):
        cfg.dynamics.checkpoint = str(pretrained_checkpoint(run_dir))
    return cfg


def with_groups(cfg: DictConfig, **groups: DictConfig) -> DictConfig:
    """A copy of ``cfg`` whose named nodes are replaced whole (not merged) by ``groups``."""
    out = cfg.copy()
    for name, node in groups.items():
        OmegaConf.update(out, name, node, merge=False, force_add=True)
    return out


# ---------------------------------------------------------------- group options and conditions

#: the project's config folder (launch.py's ``config_path``)
CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
_SCHEMAS = {"perturbation": PerturbationConf, "robot": RobotConf, "dynamics": DynamicsConf}


def _config_dirs() -> list[Path]:
    """Where Hydra looks for config files: the running app's file sources, then ``conf/``."""
    from hydra.core.hydra_config import HydraConfig

    dirs = []
    if HydraConfig.initialized():
        sources = HydraConfig.get().runtime.config_sources
        dirs = [Path(s.path) for s in sources if s.schema == "file"]
    return [*dirs, CONF_DIR]


def group_options(group: str) -> list[str]:
    """The option names of config group ``group`` (``conf/<group>/*.yaml``)."""
    return sorted({p.stem for d in _config_dirs() for p in (d / group).glob("*.yaml")})


def group_option(group: str, name: str) -> DictConfig:
    """Option ``name`` of config group ``group`` as ``group=name`` would select it, merged
    onto the group's schema; ValueError naming the options when there is none."""
    for folder in _config_dirs():
        path = folder / group / f"{name}.yaml"
        if path.is_file():
            return OmegaConf.merge(OmegaConf.structured(_SCHEMAS[group]), OmegaConf.load(path))
    raise ValueError(f"no {group} option {name!r}; the options are {group_options(group)}")


def condition(spec: Any) -> DictConfig:
    """An evaluation condition (a perturbation node) from an ``eval.conditions`` item: an
    option's name, or a mapping merged onto the option its ``name`` names (onto the schema's
    defaults when no option has that name)."""
    if isinstance(spec, str):
        return group_option("perturbation", spec)
    if not isinstance(spec, DictConfig | dict) or not spec.get("name"):
        raise ValueError(
            f"an evaluation condition is a perturbation option's name or a mapping with a name, "
            f"got {spec!r}"
        )
    name = str(spec["name"])
    base = (
        group_option("perturbation", name)
        if name in group_options("perturbation")
        else OmegaConf.structured(PerturbationConf)
    )
    return OmegaConf.merge(base, spec)


def condition_name(perturbation: DictConfig) -> str:
    """The name of what a run is evaluated under: the perturbation's name, followed by the
    values that differ from its option's, e.g. ``damping_x2[damping_scale=3.0]`` (two
    overridden conditions never share a name, so never an ``eval/eval_<name>`` file). A name
    that no option has is taken as it is."""
    name = str(perturbation.name)
    if name not in group_options("perturbation"):
        return name
    option = group_option("perturbation", name)
    changed = [
        f"{key}={'null' if perturbation[key] is None else perturbation[key]}"
        for key in option
        if key != "name" and perturbation.get(key) != option[key]
    ]
    return f"{name}[{','.join(changed)}]" if changed else name
