"""Online training, the paper's Algorithm 1: prefill, then per episode collect → update (world
model, [the dynamics on its schedule], imagine, actor and value) → evaluate → checkpoint.

:func:`train` reads as those steps; :class:`Training` keeps the bookkeeping behind them (the
counters, replay, metrics and checkpoint of the run folder), so that a run killed anywhere
continues from its last checkpoint with the updates and evaluation it owed."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from torchrl.collectors import Collector

from physdreamer.agent.learner import Learner
from physdreamer.config import EPISODE_STEPS, learning_settings, settings_differences
from physdreamer.results.curves import learning_curves
from physdreamer.results.plots import proprio_prediction
from physdreamer.runs.build import build_agent, build_learner, checkpoint_meta, resolve_device
from physdreamer.runs.checkpoint import load_checkpoint, read_checkpoint, save_checkpoint
from physdreamer.runs.collection import (
    RECURRENT_KEYS,
    agent_steps,
    collection_metrics,
    make_collector,
)
from physdreamer.runs.console import training_summary
from physdreamer.runs.diagnostics import Coverage, PhaseTimer
from physdreamer.runs.evaluate import run_evaluation
from physdreamer.runs.metrics import MetricsLogger, evaluation_figures
from physdreamer.runs.replay import (
    make_replay,
    mirror_slices,
    reopen_replay,
    sample_slices,
    save_replay,
)
from physdreamer.runs.run import Run, check_free_space, discard_orphan_replay
from physdreamer.runs.runtime import GracefulStop, progress, seed_everything, torch_threads

#: the lake seed offset of the evaluations during training
EVAL_SEED = 10_000
#: the work an update can owe, in the order it is done: the models' warm-up, then full updates
OWED = ("warmup_owed", "updates_owed")


def train(cfg: DictConfig, run_dir: str | Path) -> dict[str, float]:
    """Train ``cfg.agent`` online on ``cfg.robot`` under ``cfg.perturbation``; returns the last
    evaluation. Continues from ``run_dir/checkpoint.pt`` when there is one; a replay without
    one is refused unless ``cfg.resume_fresh`` (:func:`discard_orphan_replay`)."""
    run = Training(cfg, Run(run_dir))
    stop = GracefulStop().install()  # SIGTERM/SIGINT from here on: checkpoint, then exit
    torch.set_num_threads(1)  # acting and evaluation; updates run with cfg.threads
    if run.counters["env_steps"] == 0:
        run.evaluate_untrained()
    bar = progress(
        cfg.train.env_steps, "train", cfg.progress, initial=run.counters["env_steps"],
        every_s=cfg.get("progress_every_s", 0.0),
    )
    run.update(stop)  # what a killed run had collected for but not done
    run.evaluate(stop, bar)
    for batch in run.collect(stop):  # one episode at a time: the prefill, then the policy
        run.store(batch)
        bar.update(batch.numel())
        run.checkpoint()  # the new steps, with the work they call for
        run.update(stop)
        run.evaluate(stop, bar)
        if stop.requested:
            break
        run.sync_policy()
        bar.set_postfix(**run.progress_postfix())
        run.checkpoint()
    run.checkpoint()
    stop.restore()
    if cfg.train.plots and not stop.requested:  # drawn before the logger closes: they go to it
        run.log_figures(final_plots(cfg, run.agent, run.replay, run.run))
    run.close()
    bar.close()
    stop.exit_if_requested(
        f"{run.counters['env_steps']} env steps, {run.learner.num_updates} updates "
        f"({run.counters['updates_owed']} owed); continue with resume={run.run.root}"
    )
    print(training_summary(run.run), flush=True)
    return run.last_eval


class Training:
    """A training run's state and bookkeeping: the agent and its learner, the counters
    (``env_steps``, ``episodes``, ``metrics_rows``, ``wall_s`` and the work owed:
    ``updates_owed``, ``eval_owed``), the replay and the metrics logger, built afresh or
    continued from the run folder's checkpoint (its learning settings checked first)."""

    def __init__(self, cfg: DictConfig, run: Run) -> None:
        self.cfg, self.run, t = cfg, run, cfg.train
        seed_everything(cfg.seed)
        self.device = resolve_device(cfg.device)
        self.agent = build_agent(cfg).to(self.device)
        self.learner = build_learner(cfg, self.agent)
        self.meta = checkpoint_meta(cfg)
        self.counters = {
            "env_steps": 0, "episodes": 0, "metrics_rows": 0, "wall_s": 0,
            "updates_owed": 0, "warmup_owed": 0, "eval_owed": 0, "eval_updates": 0,
        }
        if run.checkpoint.exists():
            self.counters |= load_checked(run.checkpoint, cfg, self.agent, self.learner, self.meta)
            self.replay = reopen_replay(
                run.replay, t.replay_capacity, t.seq_len, t.batch_size,
                writes=self.counters.get("replay_writes"),  # None in older checkpoints: unchecked
            )
            print(
                f"[physdreamer] resumed {run.root} at {self.counters['env_steps']} env steps, "
                f"{self.learner.num_updates} updates, {len(self.replay)} replay steps"
            )
        else:
            if run.replay.is_dir() and any(run.replay.iterdir()):
                discard_orphan_replay(run, cfg.resume_fresh)
            self.replay = make_replay(run.replay, t.replay_capacity, t.seq_len, t.batch_size)
        self.timer = PhaseTimer(self.counters)
        self.coverage = Coverage(self.counters, cfg.robot.target_speed)
        self.logger = MetricsLogger(run.root, cfg, keep_rows=self.counters["metrics_rows"])
        self.started, self.wall_before = time.monotonic(), self.counters.get("wall_s", 0)
        self.collector: Collector | None = None
        self.last_eval: dict[str, float] = {}

    # ------------------------------------------------------------------ the steps of Alg. 1

    def collect(self, stop: GracefulStop) -> Iterator[TensorDictBase]:
        """Batches until ``train.env_steps``, one collector (:func:`make_collector`) per
        episode: uniform random (or held, or demonstrations) during the prefill, then the
        agent's exploring policy."""
        while self.counters["env_steps"] < self.cfg.train.env_steps and not stop.requested:
            with self.timer("collect"):
                self.collector = make_collector(self.cfg, self.agent, self.counters)
                batches = iter(self.collector)
                batch = next(batches, None)
            while batch is not None:
                yield batch
                with self.timer("collect"):
                    batch = next(batches, None)
            self.collector.shutdown()
            self.collector = None

    def store(self, batch: TensorDictBase) -> None:
        """Put the collected ``batch`` into the replay and count the work it calls for: after
        the prefill ``train.model_warmup_updates`` of the models alone, then
        ``train.updates_per_episode`` updates per 500 steps, and an evaluation every
        ``train.eval_every_episodes`` episodes and at the end."""
        t = self.cfg.train
        check_free_space(self.run, t.disk_reserve_mb)
        steps = agent_steps(batch.exclude(*RECURRENT_KEYS), self.agent.action_repeat)
        self.replay.extend(steps.reshape(-1).cpu())
        prefill = t.prefill_episodes * EPISODE_STEPS
        if self.counters["env_steps"] < prefill <= self.counters["env_steps"] + batch.numel():
            self.counters["warmup_owed"] = t.model_warmup_updates
        self.counters["env_steps"] += batch.numel()
        self.counters["episodes"] += int(batch["next", "done"].sum())
        self.log(collection_metrics(batch) | self.coverage.update(batch))
        if self.counters["env_steps"] >= prefill:
            owed = round(t.updates_per_episode * batch.numel() / EPISODE_STEPS)
            self.counters["updates_owed"] += owed
        due = self.counters["episodes"] % t.eval_every_episodes == 0
        self.counters["eval_owed"] = int(due or self.counters["env_steps"] >= t.env_steps)

    def update(self, stop: GracefulStop) -> None:
        """The owed updates of the learner (world model, the dynamics on its schedule, the
        actor and value on imagined trajectories; the warm-up's without actor and value), each
        on a replayed batch; every ``train.checkpoint_every_updates`` the training metrics and a
        checkpoint."""
        with torch_threads(self.cfg.threads):
            while not stop.requested:
                owed = next((k for k in OWED if self.counters[k] > 0), None)
                if owed is None:
                    break
                with self.timer("sample"):
                    batch = self.batch()
                with self.timer("update"):
                    metrics = self.learner.update(
                        batch, dynamics_batches=self.batch, behaviour=owed == "updates_owed"
                    )
                self.counters[owed] -= 1
                if self.learner.num_updates % self.cfg.train.checkpoint_every_updates == 0:
                    self.log({f"train/{k}": v for k, v in metrics.items()})
                    self.checkpoint()

    def evaluate(self, stop: GracefulStop, bar) -> None:
        """The owed evaluation (``eval/step_<env steps>.npz``), logged with the wall time and
        its phases (``time/*``); none while no update has changed the policy since the last
        one (the prefill)."""
        if stop.requested or not self.counters["eval_owed"]:
            return
        self.counters["eval_owed"] = 0
        if self.learner.num_updates == self.counters["eval_updates"]:
            return
        tag = f"step_{self.counters['env_steps']:06d}"
        with self.timer("evaluate"):
            self.last_eval = run_evaluation(self.cfg, self.agent, self.run, tag, self.eval_seed)
        self.counters["eval_updates"] = self.learner.num_updates
        wall = self.wall()
        self.log(self.last_eval | wall | self.timer.metrics(wall["time/wall_s"]))
        if self.logger.logs_images:  # wandb / TensorBoard: the evaluation's figures
            self.log_figures(evaluation_figures(self.run.root, tag))
        bar.write(
            f"[physdreamer] {self.counters['env_steps']} env steps, "
            f"{self.learner.num_updates} updates: "
            f"eval r_distance {self.last_eval['eval/reward_distance_mean']:.3f}, "
            f"r_velocity {self.last_eval['eval/reward_velocity_mean']:.3f}"
        )

    def checkpoint(self) -> None:
        """Save the replay and ``checkpoint.pt`` (agent, optimizers, counters, learning
        settings); nothing before the first steps are stored (nothing to resume)."""
        if not len(self.replay):
            return
        with self.timer("checkpoint"):
            self.wall()
            save_replay(self.replay)
            self.counters["replay_writes"] = self.replay.write_count
            self.counters["metrics_rows"] = self.logger.rows
            save_checkpoint(
                self.run.checkpoint,
                modules={"agent": self.agent},
                optimizers={"learner": self.learner},
                counters=self.counters,
                meta=self.meta | {"settings": learning_settings(self.cfg)},
            )

    # ------------------------------------------------------------------ bookkeeping

    @property
    def eval_seed(self) -> int:
        return self.cfg.seed + EVAL_SEED

    def evaluate_untrained(self) -> None:
        """The untrained agent's evaluation, ``eval/step_000000.npz`` (row 0 of the curves),
        with the wall time it took."""
        evaluation = run_evaluation(self.cfg, self.agent, self.run, "step_000000", self.eval_seed)
        self.logger.log(evaluation | self.wall(), 0, 0)

    def batch(self) -> TensorDictBase:
        """A replayed batch of slices ``[B, T]`` on the learner's device, a
        ``train.mirror_share`` of them mirrored left-right (:func:`mirror_slices`)."""
        batch = sample_slices(self.replay)
        if self.cfg.train.mirror_share > 0:
            batch = mirror_slices(batch, self.cfg.robot.name, self.cfg.train.mirror_share)
        return batch.to(self.device)

    def log(self, metrics: dict[str, float]) -> None:
        self.logger.log(metrics, self.counters["env_steps"], self.learner.num_updates)

    def wall(self) -> dict[str, float]:
        """Training wall time so far, resumes included (``time/wall_s``)."""
        self.counters["wall_s"] = int(self.wall_before + time.monotonic() - self.started)
        return {"time/wall_s": self.counters["wall_s"]}

    def sync_policy(self) -> None:
        """The collector's policy takes the updated weights."""
        self.collector.update_policy_weights_()

    def progress_postfix(self) -> dict[str, float]:
        nan = float("nan")
        return {
            "updates": self.learner.num_updates,
            "r_dist": self.last_eval.get("eval/reward_distance_mean", nan),
            "r_vel": self.last_eval.get("eval/reward_velocity_mean", nan),
        }

    def log_figures(self, figures: dict[str, Path]) -> None:
        """PNG figures ``{name: path}`` to wandb / TensorBoard at the current env step."""
        self.logger.log_images(figures, self.counters["env_steps"])

    def close(self) -> None:
        if self.collector is not None:
            self.collector.shutdown()
        self.logger.close()


