"""Imagination: shapes for every slot, gradient paths (actions -> dynamics -> x_hat -> env
transition -> reward), the x_hat timing, and lambda-returns against hand-computed values."""

from __future__ import annotations

import pytest
import torch
from conftest import AGENTS, ROBOTS, SLOTS, compose_cfg, make_agent

from physdreamer.agent.imagination import imagine
from physdreamer.agent.losses import lambda_return
from physdreamer.agent.models import make_actor
from physdreamer.config import target_config


def starts(agent, batch):
    """Detached posterior latents of ``batch`` as imagination starts ``[B * T]``."""
    _, actor_loss, _ = agent.losses()
    with torch.no_grad():
        return actor_loss.starts(agent.world_model.observe(batch))


def actor_grad_norm(output: torch.Tensor, actor: torch.nn.Module) -> float:
    grads = torch.autograd.grad(
        output.sum(), list(actor.parameters()), retain_graph=True, allow_unused=True
    )
    return sum(float(g.abs().sum()) for g in grads if g is not None)


def test_lambda_return_matches_hand_computed_values():
    reward = torch.tensor([1.0, 2.0, 3.0]).reshape(1, 3, 1)
    value = torch.tensor([10.0, 20.0, 30.0]).reshape(1, 3, 1)
    bootstrap = torch.tensor([[40.0]])
    # R2 = 3 + .5 (.5 * 40 + .5 * 40) = 23; R1 = 2 + .5 (.5 * 30 + .5 * 23) = 15.25;
    # R0 = 1 + .5 (.5 * 20 + .5 * 15.25) = 9.8125
    expected = torch.tensor([9.8125, 15.25, 23.0]).reshape(1, 3, 1)
    torch.testing.assert_close(lambda_return(reward, value, bootstrap, 0.5, 0.5), expected)
    # lambda = 1: discounted Monte Carlo with the bootstrap; lambda = 0: one-step TD targets
    monte_carlo = lambda_return(reward, value, bootstrap, 0.5, 1.0)
    assert monte_carlo[0, 0, 0].item() == pytest.approx(1 + 0.5 * 2 + 0.25 * 3 + 0.125 * 40)
    one_step = lambda_return(reward, value, bootstrap, 0.5, 0.0)
    torch.testing.assert_close(one_step.flatten(), torch.tensor([11.0, 17.0, 23.0]))


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize(
    "kind, slot", [("physdreamer", s) for s in SLOTS] + [(a, None) for a in AGENTS[1:]]
)
def test_imagined_trajectory_keys_and_shapes(kind, slot, robot, sim_batch, tmp_path):
    agent = make_agent(kind, slot, robot, tmp_path)
    start = starts(agent, sim_batch(robot, batch=2, length=6))
    trajectory = imagine(start, agent.actor, agent.world_model, horizon=4)
    feature_dim = agent.world_model.feature_dim
    assert trajectory.batch_size == (12, 4)
    assert trajectory["feature"].shape == (12, 4, feature_dim)
    assert trajectory["action"].abs().max() <= 1.0
    assert ("proprio" in trajectory.keys()) == (kind == "physdreamer")
    if kind == "physdreamer":
        assert trajectory["proprio"].shape == (12, 4, 3)
        assert feature_dim == 24 + 6 + agent.dynamics.feature_dim


