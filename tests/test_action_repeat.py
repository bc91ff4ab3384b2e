"""The action repeat (``agent.model.action_repeat``): the policy holds each decision k env steps,
the replay stores one step per decision, and the analytic slot steps k control steps at once."""

from __future__ import annotations

import pytest
import torch
from conftest import (
    HOLD,
    OPEN_WATER,
    START_HEADING,
    assert_tracks,
    compose_cfg,
    held_actions,
    make_agent,
    predict,
    simulate,
)
from tensordict import TensorDict
from test_agent import collect_episodes
from torchrl.collectors import Collector

from envs.robots import Heron, Husky
from physdreamer.agent.dynamics.analytic import analytic_dynamics
from physdreamer.runs.collection import agent_steps
from physdreamer.runs.environment import make_env
from physdreamer.runs.pretrain import POLICIES

K = 4
assert HOLD % K == 0


def test_the_policy_holds_each_decision_and_its_filter_waits(tmp_path):
    torch.manual_seed(0)
    agent = make_agent("physdreamer", "analytic", tmp_path=tmp_path, action_repeat=K)
    data = collect_episodes(agent, 20, episode_steps=10)
    action, belief = data["action"], data["next", "recurrent", "env", "belief"]
    # decisions at 0, 4, 8 of each 10-step episode: the reset restarts the count
    decisions = [0, 4, 8, 10, 14, 18]
    for start in decisions:
        block = slice(start, min(start + K, 10 * (start // 10 + 1)))
        assert (action[block] == action[start]).all(), start
        assert (belief[block] == belief[start]).all(), start
    assert (action[decisions[1:]] != action[[d - 1 for d in decisions[1:]]]).all()
    assert data["recurrent", "phase"].squeeze(-1).tolist() == [0, 1, 2, 3, 0, 1, 2, 3, 0, 1] * 2


@pytest.mark.parametrize("name", ["noisy", "random", "mixed"])
def test_the_data_collection_policies_hold_each_decision(name):
    """At an action repeat the pretraining (and Fig. 2's test) policies choose every k env steps
    from each episode's start and hold the action; at k = 1 they choose every step."""
    cfg = compose_cfg()
    env = lambda: make_env(cfg.robot, cfg.perturbation, max_episode_steps=10)  # noqa: E731
    actions = {}
    for k in (1, 5):
        policy = POLICIES[name](cfg.robot, 0, 0.3, k)
        collector = Collector(env, policy, frames_per_batch=20, total_frames=20)
        actions[k] = next(iter(collector))["action"]
        collector.shutdown()
    changes = (actions[5].diff(dim=0).abs().sum(-1) > 0).nonzero().squeeze(-1) + 1
    assert set(changes.tolist()) <= {5, 10, 15}  # decisions at 0 and 5 of each episode
    assert len(changes) >= 2
    if name != "mixed":  # the controller's own segments are smooth; noise and draws are not
        assert (actions[1].diff(dim=0).abs().sum(-1) > 0).sum() >= 15


def test_agent_steps_keep_decisions_and_average_the_rewards():
    steps = 8
    t = torch.arange(steps, dtype=torch.float32)
    batch = TensorDict(
        {
            "proprio": t[:, None].expand(steps, 3),
            "action": (t // K)[:, None].expand(steps, 2),
            "is_init": (t == 0)[:, None],
            "next": {
                "proprio": (t + 1)[:, None].expand(steps, 3),
                "reward": t[:, None],
                "collision": (t == 5)[:, None],
                "done": (t == steps - 1)[:, None],
            },
        },
        batch_size=[steps],
    )
    out = agent_steps(batch, K)
    assert out.batch_size == torch.Size([2])
    assert out["proprio"][:, 0].tolist() == [0.0, 4.0]  # the decisions' observations
    assert out["action"][:, 0].tolist() == [0.0, 1.0]  # the held actions
    assert out["next", "proprio"][:, 0].tolist() == [4.0, 8.0]  # the next decisions'
    assert out["next", "reward"].squeeze(-1).tolist() == [1.5, 5.5]  # means over k steps
    assert out["next", "collision"].squeeze(-1).tolist() == [False, True]
    assert out["next", "done"].squeeze(-1).tolist() == [False, True]
    assert agent_steps(batch, 1) is batch
    with pytest.raises(ValueError, match="multiple of action_repeat=3"):
        agent_steps(batch, 3)


@pytest.mark.parametrize("robot", ["heron", "husky"])
def test_one_analytic_agent_step_tracks_the_simulator_over_k_control_steps(robot):
    """Every ``K``-th simulated step, from actions held ``HOLD`` (a multiple of ``K``) steps: the
    Husky's step is exact; the Heron's velocity takes ``SUBSTEPS`` substeps of ``K`` x h under
    the mean thrust, within 0.05 m/s (rad/s) over 20 s of open loop."""
    make = Heron if robot == "heron" else Husky
    sims = [make(OPEN_WATER, (0.0, 0.0, START_HEADING)) for _ in range(3)]
    actions = held_actions(3)
    simulated = simulate(sims, actions)[K - 1 :: K]
    model = analytic_dynamics(robot, control_steps=K)
    predicted = predict(model, *model.initial(torch.Size([3])), actions[::K])
    assert_tracks(simulated, predicted, tolerance=0.05 if robot == "heron" else 1e-4)
    one = analytic_dynamics(robot)  # guards the comparison: one control step is not K
    state, belief = one.initial(torch.Size([3]))
    action = torch.from_numpy(actions[0]).float()
    assert not torch.allclose(one.prior_step(state, belief, action)[0],
                              model.prior_step(state, belief, action)[0], atol=1e-2)


def test_a_run_at_the_default_repeat_stores_one_step_per_decision(tmp_path):
    from physdreamer.runs.replay import reopen_replay
    from physdreamer.runs.train import train

    cfg = compose_cfg("experiment=smoke", "agent.model.action_repeat=5", "train.prefill_hold=25",
                      "train.env_steps=1000", "eval.max_steps=20", "eval.warmup=5",
                      "threads=1", "train.plots=false")
    assert cfg.agent.model.action_repeat == compose_cfg().agent.model.action_repeat
    train(cfg, tmp_path)
    t = cfg.train
    replay = reopen_replay(tmp_path / "replay", t.replay_capacity, t.seq_len, t.batch_size)
    steps = replay.storage[: len(replay)]
    assert len(replay) == 1000 // 5  # two 500-step episodes of 100 decisions
    assert steps["is_init"].squeeze(-1).nonzero().squeeze(-1).tolist() == [0, 100]
    actions = steps["action"][:100]  # the prefill: each 25-step action is 5 decisions
    assert (actions.reshape(20, 5, 2) == actions[::5, None]).all()
    assert (actions[5::5] != actions[:-5:5]).any(-1).all()
    assert (tmp_path / "checkpoint.pt").is_file()


def test_fig2_test_sequences_are_decisions_of_a_held_controller(tmp_path):
    """At an action repeat Fig. 2's fresh sequences hold the controller's action k steps and
    store one step per decision, so the slot of k control steps predicts them open loop; the
    slot of one control step does not."""
    from physdreamer.runs.prediction import fresh_sequences, prediction_errors

    cfg = compose_cfg("agent.model.action_repeat=5", "progress=false")
    batch = fresh_sequences(cfg, "noisy", tmp_path / "test", sequences=4)
    assert batch.batch_size == torch.Size([4, 50])
    held = prediction_errors(analytic_dynamics("heron", control_steps=5), batch)
    one = prediction_errors(analytic_dynamics("heron"), batch)
    assert held["ratio_u"] < 0.3 and held["ratio_r"] < 0.3
    assert one["model_u"] > 2 * held["model_u"]
