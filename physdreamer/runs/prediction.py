"""Fig. 2 in numbers: how well a dynamics slot predicts the proprio ``x = (u, v, r)`` open loop.

Fresh test sequences are collected with a controller (``pretrain.policy``'s choices) on random
lakes of a seed no training run starts from; the slot filters ``observed`` steps, then predicts
the rest from the actions alone (:func:`physdreamer.agent.predict_open_loop`), against constant
velocity (the last observed ``x`` held). Steps are the agent's: with an action repeat k the
controller holds each action k env steps and a step is a decision. :func:`predict_runs` writes
each run's errors into its folder before ``mode=report`` reads them (Fig. 2);
``tests/bench/dynamics_prediction.py`` uses the same measures.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase

from physdreamer.agent.dynamics.base import DynamicsModel
from physdreamer.agent.dynamics.prediction import open_loop_errors, predict_open_loop
from physdreamer.config import EPISODE_STEPS
from physdreamer.results.folders import prediction_file
from physdreamer.results.report import evaluated_runs
from physdreamer.runs.build import trained_agent
from physdreamer.runs.pretrain import collect
from physdreamer.runs.replay import sample_slices

#: the lake seed of each test policy's sequences (training runs draw theirs from seed 0, 1, ...)
TEST_SEEDS = {"scripted": 101, "noisy": 102, "random": 103, "mixed": 104, "held": 105}
OBSERVED, HORIZON = 5, 45  # the paper's Fig. 2: 5 steps filtered, 45 predicted
#: below this constant-velocity error (e.g. the Husky's lateral v, always 0) a ratio says nothing
MIN_CONSTANT_ERROR = 0.01


def fresh_sequences(
    cfg: DictConfig,
    policy: str,
    folder: str | Path,
    *,
    sequences: int = 16,
    length: int = OBSERVED + HORIZON,
    steps: int | None = None,
) -> TensorDictBase:
    """``[sequences, length]`` slices of fresh data of ``policy`` on ``cfg.robot`` under
    ``cfg.perturbation``, on random lakes of seed ``TEST_SEEDS[policy]``; the replay is
    written into ``folder`` (which must not hold one). ``steps``: env steps collected (default:
    whole episodes, at least ``sequences * length`` agent steps)."""
    repeat = action_repeat(cfg)
    if steps is None:
        steps = EPISODE_STEPS * max(1, math.ceil(sequences * length * repeat / EPISODE_STEPS))
    seed = TEST_SEEDS[policy]
    test_cfg = OmegaConf.merge(cfg, {
        "pretrain": {"policy": policy, "action_noise": 0.0},
        "agent": {"model": {"action_repeat": repeat}},
        "seed": seed,
    })
    test_cfg.progress = False
    replay = collect(test_cfg, Path(folder), steps, sequences, length)
    torch.manual_seed(seed)
    return sample_slices(replay)


def action_repeat(cfg: DictConfig) -> int:
    """The agent's action repeat in a run's config (1 in runs older than the option)."""
    return int(OmegaConf.select(cfg, "agent.model.action_repeat", default=1))


def error_ratios(errors: dict[str, float]) -> dict[str, float]:
    """``ratio_u``, ``ratio_v``, ``ratio_r``: model error / constant-velocity error of
    :func:`physdreamer.agent.open_loop_errors` (the goal: <= 0.5); nan where constant velocity
    errs by less than :data:`MIN_CONSTANT_ERROR`."""
    return {
        f"ratio_{c}": errors[f"model_{c}"] / errors[f"constant_{c}"]
        if errors[f"constant_{c}"] >= MIN_CONSTANT_ERROR
        else float("nan")
        for c in "uvr"
    }


def error_curves(
    dynamics: DynamicsModel,
    batch: TensorDictBase,
    observed: int = OBSERVED,
    horizon: int = HORIZON,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean absolute error per predicted step, ``[horizon, 3]`` (u, v, r), of the model and of
    constant velocity; their means over steps are :func:`open_loop_errors`."""
    with torch.no_grad():
        predicted, truth = predict_open_loop(dynamics, batch, observed, horizon)
    constant = batch.get("proprio")[:, observed - 1 : observed].expand_as(truth)
    return (predicted - truth).abs().mean(0), (constant - truth).abs().mean(0)


def prediction_errors(
    dynamics: DynamicsModel,
    batch: TensorDictBase,
    observed: int = OBSERVED,
    horizon: int = HORIZON,
) -> dict[str, float]:
    """:func:`open_loop_errors` (``model_u`` ..., ``constant_u`` ...) with :func:`error_ratios`."""
    errors = open_loop_errors(dynamics, batch, observed, horizon)
    return errors | error_ratios(errors)


def trained_dynamics(run_cfg: DictConfig, checkpoint: str | Path) -> DynamicsModel:
    """The dynamics slot of a run's agent (``run_cfg``: its ``.hydra/config.yaml``) with the
    weights of its ``checkpoint``; ValueError for an agent without one."""
    if not run_cfg.agent.uses_dynamics:
        raise ValueError(f"agent={run_cfg.agent.name} has no dynamics slot")
    return trained_agent(run_cfg, checkpoint).dynamics.eval()


def predict_runs(report: DictConfig) -> int:
    """Fig. 2's measure for the report of ``report.dir``: each evaluated training run with a
    dynamics slot and a checkpoint, its open-loop errors (5 observed, 45 predicted) on
    ``report.prediction_sequences`` fresh sequences of ``report.prediction_policy`` per robot
    and training perturbation (the same sequences for every run that shares them), written
    into the run folder (:func:`~physdreamer.results.folders.prediction_file`: ``model_error``,
    ``constant_error``, ``ratio`` ``[3]`` for u, v, r and the per-step ``model_curve``,
    ``constant_curve`` ``[45, 3]``). Returns how many runs it wrote."""
    policy = str(report.get("prediction_policy", "noisy"))
    sequences = int(report.get("prediction_sequences", 16))
    chosen = [
        run
        for run, _ in evaluated_runs(report, say=False)
        if run.cfg.agent.uses_dynamics
        and run.mode == "train"
        and (run.path / "checkpoint.pt").is_file()
    ]
    batches: dict[str, TensorDictBase] = {}
    written = 0
    with tempfile.TemporaryDirectory(prefix="physdreamer_report_") as scratch:
        for run in chosen:
            path = run.path / prediction_file(policy)
            path.unlink(missing_ok=True)  # never a stale one from an earlier checkpoint
            key = OmegaConf.to_yaml({
                "robot": run.cfg.robot,
                "perturbation": run.cfg.perturbation,
                "action_repeat": action_repeat(run.cfg),
            })
            if key not in batches:
                folder = Path(scratch) / f"test_{len(batches)}"
                batches[key] = fresh_sequences(run.cfg, policy, folder, sequences=sequences)
            try:
                dynamics = trained_dynamics(run.cfg, run.path / "checkpoint.pt")
            except (OSError, ValueError, KeyError) as error:
                print(f"[report] Fig. 2 skips {run.path}: {error}")
                continue
            errors = prediction_errors(dynamics, batches[key])
            model, constant = error_curves(dynamics, batches[key])
            path.parent.mkdir(parents=True, exist_ok=True)
            np.savez(
                path,
                model_error=np.array([errors[f"model_{c}"] for c in "uvr"]),
                constant_error=np.array([errors[f"constant_{c}"] for c in "uvr"]),
                ratio=np.array([errors[f"ratio_{c}"] for c in "uvr"]),
                model_curve=model.numpy(),
                constant_curve=constant.numpy(),
            )
            written += 1
    return written
