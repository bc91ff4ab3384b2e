"""``mode=transfer`` (paper §3 "Environment Transfer", docs/design.md §6): robot B's environment
model and replay, robot A's dynamics in imagination; reward (if it reads S_dyn), actor and value are
trained offline, the simulator is never touched; then robot A is evaluated in the simulator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from omegaconf import DictConfig
from torch import nn

from physdreamer.agent.learner import Learner
from physdreamer.config import learning_settings, run_folder_config, target_config
from physdreamer.results.curves import learning_curves
from physdreamer.results.plots import reward_boxplot, trajectories
from physdreamer.runs.build import build_agent, build_learner, checkpoint_meta, resolve_device
from physdreamer.runs.checkpoint import load_checkpoint, save_checkpoint
from physdreamer.runs.evaluate import run_evaluation
from physdreamer.runs.metrics import MetricsLogger
from physdreamer.runs.replay import reopen_replay, sample_slices
from physdreamer.runs.run import Run
from physdreamer.runs.runtime import GracefulStop, progress, seed_everything
from physdreamer.runs.train import EVAL_SEED, load_checked

ENVIRONMENT_MODEL = ("encoder", "env_rssm", "laser_decoder")


def copy_environment_model(source: nn.Module, target: nn.Module) -> bool:
    """Load robot B's environment model (encoder, environment RSSM, laser decoder, the
    distance head if any) from ``source`` into ``target``'s world model, and its reward head
    when that reads ``[S_env, x]`` (``reward_input="env_and_x"``: nothing robot-specific).
    Returns whether the reward head was copied (else the transfer retrains it)."""
    keep_reward = target.world_model.reward_input == "env_and_x"
    parts = ENVIRONMENT_MODEL + (("reward_head",) if keep_reward else ())
    if target.world_model.distance_head is not None:
        parts += ("distance_head",)
    for name in parts:
        getattr(target.world_model, name).load_state_dict(
            getattr(source.world_model, name).state_dict()
        )
    return keep_reward


def load_source(cfg: DictConfig) -> tuple[DictConfig, nn.Module, Run]:
    """Robot B's finished run: its config, its agent (weights loaded) and its folder."""
    source = Run(cfg.transfer.source_run)
    source_cfg = run_folder_config(source.root)
    if source_cfg.agent.name != "physdreamer":
        raise ValueError(
            f"transfer needs a PhysDreamer source run, {source.root} "
            f"is agent={source_cfg.agent.name}"
        )
    if source_cfg.robot.name != cfg.transfer.source_robot:
        raise ValueError(
            f"transfer={cfg.transfer.name} expects a {cfg.transfer.source_robot} source run, "
            f"{source.root} is robot={source_cfg.robot.name}"
        )
    repeat, source_repeat = (
        c.agent.model.get("action_repeat", 1) for c in (cfg, source_cfg)
    )
    if repeat != source_repeat:
        raise ValueError(
            f"source run {source.root} steps {source_repeat} env steps at a time "
            f"(agent.model.action_repeat), this agent {repeat}: its replay and this imagination "
            "must share the step"
        )
    if not (source.replay / "storage" / "storage_metadata.json").exists():
        raise FileNotFoundError(f"source run {source.root} has no replay in {source.replay}")
    agent = build_agent(source_cfg)
    load_checkpoint(source.checkpoint, modules={"agent": agent}, restore_rng=False)
    return source_cfg, agent, source


