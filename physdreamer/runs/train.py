"""Online training (paper Alg. 1): prefill → collect → update world model → [dynamics on its
schedule] → imagine → update actor and value → evaluate → checkpoint. Resumable."""

from __future__ import annotations

import errno
import shutil
import time
from functools import partial
from pathlib import Path

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from torchrl.collectors import Collector

from physdreamer.agent.policy import RECURRENT
from physdreamer.config import EPISODE_STEPS, learning_settings, settings_differences
from physdreamer.results.plots import learning_curves, proprio_prediction
from physdreamer.runs.build import build_agent, build_learner, checkpoint_meta, resolve_device
from physdreamer.runs.checkpoint import load_checkpoint, read_checkpoint, save_checkpoint
from physdreamer.runs.environment import make_env, scripted_policy
from physdreamer.runs.evaluate import evaluate
from physdreamer.runs.metrics import MetricsLogger
from physdreamer.runs.replay import make_replay, reopen_replay, sample_slices, save_replay
from physdreamer.runs.runtime import GracefulStop, progress, seed_everything, torch_threads

RECURRENT_KEYS = (RECURRENT, ("next", RECURRENT))  # the policy's filter state: not data


class Run:
    """The run folder: checkpoint, replay, metrics, eval trajectories, plots."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.checkpoint = self.root / "checkpoint.pt"
        self.replay = self.root / "replay"
        self.metrics = self.root / "metrics.csv"
        self.evals = self.root / "eval"
        self.plots = self.root / "plots"


def evaluation_env(cfg: DictConfig, agent, seed: int, **overrides):
    """The evaluation condition: eval lake, no spawn offset, this run's perturbation;
    ``overrides``: further env kwargs (e.g. ``spawn_before_turn``)."""
    return make_env(
        cfg.robot,
        cfg.perturbation,
        lake=cfg.eval.lake,
        seed=seed,
        transforms=(agent.primer(),),
        **({"spawn_lateral": 0.0} | overrides),
    )


def run_evaluation(
    cfg: DictConfig, agent, run: Run, tag: str, seed: int, **overrides
) -> dict[str, float]:
    """``cfg.eval``'s protocol on :func:`evaluation_env`, saved as ``eval/<tag>.npz``."""
    env = evaluation_env(cfg, agent, seed, **overrides)
    with torch_threads(1):
        stats = evaluate(
            env,
            agent.policy(explore=False),
            episodes=cfg.eval.episodes,
            max_steps=cfg.eval.max_steps,
            warmup=cfg.eval.warmup,
            save_to=run.evals / f"{tag}.npz",
        )
    env.close()
    return {f"eval/{k}": v for k, v in stats.items()}


