"""From config to objects: the agent (with its dynamics slot), the learner, the device.
The config chooses the classes (``_target_``); this module only adds the shapes."""

from __future__ import annotations

from pathlib import Path

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig
from torch import nn

from physdreamer.agent.learner import Learner
from physdreamer.runs.checkpoint import load_checkpoint

ACTION_DIM = 2


def resolve_device(name: str) -> torch.device:
    """``auto`` → CUDA when present, else CPU; ``cuda`` without a GPU is an error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device={name} but no CUDA device is available (use device=cpu)")
    return torch.device(name)


def build_dynamics(cfg: DictConfig) -> nn.Module | None:
    """The dynamics slot chosen by ``dynamics=learned|frozen|analytic`` (None for baselines)."""
    return instantiate(cfg.dynamics.model) if cfg.agent.uses_dynamics else None


def build_agent(cfg: DictConfig, dynamics: nn.Module | None = None) -> nn.Module:
    """The agent of ``agent=...`` around ``dynamics`` (built from the config if not given)."""
    kwargs = {"n_beams": cfg.robot.n_beams, "action_dim": ACTION_DIM}
    if cfg.agent.uses_dynamics:
        kwargs["dynamics"] = dynamics if dynamics is not None else build_dynamics(cfg)
        kwargs["target_speed"] = cfg.robot.target_speed
        kwargs["velocity_reward"] = str(cfg.velocity_reward)
    return instantiate(cfg.agent.model, **kwargs)


def build_learner(cfg: DictConfig, agent: nn.Module, **overrides) -> Learner:
    """Optimizers and schedule of ``learner`` and ``dynamics`` (its slower schedule)."""
    kwargs = dict(
        model_lr=cfg.learner.model_lr,
        actor_lr=cfg.learner.actor_lr,
        value_lr=cfg.learner.value_lr,
        grad_clip=cfg.learner.grad_clip,
        precision=cfg.learner.precision,
        dynamics_lr=cfg.dynamics.lr,
        dynamics_train_every=cfg.dynamics.train_every,
        dynamics_train_steps=cfg.dynamics.train_steps,
        dynamics_overshoot=cfg.dynamics.overshoot,
    )
    return Learner(agent, **(kwargs | overrides))


def checkpoint_meta(cfg: DictConfig) -> dict:
    """What a checkpoint must agree on with the run that loads it."""
    return {
        "agent": cfg.agent.name,
        "robot": cfg.robot.name,
        "dynamics": cfg.dynamics.name if cfg.agent.uses_dynamics else None,
        "n_beams": cfg.robot.n_beams,
    }


def trained_agent(run_cfg: DictConfig, checkpoint: str | Path) -> nn.Module:
    """The agent of a run folder's config with its checkpoint's weights (no optimizer, no RNG)."""
    checkpoint = Path(checkpoint)
    if not checkpoint.is_file():
        raise FileNotFoundError(f"{checkpoint.parent} has no checkpoint.pt: nothing to evaluate")
    agent = build_agent(run_cfg)
    load_checkpoint(
        checkpoint,
        modules={"agent": agent},
        expected_meta=checkpoint_meta(run_cfg),
        restore_rng=False,
    )
    return agent