def transfer(cfg: DictConfig, run_dir: str | Path) -> dict[str, float]:
    """Train robot A's behaviour offline in robot B's environment model; evaluate on A.

    A checkpoint every ``train.checkpoint_every_updates`` updates (and at a SIGTERM/SIGINT) lets
    a stopped transfer continue in its folder (``resume=<folder>``, or the same command): the
    updates, the metrics and the RNG go on as if it had not stopped."""
    run = Run(run_dir)
    seed_everything(cfg.seed)
    source_cfg, source_agent, source = load_source(cfg)
    if cfg.robot.n_beams != source_cfg.robot.n_beams:
        raise ValueError(
            f"robot.n_beams={cfg.robot.n_beams} but the source run's laser has "
            f"{source_cfg.robot.n_beams} beams: the robots must share the sensor"
        )
    target_cfg = target_config(cfg, source_cfg)
    agent = build_agent(target_cfg).to(resolve_device(cfg.device))
    keep_reward = copy_environment_model(source_agent, agent)
    learner = build_learner(target_cfg, agent, train_env_model=False, train_reward=not keep_reward)
    meta = checkpoint_meta(target_cfg) | {"transfer": cfg.transfer.name}
    rows: int | None = 0
    if run.checkpoint.exists():
        rows = continue_transfer(run, target_cfg, agent, learner, meta, cfg.transfer.updates)
    t = source_cfg.train
    replay = reopen_replay(source.replay, t.replay_capacity, t.seq_len, t.batch_size)
    logger = MetricsLogger(run.root, cfg, keep_rows=rows)
    meta |= {"settings": learning_settings(target_cfg)}

    def checkpoint() -> None:
        save_checkpoint(
            run.checkpoint,
            modules={"agent": agent},
            optimizers={"learner": learner},
            counters={"updates": learner.num_updates, "metrics_rows": logger.rows},
            meta=meta,
        )

    log_every = max(1, cfg.transfer.updates // 50)
    every = cfg.train.checkpoint_every_updates
    bar = progress(cfg.transfer.updates, "transfer (offline)", cfg.progress)
    bar.update(learner.num_updates)
    with GracefulStop() as stop:
        while learner.num_updates < cfg.transfer.updates and not stop.requested:
            metrics = learner.update(sample_slices(replay))
            bar.update(1)
            if learner.num_updates % log_every == 0:
                logger.log({f"train/{k}": v for k, v in metrics.items()}, 0, learner.num_updates)
            if learner.num_updates % every == 0:
                checkpoint()
    bar.close()
    checkpoint()
    stop.exit_if_requested(
        f"{learner.num_updates} of {cfg.transfer.updates} updates (saved); continue with "
        f"resume={run.root}"
    )
    stats = run_evaluation(target_cfg, agent, run, "transfer", cfg.seed + EVAL_SEED)
    logger.log(stats, 0, learner.num_updates)
    logger.close()
    transfer_figures(cfg, run)
    return stats


def continue_transfer(
    run: Run, cfg: DictConfig, agent: nn.Module, learner: Learner, meta: dict, updates: int
) -> int | None:
    """Load ``run``'s checkpoint of a stopped transfer into ``agent`` and ``learner``
    (:func:`load_checked`: ``cfg``'s learning settings, ``meta``), refusing one past
    ``updates``; returns the metrics rows it had logged (None from a transfer that did not
    record them: keep them all)."""
    counters = load_checked(run.checkpoint, cfg, agent, learner, meta)
    if counters["updates"] > updates:
        raise ValueError(
            f"checkpoint {run.checkpoint} is at {counters['updates']} updates, more than "
            f"transfer.updates={updates}: transfer into a new folder"
        )
    print(f"[physdreamer] resumed the transfer in {run.root} at {counters['updates']} updates")
    return counters.get("metrics_rows")


def transfer_figures(cfg: DictConfig, run: Run) -> None:
    """Fig. 5: box plot against an online run of robot A (if named) and hairpin trajectories."""
    import envs

    if run.metrics.exists():
        learning_curves(run.metrics, run.plots / "learning_curves.png")
    conditions = {"offline transfer (ours)": dict(np.load(run.evals / "transfer.npz"))}
    if cfg.transfer.online_run:
        online = Run(cfg.transfer.online_run)
        latest = sorted(online.evals.glob("step_*.npz"))
        if not latest:
            raise FileNotFoundError(f"online run {online.root} has no evaluation in {online.evals}")
        conditions["online"] = dict(np.load(latest[-1]))
    reward_boxplot(conditions, run.plots / "transfer_boxplot.png", warmup=cfg.eval.warmup)
    lake = envs.evaluation_lake()
    poses = {label: arrays["pose"] for label, arrays in conditions.items()}
    trajectories(poses, lake.shore, lake.follow_line, run.plots / "transfer_trajectories.png")
