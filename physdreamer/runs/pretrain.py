"""``mode=pretrain_dynamics``: collect a robot's data with any policy (scripted or random) and
learn its dynamics RSSM alone; writes ``dynamics.pt`` for ``dynamics=frozen``. With
``dynamics=frozen dynamics.checkpoint=pretrain`` a training run does this first, in its own
``dynamics/`` folder (:func:`with_pretrained_dynamics`)."""

from __future__ import annotations

import shutil
import time
from functools import partial
from pathlib import Path

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torch import nn
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from torchrl.collectors import Collector

from physdreamer.agent.dynamics.learned import LearnedDynamics, save_dynamics
from physdreamer.agent.dynamics.prediction import predict_open_loop
from physdreamer.agent.learner import pretrain_dynamics
from physdreamer.agent.losses import KLOptions
from physdreamer.config import (
    pretrained_checkpoint,
    pretrained_dynamics,
    pretrains_dynamics,
    save_config,
    with_groups,
)
from physdreamer.results.curves import learning_curves
from physdreamer.results.plots import proprio_prediction
from physdreamer.runs.collection import agent_steps
from physdreamer.runs.environment import make_env, scripted_policy
from physdreamer.runs.metrics import MetricsLogger
from physdreamer.runs.replay import make_replay, sample_slices, save_replay
from physdreamer.runs.runtime import progress, seed_everything

#: data-collection policies of ``pretrain.policy``: (robot, seed, action noise, hold) -> policy;
#: each chooses its action every ``hold`` env steps (the agent's action repeat) and holds it
POLICIES = {
    "scripted": lambda robot, seed, noise, hold: scripted_policy(
        robot, seed=seed, action_noise=noise, hold=hold
    ),
    "mixed": lambda robot, seed, noise, hold: scripted_policy(
        robot, random_segments=0.5, seed=seed, action_noise=noise, hold=hold
    ),
    "noisy": lambda robot, seed, noise, hold: scripted_policy(
        robot, action_noise=0.3, seed=seed, hold=hold
    ),
    # a uniform random action at every decision
    "random": lambda robot, seed, noise, hold: scripted_policy(
        robot, random_segments=1.0, segment=hold, seed=seed, hold=hold
    ),
    # task-agnostic excitation: every 25-step segment a held uniform random action
    "held": lambda robot, seed, noise, hold: scripted_policy(
        robot, random_segments=1.0, seed=seed, hold=hold
    ),
}


def collect(cfg: DictConfig, folder: Path, steps: int, batch_size: int, seq_len: int):
    """A replay of ``steps`` env steps of the ``pretrain.policy`` (:data:`POLICIES`) on
    ``cfg.robot``, on random lakes drawn from ``cfg.seed``, stored at the agent's rate
    (:func:`~physdreamer.runs.collection.agent_steps`)."""
    replay = make_replay(folder, max(steps, seq_len), seq_len, batch_size)
    repeat = cfg.agent.model.action_repeat
    policy = POLICIES[str(cfg.pretrain.policy)](
        cfg.robot, cfg.seed, cfg.pretrain.action_noise, repeat
    )
    env_fn = partial(make_env, cfg.robot, cfg.perturbation, seed=cfg.seed)
    collector = Collector(env_fn, policy, frames_per_batch=500, total_frames=steps)
    bar = progress(steps, f"collect ({cfg.pretrain.policy})", cfg.progress)
    for batch in collector:
        replay.extend(agent_steps(batch, repeat).reshape(-1))
        bar.update(batch.numel())
    collector.shutdown()
    bar.close()
    save_replay(replay)
    return replay


def dynamics_kl(agent: DictConfig) -> KLOptions:
    """The dynamics KL of the agent config (free nats, mode, balance), as online training
    forms it."""
    return KLOptions(
        agent.get("free_nats_dyn", 1.5),
        agent.get("kl_free_mode", "batch_mean"),
        agent.get("kl_balance", None),
    )


def weight_average(model: nn.Module, decay: float) -> AveragedModel | None:
    """An exponential moving average of ``model``'s weights with ``decay`` (None for 0)."""
    return AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(decay)) if decay else None