def load_checked(
    path: Path, cfg: DictConfig, agent: torch.nn.Module, learner: Learner, meta: dict
) -> dict[str, int]:
    """Continue ``path`` (a run's checkpoint) into ``agent`` and ``learner``: its learning
    settings checked against ``cfg`` first (so that a changed size is named as the setting,
    not as a shape), then its ``meta`` and shapes; returns its counters."""
    check_settings(read_checkpoint(path)["meta"], cfg, path)
    return load_checkpoint(
        path, modules={"agent": agent}, optimizers={"learner": learner}, expected_meta=meta
    )["counters"]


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


def final_plots(cfg: DictConfig, agent, replay, run: Run) -> dict[str, Path]:
    """``plots/learning_curves.png`` and, for a slot over slices of 10 steps or more,
    ``plots/proprio_prediction.png`` (Fig. 2 on a replayed slice); returns ``{name: path}``."""
    figures = {}
    if run.metrics.exists():
        figures["learning_curves"] = run.plots / "learning_curves.png"
        learning_curves(run.metrics, figures["learning_curves"])
    if agent.dynamics is not None and cfg.train.seq_len >= 10:
        observed = min(5, cfg.train.seq_len // 2)
        batch = sample_slices(replay)
        with torch.no_grad():
            predicted, truth = agent.predict_proprio(
                batch, observed=observed, horizon=cfg.train.seq_len - observed
            )
        figures["proprio_prediction"] = run.plots / "proprio_prediction.png"
        proprio_prediction(
            batch["proprio"][0, :observed].numpy(),
            predicted[0].numpy(),
            truth[0].numpy(),
            figures["proprio_prediction"],
            slot=cfg.dynamics.name,
        )
    return figures