@pytest.mark.parametrize("slot", SLOTS)
@pytest.mark.parametrize("timing", ["previous", "current"])
def test_actions_reach_imagined_rewards_through_dynamics_and_env_transitions(
    slot, timing, sim_batch, tmp_path
):
    torch.manual_seed(0)
    agent = make_agent("physdreamer", slot, "heron", tmp_path, init_std=0.5, x_hat_timing=timing)
    model = agent.world_model
    trajectory = imagine(starts(agent, sim_batch(length=8)), agent.actor, model, horizon=3)
    env_feature = trajectory["feature"][..., : model.env_feature_dim]
    # the actor reads stop-gradient features: its parameters influence later latents only
    # through the actions, i.e. through the dynamics prior (-> x_hat) and the env transition
    first_env = actor_grad_norm(env_feature[:, 0], agent.actor)
    second_env = actor_grad_norm(env_feature[:, 1], agent.actor)
    dyn_feature = trajectory["feature"][:, 0, model.env_feature_dim :]
    if timing == "previous":  # S_env_1 consumed x_hat_0, decoded before the first action
        assert first_env == 0.0
    else:  # S_env_1 consumed x_hat_1 = decode(dynamics prior(a_0))
        assert first_env > 0.0
    assert second_env > 0.0 and actor_grad_norm(dyn_feature, agent.actor) > 0.0
    reward = model.predict_reward(trajectory["feature"], trajectory["proprio"])
    assert actor_grad_norm(reward[:, 1], agent.actor) > 0.0
    if slot != "learned":
        assert all(p.grad is None for p in agent.dynamics.parameters())


def test_baseline_actions_drive_the_env_transition_directly(sim_batch):
    agent = make_agent("dreamer", init_std=0.5)
    trajectory = imagine(starts(agent, sim_batch(length=8)), agent.actor, agent.world_model, 3)
    assert actor_grad_norm(trajectory["feature"][:, 0], agent.actor) > 0.0


def test_imagination_starts_are_all_posteriors_or_a_subsample(sim_batch):
    agent = make_agent("dreamer", imagine_subsample=5)
    latents = agent.world_model.observe(sim_batch(batch=3, length=6)).detach()
    _, actor_loss, _ = agent.losses()
    start = actor_loss.starts(latents)
    assert start.batch_size == (5,)
    everything = latents[:, 1:].reshape(-1)["env", "belief"]
    assert all((everything == s).all(-1).any() for s in start["env", "belief"])
    actor_loss.imagine_subsample = None
    torch.testing.assert_close(actor_loss.starts(latents)["env", "belief"], everything)
    losses, trajectory = actor_loss(latents)
    assert trajectory.batch_size == (18, 4) and losses["loss_actor"].requires_grad


def test_reward_weighted_starts_favour_the_latents_that_earned_the_most(sim_batch):
    torch.manual_seed(0)
    agent = make_agent("dreamer", imagine_subsample=6, start_temperature=1e-4)
    model_loss, actor_loss, _ = agent.losses()
    batch = sim_batch(batch=3, length=6)
    with torch.no_grad():
        _, latents = model_loss(batch)
    torch.testing.assert_close(latents["reward"][:, 1:], batch["next", "reward"])
    assert (latents["reward"][:, 0] == 0).all()
    reward = latents[:, 1:].reshape(-1)["reward"].flatten()
    # a cold temperature takes the six best-rewarded latents, each one once
    best = actor_loss.starts(latents)["reward"].flatten().sort().values
    torch.testing.assert_close(best, reward.topk(6).values.sort().values)
    # a warm one still draws without replacement, tilted towards high rewards
    actor_loss.start_temperature = 1.0
    draws = [actor_loss.starts(latents) for _ in range(200)]
    assert torch.stack([d["reward"] for d in draws]).mean() > reward.mean() + 0.1 * reward.std()
    assert all(d["env", "belief"].unique(dim=0).shape[0] == 6 for d in draws)
    with pytest.raises(ValueError, match="start_temperature"):
        make_agent("dreamer", start_temperature=1.0).losses()


def test_a_transfer_draws_its_starts_as_its_own_config_says_on_the_source_architecture():
    source = compose_cfg("agent.model.env_deter=64", "agent.model.start_temperature=5.0")
    cfg = compose_cfg("robot=husky", "agent.model.start_temperature=2.0")
    target = target_config(cfg, source)
    assert target.agent.model.start_temperature == 2.0
    assert target.agent.model.env_deter == 64 and target.robot.name == "husky"
    uniform = compose_cfg("robot=husky", "agent.model.start_temperature=null")
    assert target_config(uniform, source).agent.model.start_temperature is None


def actor_gradient(agent, latents) -> torch.Tensor:
    """The actor's flat gradient of ``loss_actor`` from ``latents``, with the same action
    noise on every call."""
    _, actor_loss, _ = agent.losses()
    torch.manual_seed(0)
    loss = actor_loss(latents)[0]["loss_actor"]
    return torch.cat([g.flatten() for g in torch.autograd.grad(loss, agent.actor.parameters())])


