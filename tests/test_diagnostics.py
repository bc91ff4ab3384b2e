"""The run diagnostics: which collected steps count as cruising on the line, the phase timer
that keeps counting across a resume (its seconds live in the checkpointed counters), and the
evaluation's summary that tells spinning in place from standing and one way round the lake
from the other."""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch
from conftest import compose_cfg
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from physdreamer.runs.diagnostics import Coverage, PhaseTimer, cruising
from physdreamer.runs.environment import make_env, scripted_policy
from physdreamer.runs.evaluate import evaluate, summarize


def _batch(distance: list[float], speed: list[float]) -> TensorDict:
    n = len(distance)
    proprio = torch.zeros(n, 3)
    proprio[:, 0] = torch.tensor(speed)
    next_ = TensorDict(distance=torch.tensor(distance).unsqueeze(-1), proprio=proprio,
                       batch_size=[n])
    return TensorDict(next=next_, batch_size=[n])


def test_cruising_is_near_the_line_and_moving_forward_at_speed():
    batch = _batch([10.0, 10.9, 11.2, 9.5, 10.0, 8.0], [1.0, 0.75, 1.0, 0.6, -1.0, 1.0])
    assert cruising(batch, target_speed=1.0).tolist() == [True, True, False, False, False, False]
    assert cruising(batch, target_speed=0.8).tolist() == [True, True, False, True, False, False]


def test_coverage_reports_the_batch_and_the_whole_replay():
    counters: dict = {}
    coverage = Coverage(counters, target_speed=1.0)
    first = coverage.update(_batch([10.0, 10.0, 5.0, 5.0], [1.0, 1.0, 1.0, 1.0]))
    second = coverage.update(_batch([10.0, 5.0], [1.0, 1.0]))
    assert first == {"collect/cruising_share": 0.5, "replay/cruising_share": 0.5}
    assert second["collect/cruising_share"] == 0.5
    assert second["replay/cruising_share"] == 3 / 6
    resumed = Coverage(dict(counters), target_speed=1.0)  # from a checkpoint's counters
    assert resumed.update(_batch([5.0], [0.0]))["replay/cruising_share"] == 3 / 7


def test_the_phase_timer_accumulates_into_the_counters_it_was_given():
    counters = {"update_s": 2.0}
    timer = PhaseTimer(counters)
    with timer("update"):
        time.sleep(0.05)
    with timer("collect"):
        pass
    assert 2.04 < counters["update_s"] < 2.5 and 0 <= counters["collect_s"] < 0.05
    metrics = timer.metrics(wall_s=10.0)
    assert metrics["time/update_s"] == counters["update_s"]
    assert metrics["time/update_share"] == counters["update_s"] / 10.0
    assert timer.metrics(wall_s=0)["time/update_share"] == 0.0


def test_the_evaluation_summary_tells_spinning_in_place_from_standing():
    steps = 20
    arrays = {k: np.zeros((2, steps)) for k in ("reward", "reward_distance", "reward_velocity")}
    arrays |= {"distance_error": np.zeros((2, steps)), "collision": np.zeros((2, steps))}
    arrays["shore_bearing"] = np.full((2, steps), -1.5)
    proprio = np.zeros((2, steps, 3))
    proprio[0, :, 2] = np.where(np.arange(steps) < 5, 0.0, -1.2)  # spins after the warm-up
    arrays["proprio"] = proprio
    summary = summarize(arrays, warmup=5)
    assert summary["forward_speed_mean"] == 0.0
    assert summary["yaw_rate_abs_mean"] == pytest.approx(0.6)  # |r| 1.2 and 0


def test_the_evaluation_summary_names_the_worst_episode():
    steps = 20
    arrays = {k: np.full((3, steps), 2.5) for k in ("reward", "reward_distance", "reward_velocity")}
    arrays["reward_distance"][0, 5:] = -1.0  # one spawn fails after the warm-up
    arrays["reward_distance"][1, :5] = -20.0  # another only during the warm-up
    arrays |= {"distance_error": np.zeros((3, steps)), "collision": np.zeros((3, steps))}
    arrays["shore_bearing"] = np.full((3, steps), -1.5)
    arrays["proprio"] = np.zeros((3, steps, 3))
    summary = summarize(arrays, warmup=5)
    assert summary["reward_distance_worst"] == pytest.approx(-1.0)
    assert summary["reward_distance_mean"] == pytest.approx((2 * 2.5 - 1.0) / 3)
    assert summary["reward_velocity_worst"] == pytest.approx(2.5)


def test_the_evaluation_summary_counts_the_steps_with_the_shore_on_the_right():
    steps = 20
    arrays = {k: np.zeros((2, steps)) for k in ("reward", "reward_distance", "reward_velocity")}
    arrays |= {"distance_error": np.zeros((2, steps)), "collision": np.zeros((2, steps))}
    arrays["proprio"] = np.zeros((2, steps, 3))
    bearing = np.full((2, steps), -1.5)  # the spawn's way: the shore on the right
    bearing[0, 10:] = 1.5  # one episode turned round: the shore on its left
    bearing[1, 5:10] = np.nan  # no return in range: not counted
    arrays["shore_bearing"] = bearing
    assert summarize(arrays, warmup=5)["shore_right_share"] == pytest.approx(15 / 25)


@pytest.mark.parametrize(
    ("policy", "reversed_share", "share"), [("scripted", 0.0, 1.0), ("standing", 1.0, 0.0)]
)
def test_an_evaluation_reads_which_side_the_shore_is_on(
    policy: str, reversed_share: float, share: float
):
    """The scripted controller follows the shore on its right; a boat left standing at a spawn
    turned round has it on its left."""
    cfg = compose_cfg()
    env = make_env(cfg.robot, cfg.perturbation, lake="evaluation", seed=0, spawn_lateral=0.0,
                   spawn_reversed_share=reversed_share)
    policies = {
        "scripted": scripted_policy(cfg.robot),
        "standing": TensorDictModule(lambda laser: torch.zeros(*laser.shape[:-1], 2),
                                     in_keys=["laser"], out_keys=["action"]),
    }
    stats = evaluate(env, policies[policy], episodes=1, max_steps=120, warmup=20)
    env.close()
    assert stats["shore_right_share"] == share
