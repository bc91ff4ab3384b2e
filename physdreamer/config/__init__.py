"""The Hydra config: the typed schemas (``schema``), the whole-config checks (``validation``),
resuming a run folder and the learning settings a checkpoint records (``resume``), and run
folders' configs, group options and evaluation conditions (``folders``).

Nothing is registered at import: :func:`register` puts the schema in Hydra's ConfigStore and
the ``resume_or`` resolver in OmegaConf's, before a config is composed (``launch.py``, the
tests' ``conftest.py``)."""

from __future__ import annotations

from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from physdreamer.config.folders import (
    CONF_DIR,
    PRETRAIN,
    SETTINGS_SUFFIX,
    condition,
    condition_name,
    group_option,
    group_options,
    pretrained_checkpoint,
    pretrained_dynamics,
    pretrains_dynamics,
    run_folder_config,
    save_config,
    target_config,
    with_groups,
)
from physdreamer.config.resume import (
    RESUMABLE_CHANGES,
    check_resume,
    learning_settings,
    resume_or,
    settings_differences,
)
from physdreamer.config.schema import (
    EPISODE_STEPS,
    HELD_SEGMENT,
    CollectorConf,
    Config,
    LearnerConf,
    Mode,
    PerturbationConf,
    ReportConf,
    RobotConf,
    TrainConf,
    TransferConf,
)
from physdreamer.config.validation import accepted_kwargs, check_target_kwargs, validate

__all__ = [
    "CONF_DIR", "EPISODE_STEPS", "HELD_SEGMENT", "PRETRAIN", "RESUMABLE_CHANGES",
    "SETTINGS_SUFFIX", "CollectorConf", "Config", "LearnerConf", "Mode", "PerturbationConf",
    "ReportConf", "RobotConf", "TrainConf", "TransferConf", "accepted_kwargs", "check_resume",
    "check_target_kwargs", "condition", "condition_name", "group_option", "group_options",
    "learning_settings", "pretrained_checkpoint", "pretrained_dynamics", "pretrains_dynamics",
    "register", "resume_or", "run_folder_config", "save_config", "settings_differences",
    "target_config", "validate", "with_groups",
]


def register() -> None:
    """Put the schema (``physdreamer_schema``, first in ``conf/config.yaml``'s defaults) in
    Hydra's ConfigStore and the ``resume_or`` resolver of ``hydra.run.dir`` in OmegaConf's;
    idempotent."""
    OmegaConf.register_new_resolver("resume_or", resume_or, replace=True)
    ConfigStore.instance().store(name="physdreamer_schema", node=Config)
