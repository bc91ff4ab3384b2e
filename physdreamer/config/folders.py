"""Run folders' configs and config group options: the config a run folder was started with,
an option of a group as ``group=name`` selects it, evaluation conditions and their names."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from physdreamer.config.schema import AgentConf, DynamicsConf, PerturbationConf, RobotConf

#: ``dynamics.checkpoint`` value: pretrain the frozen slot in the training run's own folder
PRETRAIN = "pretrain"
#: beside ``eval/eval_<condition>.npz``: the settings ``mode=eval`` evaluated it with
SETTINGS_SUFFIX = ".settings.yaml"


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


def set_values(node: Any) -> dict:
    """The leaves of a mapping that are not null (null: "the default"), nested as they were."""
    out = {}
    items = OmegaConf.to_container(node) if isinstance(node, DictConfig) else node
    for key, value in items.items():
        value = set_values(value) if isinstance(value, dict) else value
        if value is not None and value != {}:
            out[key] = value
    return out


def pretrained_dynamics(cfg: DictConfig) -> DictConfig:
    """The learned slot a training run pretrains for its frozen slot (or a transfer comparison
    for the target robot): ``conf/dynamics/learned.yaml`` with the values ``dynamics.pretrain``
    sets (not null) over it."""
    overrides = set_values(cfg.dynamics.get("pretrain") or {})
    return OmegaConf.merge(group_option("dynamics", "learned"), overrides)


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


#: the configs (launch.py's ``config_path``), inside the package: in a clone
#: ``physdreamer/conf`` links ``conf/``
CONF_DIR = Path(__file__).resolve().parents[1] / "conf"
_SCHEMAS = {
    "perturbation": PerturbationConf, "robot": RobotConf, "dynamics": DynamicsConf,
    "agent": AgentConf,
}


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


def target_config(cfg: DictConfig, source_cfg: DictConfig) -> DictConfig:
    """Robot A's agent in a transfer run of config ``cfg``: robot B's architecture (the same
    environment-model sizes, ``source_cfg``'s), A's robot, dynamics slot and conditions, and the
    transfer's own imagination starts (``agent.model.start_temperature``: which of B's replay
    states A's actor trains from is the transfer's choice, not B's)."""
    target = with_groups(
        source_cfg,
        robot=cfg.robot,
        dynamics=cfg.dynamics,
        perturbation=cfg.perturbation,
        eval=cfg.eval,
    )
    temperature = cfg.agent.model.get("start_temperature")
    OmegaConf.update(target, "agent.model.start_temperature", temperature, force_add=True)
    return target
