"""The exploration bonus (Plan2Explore's ensemble disagreement): members agree where they were
trained and disagree elsewhere, the bonus anneals, and the batched ensemble equals its members
evaluated one by one. The acting policy's held random segments (ez-greedy): each holds one
uniform random action for its decisions, restarts at a reset, and the filter reads it. The
correlated sampling noise: an AR(1) process in the decisions, fresh at a reset, and the action
is the actor's sample from it."""

from __future__ import annotations

import pytest
import torch
from conftest import make_agent
from test_agent import collect_episodes

from physdreamer.agent.exploration import Disagreement, Ensemble


def test_the_batched_ensemble_equals_each_member_as_its_own_mlp():
    torch.manual_seed(0)
    ensemble = Ensemble(in_dim=6, out_dim=3, members=4, layers=2, units=16)
    x = torch.randn(10, 6)
    out = ensemble(x)
    assert out.shape == (4, 10, 3)
    for k in range(4):
        h = x
        for i, (w, b) in enumerate(zip(ensemble.weights, ensemble.biases, strict=True)):
            h = h @ w[k] + b[k]
            if i < 2:
                h = torch.nn.functional.elu(h)
        torch.testing.assert_close(out[k], h)


def test_disagreement_falls_on_the_transitions_it_learned_and_stays_high_on_unseen_ones():
    torch.manual_seed(0)
    bonus = Disagreement(feature_dim=8, action_dim=2, target_dim=4, scale=1.0, units=32)
    optimizer = torch.optim.Adam(bonus.parameters(), lr=3e-3)
    seen_f, seen_a = torch.randn(256, 8) * 0.3, torch.full((256, 2), -0.5)  # "standing"
    unseen_f, unseen_a = torch.randn(256, 8) * 0.3 + 2.0, torch.full((256, 2), 0.8)  # "moving"
    target = torch.tanh(seen_f[:, :4] + seen_a.sum(-1, keepdim=True))
    mask = torch.ones(256, dtype=torch.bool)
    with torch.no_grad():
        before = bonus.ensemble(torch.cat([seen_f, seen_a], -1)).var(0).mean()
    for _ in range(300):
        optimizer.zero_grad()
        bonus.loss(seen_f, seen_a, target, mask).backward()
        optimizer.step()
    assert int(bonus.steps) == 300
    with torch.no_grad():
        seen = bonus.ensemble(torch.cat([seen_f, seen_a], -1)).var(0).mean()
        unseen = bonus.ensemble(torch.cat([unseen_f, unseen_a], -1)).var(0).mean()
    assert seen < 0.2 * before
    assert unseen > 5 * seen
    # the normalised bonus ranks them the same way, and the actor can follow its gradient
    action = unseen_a.clone().requires_grad_()
    value = bonus.bonus(unseen_f, action)
    assert value.shape == (256, 1)
    assert value.mean() > bonus.bonus(seen_f, seen_a).mean()
    value.sum().backward()
    assert action.grad.abs().sum() > 0


def test_the_bonus_weight_anneals_linearly_to_zero_and_masked_steps_train_nothing():
    bonus = Disagreement(feature_dim=3, action_dim=1, target_dim=2, scale=2.0, anneal_updates=4)
    f, a, t = torch.randn(5, 3), torch.randn(5, 1), torch.randn(5, 2)
    weights = []
    for _ in range(6):
        weights.append(bonus.weight())
        bonus.loss(f, a, t, torch.ones(5, dtype=torch.bool))
    assert weights == pytest.approx([2.0, 1.5, 1.0, 0.5, 0.0, 0.0])
    masked = bonus.loss(f, a, t, torch.zeros(5, dtype=torch.bool))
    assert masked.item() == 0.0
    with pytest.raises(ValueError, match="members"):
        Ensemble(3, 2, members=1, layers=1, units=4)
    with pytest.raises(ValueError, match="scale"):
        Disagreement(3, 1, 2, scale=0.0)


@pytest.mark.parametrize("kind", ["physdreamer", "dreamer"])
def test_the_learner_trains_the_ensemble_and_the_actor_sees_its_bonus(kind, sim_batch):
    from conftest import make_agent

    from physdreamer.agent.learner import Learner

    torch.manual_seed(0)
    batch = sim_batch()
    plain = Learner(make_agent(kind, "analytic"))
    assert plain.agent.explore is None and plain.optimizers["explore"] is None
    assert "explore_bonus" not in plain.update(batch)
    agent = make_agent(kind, "analytic", explore_scale=1.0, explore_anneal_updates=10)
    learner = Learner(agent)
    before = [p.detach().clone() for p in agent.explore.parameters()]
    metrics = [learner.update(batch) for _ in range(2)][-1]
    assert int(agent.explore.steps) == 2
    assert metrics["loss_explore"] > 0 and metrics["explore_bonus"] > 0
    assert any(not torch.equal(b, p) for b, p in zip(before, agent.explore.parameters(),
                                                        strict=True))