def pretrain(cfg: DictConfig, run_dir: str | Path) -> Path:
    """Collect, fit the learned dynamics, save ``run_dir/dynamics.pt`` and a Fig. 2 plot. With
    another slot selected (the default's analytic one) it fits the learned model a frozen slot
    pretrains (:func:`~physdreamer.config.pretrained_dynamics`), recorded as the folder's
    config."""
    run_dir, started = Path(run_dir), time.monotonic()
    if cfg.dynamics.name != "learned":
        cfg = with_groups(cfg, dynamics=pretrained_dynamics(cfg))
        save_config(cfg, run_dir)
    seed_everything(cfg.seed)
    p = cfg.pretrain
    replay = collect(cfg, run_dir / "replay", p.env_steps, p.batch_size, p.seq_len)
    dynamics: LearnedDynamics = instantiate(cfg.dynamics.model)
    average = weight_average(dynamics, p.weight_average)
    history = pretrain_dynamics(
        dynamics,
        lambda: sample_slices(replay),
        steps=p.updates,
        lr=cfg.dynamics.lr,
        grad_clip=cfg.learner.grad_clip,
        progress=cfg.progress is not False,
        kl=dynamics_kl(cfg.agent.model),
        overshoot=cfg.dynamics.overshoot,
        on_update=None if average is None else lambda _: average.update_parameters(dynamics),
    )
    if average is not None:
        dynamics.load_state_dict(average.module.state_dict())
    logger = MetricsLogger(run_dir, cfg)
    wall = {"time/wall_s": int(time.monotonic() - started)}  # what a frozen slot's run adds
    for i, metrics in enumerate(history, start=1):
        row = {f"train/{k}": v for k, v in metrics.items()}
        logger.log(row | wall if i == len(history) else row, p.env_steps, i)
    logger.close()
    path = run_dir / "dynamics.pt"
    save_dynamics(dynamics, path, cfg.robot.name, cfg.agent.model.action_repeat)
    batch = sample_slices(replay)
    observed = min(5, p.seq_len // 2)
    with torch.no_grad():
        predicted, truth = predict_open_loop(dynamics, batch, observed, p.seq_len - observed)
    error = (predicted - truth).abs().mean().item()
    if logger.enabled:
        learning_curves(logger.path, run_dir / "plots" / "learning_curves.png")
    proprio_prediction(
        batch["proprio"][0, :observed].numpy(),
        predicted[0].numpy(),
        truth[0].numpy(),
        run_dir / "plots" / "proprio_prediction.png",
    )
    print(f"[physdreamer] wrote {path} (open-loop x error {error:.3f}, {p.updates} updates)")
    return path


def pretrain_once(cfg: DictConfig, folder: Path) -> Path:
    """``folder/dynamics.pt`` of ``cfg.robot``: ``mode=pretrain_dynamics`` with the learned slot
    of :func:`pretrained_dynamics` in ``folder``, skipped when the file is there (a killed
    pretraining starts again)."""
    path = folder / "dynamics.pt"
    if path.is_file():
        print(f"[physdreamer] {path}: pretrained, skipped", flush=True)
        return path
    if folder.exists():
        shutil.rmtree(folder)  # a killed pretraining: its replay cannot be extended
    learned = with_groups(cfg, mode="pretrain_dynamics", dynamics=pretrained_dynamics(cfg))
    save_config(learned, folder)
    print(f"[physdreamer] {folder}: pretraining the {cfg.robot.name}'s dynamics", flush=True)
    return pretrain(learned, folder)


def with_pretrained_dynamics(cfg: DictConfig, run_dir: str | Path) -> DictConfig:
    """``cfg`` with its frozen slot pretrained first (:func:`pretrain_once`) in the run's folder
    when :func:`pretrains_dynamics` (the paper's protocol as one command); any other ``cfg`` as
    it is. The run folder's config keeps ``pretrain``: :func:`run_folder_config` resolves it."""
    if not pretrains_dynamics(cfg):
        return cfg
    path = pretrain_once(cfg, pretrained_checkpoint(run_dir).parent)
    return with_groups(cfg, dynamics=OmegaConf.merge(cfg.dynamics, {"checkpoint": str(path)}))