def final_plots(cfg: DictConfig, agent, replay, run: Run) -> None:
    if run.metrics.exists():
        learning_curves(run.metrics, run.plots / "learning_curves.png")
    if agent.dynamics is not None and cfg.train.seq_len >= 10:
        observed = min(5, cfg.train.seq_len // 2)
        batch = sample_slices(replay)
        with torch.no_grad():
            predicted, truth = agent.predict_proprio(
                batch, observed=observed, horizon=cfg.train.seq_len - observed
            )
        proprio_prediction(
            batch["proprio"][0, :observed].numpy(),
            predicted[0].numpy(),
            truth[0].numpy(),
            run.plots / "proprio_prediction.png",
        )


def make_collector(cfg: DictConfig, agent, counters: dict) -> Collector:
    """TorchRL collector of the next episode (per env), from where ``counters`` stand: random
    during the prefill, then the agent's exploring policy. One collector per episode, its env
    seeded with ``seed + episodes``, so an episode is the same whether or not the run was
    resumed before it. With ``train.prefill_hold > 1`` the prefill's uniform random actions are
    each held that many steps (so the robot moves, not only jitters); ``train.prefill_policy=
    mixed`` (a diagnostic: demonstrations) prefills with the scripted controller, half of its
    segments a held random action, as ``pretrain.policy=mixed`` does."""
    env_fn = partial(
        make_env,
        cfg.robot,
        cfg.perturbation,
        seed=cfg.seed + counters["episodes"],
        num_envs=cfg.collector.num_envs,
        transforms=(agent.primer(),),
    )
    backend = cfg.collector.backend.value
    frames = EPISODE_STEPS * cfg.collector.num_envs
    random = cfg.train.prefill_episodes * EPISODE_STEPS > counters["env_steps"]
    mixed = random and cfg.train.prefill_policy == "mixed"
    held = random and (cfg.train.prefill_hold > 1 or mixed)
    policy = agent.policy(explore=True)
    if held:  # the controller with every (mixed: every other) segment a held random action
        hold = {"segment": cfg.train.prefill_hold} if cfg.train.prefill_hold > 1 else {}
        policy = scripted_policy(
            cfg.robot, random_segments=0.5 if mixed else 1.0,
            seed=cfg.seed + counters["episodes"], **hold,
        )
    return Collector(
        env_fn,
        policy,
        frames_per_batch=frames,
        total_frames=frames,
        init_random_frames=frames if random and not held else 0,
        backend=backend,
        **({"num_collectors": cfg.collector.num_collectors} if backend != "direct" else {}),
    )


def check_free_space(run: Run, reserve_mb: int) -> None:
    """Refuse to write (replay memmaps grow into a full disk as a SIGBUS, with no message) when
    less than ``reserve_mb`` MB are free where ``run`` lives; the last checkpoint is intact."""
    free = shutil.disk_usage(run.root).free
    if free < reserve_mb * 2**20:
        raise OSError(
            errno.ENOSPC,
            f"only {free / 2**20:.0f} MB free on the disk of {run.root}, less than "
            f"train.disk_reserve_mb={reserve_mb}: stopped before writing the next episode; the "
            f"last checkpoint is intact. Free some space, then continue with resume={run.root}",
        )


def discard_orphan_replay(run: Run, fresh: bool) -> None:
    """A replay with data but no checkpoint (deleted, or the run died before its first one)
    cannot be resumed: refuse, keeping it, unless ``fresh`` (``resume_fresh=true``) says to
    delete it (the metrics restart too: there are no checkpointed rows to keep)."""
    if not fresh:
        raise FileNotFoundError(
            f"{run.root} has a replay but no checkpoint.pt (deleted, or the run died before its "
            f"first checkpoint), so it cannot be resumed; the replay was left untouched. Restore "
            f"checkpoint.pt, or rerun with resume_fresh=true to discard {run.replay} and the "
            f"metrics and train afresh in this folder, or start a new run folder"
        )
    print(f"[physdreamer] resume_fresh: discarding {run.replay} and the metrics, training afresh")
    shutil.rmtree(run.replay)


def collection_metrics(batch: TensorDictBase) -> dict[str, float]:
    """The collected steps' mean rewards (``collect/*``): how the exploring policy (or the
    prefill) does in training, beside the evaluations."""
    return {
        f"collect/{key}": batch["next", key].mean().item()
        for key in ("reward_distance", "reward_velocity")
    }


def check_settings(meta: dict, cfg: DictConfig, path: Path) -> None:
    """Refuse to continue a checkpoint (its ``meta``) under other learning settings than it was
    trained with (a preset changed since a figure's member was trained, say): ValueError naming
    each key with both values. A checkpoint from before settings were recorded passes, with a
    warning."""
    if "settings" not in meta:
        print(f"[physdreamer] warning: {path} records no settings; continuing it unchecked")
        return
    differences = settings_differences(meta["settings"], cfg)
    if differences:
        details = ", ".join(f"{k}={v!r} (checkpoint: {c!r})" for k, (v, c) in differences.items())
        raise ValueError(
            f"checkpoint {path} was trained with other settings: {details}. Continue it with "
            f"its own (resume=<its folder>), or train these in a new folder"
        )


def training_finished(cfg: DictConfig, run_dir: str | Path) -> bool:
    """Whether ``run_dir`` holds this config's finished training: a checkpoint of the same agent,
    robot, slot and learning settings at ``train.env_steps`` or more, with no update or
    evaluation owed (resuming it would only redraw the plots). Reads the checkpoint alone;
    builds nothing."""
    path = Run(run_dir).checkpoint
    if not path.is_file():
        return False
    try:
        payload = read_checkpoint(path)
    except ValueError:  # damaged: let train() refuse it, naming the way out
        return False
    counters, meta = payload["counters"], payload["meta"]
    return (
        all(meta.get(key) == value for key, value in checkpoint_meta(cfg).items())
        and not settings_differences(meta.get("settings", {}), cfg)
        and counters["env_steps"] >= cfg.train.env_steps
        and counters.get("updates_owed", 0) == 0
        and counters.get("eval_owed", 0) == 0
    )


def train(cfg: DictConfig, run_dir: str | Path) -> dict[str, float]:
    """Train ``cfg.agent`` online on ``cfg.robot`` under ``cfg.perturbation``; returns the last
    evaluation. Continues from ``run_dir/checkpoint.pt`` when there is one; a replay without
    one is refused unless ``cfg.resume_fresh`` (:func:`discard_orphan_replay`)."""
    run = Run(run_dir)
    seed_everything(cfg.seed)
    device = resolve_device(cfg.device)
    agent = build_agent(cfg).to(device)
    learner = build_learner(cfg, agent)
    meta = checkpoint_meta(cfg)
    counters = {
        "env_steps": 0, "episodes": 0, "metrics_rows": 0, "wall_s": 0,
        "updates_owed": 0, "eval_owed": 0,
    }
    t = cfg.train
    if run.checkpoint.exists():
        # before loading, so that a changed size is named as the setting, not as a shape
        check_settings(read_checkpoint(run.checkpoint)["meta"], cfg, run.checkpoint)
        counters |= load_checkpoint(
            run.checkpoint,
            modules={"agent": agent},
            optimizers={"learner": learner},
            expected_meta=meta,
        )["counters"]
        replay = reopen_replay(
            run.replay, t.replay_capacity, t.seq_len, t.batch_size,
            writes=counters.get("replay_writes"),  # None in older checkpoints: unchecked
        )
        print(
            f"[physdreamer] resumed {run.root} at {counters['env_steps']} env steps, "
            f"{learner.num_updates} updates, {len(replay)} replay steps"
        )
    else:
        if run.replay.is_dir() and any(run.replay.iterdir()):
            discard_orphan_replay(run, cfg.resume_fresh)
        replay = make_replay(run.replay, t.replay_capacity, t.seq_len, t.batch_size)
    logger = MetricsLogger(run.root, cfg, keep_rows=counters["metrics_rows"])
    started, wall_before = time.monotonic(), counters.get("wall_s", 0)

    def wall() -> dict[str, float]:
        """Training wall time so far, resumes included (``time/wall_s``)."""
        counters["wall_s"] = int(wall_before + time.monotonic() - started)
        return {"time/wall_s": counters["wall_s"]}

    def checkpoint() -> None:
        if not len(replay):  # stopped before the first steps were stored: nothing to resume
            return
        wall()
        save_replay(replay)
        counters["replay_writes"] = replay.write_count
        counters["metrics_rows"] = logger.rows
        save_checkpoint(
            run.checkpoint,
            modules={"agent": agent},
            optimizers={"learner": learner},
            counters=counters,
            meta=meta | {"settings": learning_settings(cfg)},
        )

    stop = GracefulStop().install()  # SIGTERM/SIGINT from here on: checkpoint, then exit
    torch.set_num_threads(1)  # acting and evaluation; updates run with cfg.threads
    if counters["env_steps"] == 0:
        logger.log(run_evaluation(cfg, agent, run, "step_000000", cfg.seed + 10_000), 0, 0)
    bar = progress(t.env_steps, "train", cfg.progress, initial=counters["env_steps"])
    last_eval: dict[str, float] = {}

    def owed_work() -> None:
        """The updates and the evaluation that the collected steps call for (checkpointed as
        ``updates_owed``/``eval_owed``, so a resume finishes what a kill interrupted)."""
        nonlocal last_eval
        with torch_threads(cfg.threads):
            while counters["updates_owed"] > 0 and not stop.requested:
                metrics = learner.update(
                    sample_slices(replay).to(device),
                    dynamics_batches=lambda: sample_slices(replay).to(device),
                )
                counters["updates_owed"] -= 1
                if learner.num_updates % t.checkpoint_every_updates == 0:
                    train_metrics = {f"train/{k}": v for k, v in metrics.items()}
                    logger.log(train_metrics, counters["env_steps"], learner.num_updates)
                    checkpoint()
        if stop.requested or not counters["eval_owed"]:
            return
        tag = f"step_{counters['env_steps']:06d}"
        last_eval = run_evaluation(cfg, agent, run, tag, cfg.seed + 10_000)
        logger.log(last_eval | wall(), counters["env_steps"], learner.num_updates)
        counters["eval_owed"] = 0
        bar.write(
            f"[physdreamer] {counters['env_steps']} env steps, {learner.num_updates} updates: "
            f"eval r_distance {last_eval['eval/reward_distance_mean']:.3f}, "
            f"r_velocity {last_eval['eval/reward_velocity_mean']:.3f}"
        )

    owed_work()  # what a killed run had collected for but not done
    prefill = t.prefill_episodes * EPISODE_STEPS
    collector: Collector | None = None

    def collected():
        """Batches until ``train.env_steps``, one collector per episode."""
        nonlocal collector
        while counters["env_steps"] < t.env_steps and not stop.requested:
            collector = make_collector(cfg, agent, counters)
            yield from collector
            collector.shutdown()
            collector = None

    for batch in collected():
        check_free_space(run, t.disk_reserve_mb)
        replay.extend(batch.exclude(*RECURRENT_KEYS).reshape(-1).cpu())
        counters["env_steps"] += batch.numel()
        counters["episodes"] += int(batch["next", "done"].sum())
        logger.log(collection_metrics(batch), counters["env_steps"], learner.num_updates)
        bar.update(batch.numel())
        if counters["env_steps"] >= prefill:
            counters["updates_owed"] += round(t.updates_per_episode * batch.numel() / EPISODE_STEPS)
        due = counters["episodes"] % t.eval_every_episodes == 0
        counters["eval_owed"] = int(due or counters["env_steps"] >= t.env_steps)
        checkpoint()  # the new steps, with the work they call for
        owed_work()
        if stop.requested:
            break
        collector.update_policy_weights_()
        bar.set_postfix(
            updates=learner.num_updates,
            r_dist=last_eval.get("eval/reward_distance_mean", float("nan")),
            r_vel=last_eval.get("eval/reward_velocity_mean", float("nan")),
        )
        checkpoint()
    checkpoint()
    stop.restore()
    if collector is not None:
        collector.shutdown()
    bar.close()
    logger.close()
    stop.exit_if_requested(
        f"{counters['env_steps']} env steps, {learner.num_updates} updates "
        f"({counters['updates_owed']} owed); continue with resume={run.root}"
    )
    if t.plots:
        final_plots(cfg, agent, replay, run)
    return last_eval