def test_random_segments_hold_one_random_action_each_and_restart_at_a_reset(tmp_path):
    torch.manual_seed(0)
    # decisions every 4 env steps; each segment 8 env steps = 2 decisions; one always starts
    agent = make_agent("physdreamer", "analytic", tmp_path=tmp_path, action_repeat=4,
                       explore_segments=1.0, explore_segment_steps=8)
    data = collect_episodes(agent, 20, episode_steps=10)
    action = data["action"]
    # episode 1: decisions 0, 4 (segment A), 8 (segment B); episode 2 restarts at step 10
    for block in (slice(0, 8), slice(8, 10), slice(10, 18), slice(18, 20)):
        assert (action[block] == action[block.start]).all(), block
    assert len({tuple(action[s].tolist()) for s in (0, 8, 10, 18)}) == 4
    assert data["recurrent", "explore", "left"].squeeze(-1)[[0, 4, 8, 10, 14, 18]].tolist() == [
        0.0, 1.0, 0.0, 0.0, 1.0, 0.0]
    # the filter's previous action is the one taken, random or not
    torch.testing.assert_close(data["next", "recurrent", "action"], action)
    # the actor alone would have acted otherwise; the evaluation (its mode) takes no segment
    feature = agent.world_model.feature(data["next", "recurrent"])
    assert not torch.allclose(agent.actor.mode(feature), action, atol=0.05)
    mode = collect_episodes(agent, 8, episode_steps=8, explore=False)
    feature = agent.world_model.feature(mode["next", "recurrent"])
    torch.testing.assert_close(agent.actor.mode(feature), mode["action"])


def test_without_random_segments_the_policy_keeps_no_segment_state(tmp_path):
    agent = make_agent("physdreamer", "analytic", tmp_path=tmp_path, action_repeat=4)
    data = collect_episodes(agent, 8, episode_steps=8)
    assert "explore" not in data["recurrent"].keys()
    with pytest.raises(ValueError, match="a positive multiple of action_repeat=4"):
        make_agent("physdreamer", "analytic", tmp_path=tmp_path, action_repeat=4,
                   explore_segments=0.5, explore_segment_steps=10)
    with pytest.raises(ValueError, match="positive multiple"):
        make_agent("physdreamer", "analytic", tmp_path=tmp_path, action_repeat=4,
                   explore_segments=0.5, explore_segment_steps=0)


def test_correlated_noise_is_ar1_in_the_decisions_fresh_at_a_reset_and_drives_the_sample(
    tmp_path,
):
    torch.manual_seed(0)
    rho = 0.9
    # decisions every 2 env steps, episodes of 40 env steps = 20 decisions
    agent = make_agent("physdreamer", "analytic", tmp_path=tmp_path, action_repeat=2,
                       explore_correlation=rho, explore_noise=0.0)
    data = collect_episodes(agent, 400, episode_steps=40)
    noise = data["next", "recurrent", "explore", "noise"][::2]  # one row per decision
    assert (data["next", "recurrent", "explore", "noise"][1::2] == noise).all()  # held
    decisions = noise.reshape(10, 20, 2)
    within = decisions[:, 1:], decisions[:, :-1]
    lag1 = (within[0] * within[1]).mean() / decisions.pow(2).mean()
    across = (decisions[1:, 0] * decisions[:-1, -1]).mean() / decisions.pow(2).mean()
    assert lag1 > 0.7 and abs(across) < 0.5, (lag1, across)
    assert 0.5 < decisions.var() < 1.6  # the policy's own (standard-normal) marginal
    # the action taken is the actor's sample from that noise on the filtered feature
    feature = agent.world_model.feature(data["next", "recurrent"])[::2]
    torch.testing.assert_close(agent.actor.sample(feature, noise), data["action"][::2])
    # white sampling keeps no noise state; the evaluation (the mode) draws none
    white = collect_episodes(make_agent("physdreamer", "analytic", tmp_path=tmp_path,
                                        action_repeat=2), 8, episode_steps=8)
    assert "explore" not in white["recurrent"].keys()
    mode = collect_episodes(agent, 8, episode_steps=8, explore=False)
    feature = agent.world_model.feature(mode["next", "recurrent"])
    torch.testing.assert_close(agent.actor.mode(feature), mode["action"])
    with pytest.raises(ValueError, match="explore_correlation must be in"):
        make_agent("physdreamer", "analytic", tmp_path=tmp_path, explore_correlation=1.0)
