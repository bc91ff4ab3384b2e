"""Fig. 2 in numbers: how well a dynamics slot predicts the proprio ``x = (u, v, r)`` open loop.

Fresh test sequences are collected with a controller (``pretrain.policy``'s choices) on random
lakes of a seed no training run starts from; the slot filters ``observed`` steps, then predicts
the rest from the actions alone (:func:`physdreamer.agent.predict_open_loop`), against constant
velocity (the last observed ``x`` held). Used by ``mode=report`` and
``tests/bench/dynamics_prediction.py``.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase

from physdreamer.agent.agents import open_loop_errors, predict_open_loop
from physdreamer.agent.dynamics.base import DynamicsModel
from physdreamer.config import EPISODE_STEPS
from physdreamer.runs.build import trained_agent
from physdreamer.runs.pretrain import collect
from physdreamer.runs.replay import sample_slices

#: the lake seed of each test policy's sequences (training runs draw theirs from seed 0, 1, ...)
TEST_SEEDS = {"scripted": 101, "noisy": 102, "random": 103, "mixed": 104}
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
    whole episodes, at least ``sequences * length``)."""
    if steps is None:
        steps = EPISODE_STEPS * max(1, math.ceil(sequences * length / EPISODE_STEPS))
    seed = TEST_SEEDS[policy]
    test_cfg = OmegaConf.merge(
        cfg, {"pretrain": {"policy": policy, "action_noise": 0.0}, "seed": seed}
    )
    test_cfg.progress = False
    replay = collect(test_cfg, Path(folder), steps, sequences, length)
    torch.manual_seed(seed)
    return sample_slices(replay)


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