def perturb_critic(agent) -> None:
    with torch.no_grad():
        for p in agent.value.parameters():
            p.add_(torch.randn_like(p))


@pytest.mark.parametrize("value_gradient", [True, False])
def test_without_the_value_gradient_the_actor_gradient_ignores_the_critic(
    sim_batch, value_gradient
):
    """The lambda-return is linear in the values: with them detached (``value_gradient=False``,
    no return scale) the actor's gradient is the rewards' alone, the same for any critic."""
    agent = make_agent("physdreamer", "analytic", value_gradient=value_gradient)
    latents = agent.world_model.observe(sim_batch(batch=2, length=6)).detach()
    before = actor_gradient(agent, latents)
    perturb_critic(agent)
    assert torch.equal(before, actor_gradient(agent, latents)) != value_gradient


@pytest.mark.parametrize("kind", ["tanh_normal", "bounded_normal"])
def test_the_score_log_prob_is_the_gaussians_log_density_at_the_drawn_sample(kind):
    torch.manual_seed(0)
    actor = make_actor(kind, 6, 2, 2, 16, 5.0)
    feature, noise = torch.randn(4, 6), torch.randn(4, 2)
    mean, std = actor(feature)
    normal = torch.distributions.Normal(mean, std)
    expected = normal.log_prob((mean + std * noise).detach()).sum(-1)
    got = actor.score_log_prob(feature, noise)
    torch.testing.assert_close(got - got[0], expected - expected[0])  # equal up to a constant
    grads = [torch.autograd.grad(v.sum(), list(actor.parameters())) for v in (got, expected)]
    for a, b in zip(*grads, strict=True):
        torch.testing.assert_close(a, b)


def test_the_reinforce_term_brings_the_critic_to_an_actor_without_its_slope(sim_batch):
    """With ``value_gradient=False`` the critic reaches the actor's gradient only through the
    REINFORCE term's advantages."""
    agent = make_agent("physdreamer", "analytic", value_gradient=False, reinforce_scale=1.0)
    latents = agent.world_model.observe(sim_batch(batch=2, length=6)).detach()
    before = actor_gradient(agent, latents)
    perturb_critic(agent)
    assert not torch.equal(before, actor_gradient(agent, latents))
    agent.reinforce_scale = 0.0
    without = actor_gradient(agent, latents)
    perturb_critic(agent)
    assert torch.equal(without, actor_gradient(agent, latents))


def test_the_mean_penalty_brings_a_saturated_actor_back_from_the_bound(sim_batch):
    """An actor whose pre-tanh mean sits far beyond the bound gets no gradient through ``tanh``;
    ``actor_mean_penalty`` pulls it back and logs the share of saturated means."""
    agent = make_agent("physdreamer", "analytic", actor="bounded_normal", actor_mean_penalty=1.0)
    with torch.no_grad():
        agent.actor.net[-1].bias[0] = -7.0  # the left thruster's mean: tanh(-7) = -1
    latents = agent.world_model.observe(sim_batch(batch=2, length=6)).detach()

    def bias_gradient() -> tuple[torch.Tensor, dict]:
        _, actor_loss, _ = agent.losses()
        torch.manual_seed(0)
        losses = actor_loss(latents)[0]
        return torch.autograd.grad(losses["loss_actor"], agent.actor.net[-1].bias)[0], losses

    grad, losses = bias_gradient()
    assert losses["actor_saturated"] >= 0.5  # every left-thruster mean, half of all
    assert grad[0] < -1.0  # descent raises the mean back towards the bound
    agent.actor_mean_penalty = 0.0
    grad, losses = bias_gradient()
    assert abs(grad[0]) < 1e-3 and "actor_saturated" not in losses
    with pytest.raises(ValueError, match="weights must be >= 0, got {'actor_mean_penalty'"):
        make_agent("physdreamer", "analytic", actor_mean_penalty=-1.0)
