"""Dynamics randomisation in imagination (``dynamics=analytic_randomised``): a fixed draw is the
simulator under that perturbation; draws stay in range, differ between imagined trajectories
and hold along one; the filters run nominal and the agent never reads the draws; collapsed to
nominal it is the plain analytic slot bit for bit; gradients reach the actions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from conftest import (
    OPEN_WATER,
    SMALL,
    START_HEADING,
    assert_tracks,
    compose_cfg,
    held_actions,
    predict,
    simulate,
)

from envs.robots import Heron, Husky
from physdreamer import config as schema
from physdreamer.agent import PhysDreamerAgent
from physdreamer.agent.dynamics.analytic import analytic_dynamics
from physdreamer.agent.dynamics.randomised import (
    RandomisedHeronDynamics,
    RandomisedHuskyDynamics,
    randomised_dynamics,
)
from physdreamer.agent.imagination import imagine
from physdreamer.runs.build import build_agent

ROBOTS = ("heron", "husky")


def drawn(model, batch: int, seed: int = 0):
    """A nominal start latent ``[batch]`` with one draw of the parameters per trajectory."""
    torch.manual_seed(seed)
    state, belief = model.initial(torch.Size([batch]))
    return model.imagine_start(state, belief)


def parameters(model, belief: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """``(damping scale [B], body-frame current [B, 2])`` (zero current for the Husky)."""
    if isinstance(model, RandomisedHuskyDynamics):
        scale = model.perturbation(belief)
        return scale[..., 0].numpy(), np.zeros((len(belief), 2))
    scale, current = model.perturbation(belief)
    return scale[..., 0].numpy(), current.numpy()


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_fixed_draw_is_the_simulator_under_that_perturbation(robot):
    model = randomised_dynamics(robot, damping_scale=(1.0, 2.5), current_speed=(0.2, 0.5))
    state, belief = drawn(model, 4, seed=3)
    scales, currents = parameters(model, belief)
    assert np.ptp(scales) > 0.3, "the draws should differ"
    c, s = math.cos(START_HEADING), math.sin(START_HEADING)
    pose = (0.0, 0.0, START_HEADING)
    sims = []
    for scale, (c_u, c_v) in zip(scales, currents, strict=True):
        if robot == "heron":  # the body-frame current at the start, turned into the world frame
            world = (c * c_u - s * c_v, s * c_u + c * c_v)
            sims.append(Heron(OPEN_WATER, pose, damping_scale=float(scale), current=world))
        else:
            sims.append(Husky(OPEN_WATER, pose, damping_scale=float(scale)))
    actions = held_actions(4)
    simulated = simulate(sims, actions)
    assert_tracks(simulated, predict(model, state, belief, actions))
    # guard: the plain (nominal) slot visibly disagrees with the perturbed simulator
    nominal = analytic_dynamics(robot)
    wrong = predict(nominal, *nominal.initial(torch.Size([4])), actions)
    assert np.abs(simulated - wrong).max() > 0.05


def test_draws_stay_in_range_and_differ_between_trajectories():
    model = randomised_dynamics(
        "heron", damping_scale=(1.0, 2.5), current_speed=(0.0, 0.5), current_direction=None
    )
    _, belief = drawn(model, 4000)
    scales, currents = parameters(model, belief)
    speeds = np.linalg.norm(currents, axis=-1)
    directions = np.arctan2(currents[:, 1], currents[:, 0])
    assert 1.0 <= scales.min() and scales.max() <= 2.5
    assert speeds.max() <= 0.5 + 1e-6
    for values, lo, hi in ((scales, 1.0, 2.5), (speeds, 0.0, 0.5), (directions, -math.pi, math.pi)):
        assert len(np.unique(values)) > 3900  # a draw per trajectory
        quartiles = np.quantile(values, [0.25, 0.5, 0.75])  # uniform on [lo, hi]
        np.testing.assert_allclose(quartiles, lo + (hi - lo) * np.array([0.25, 0.5, 0.75]),
                                   atol=0.05 * (hi - lo))
    # the actuator part of the start latent is kept
    state, belief = model.initial(torch.Size([3]))
    belief[:, :4] = torch.randn(3, 4)
    assert torch.equal(model.imagine_start(state, belief)[1][:, :4], belief[:, :4])
    narrow = randomised_dynamics("heron", current_speed=0.3, current_direction=(0.5, 0.5))
    _, belief = drawn(narrow, 5)
    assert parameters(narrow, belief)[1] == pytest.approx(
        np.tile([0.3 * math.cos(0.5), 0.3 * math.sin(0.5)], (5, 1)), abs=1e-6
    )


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_draw_holds_along_an_imagined_trajectory(robot, sim_batch, monkeypatch):
    """Through ``imagine`` itself: every prior step of one rollout sees the draw of its start;
    the filtered starts are nominal; a second imagination draws afresh."""
    torch.manual_seed(0)
    agent = PhysDreamerAgent(randomised_dynamics(robot), **SMALL)
    model, dynamics = agent.world_model, agent.dynamics
    seen: list[torch.Tensor] = []
    prior_step = dynamics.prior_step

    def recording(state, belief, action):
        seen.append(belief[..., dynamics.belief_dim - dynamics.hidden_dim :].clone())
        return prior_step(state, belief, action)

    with torch.no_grad():
        latents = model.observe(sim_batch(robot, batch=2, length=6))
        start = agent.losses()[1].starts(latents)
        assert (start["dyn", "belief"][..., 4 if robot == "heron" else 2 :] == 0).all()
        monkeypatch.setattr(dynamics, "prior_step", recording)
        imagine(start, agent.actor, model, horizon=5)
        first = torch.stack(seen)  # [H, N, hidden]
        seen.clear()
        imagine(start, agent.actor, model, horizon=5)
    assert first.shape == (5, 12, dynamics.hidden_dim)
    scale = first[..., 0]
    assert torch.equal(scale, scale[:1].expand_as(scale)), "k changed along a rollout"
    assert len(scale[0].unique()) == 12, "trajectories share a draw"
    if robot == "heron":  # the current turns with the robot; its speed is held
        speed = first[..., 1:].norm(dim=-1)
        torch.testing.assert_close(speed, speed[:1].expand_as(speed), atol=1e-5, rtol=1e-5)
    assert not torch.equal(torch.stack(seen)[0], first[0]), "a new imagination draws afresh"


@pytest.mark.parametrize("robot", ROBOTS)
def test_collapsed_to_nominal_it_is_the_plain_slot_exactly(robot, sim_batch):
    """The slot alone, and a whole agent (same weights): features, imagined trajectories and
    the acting filter are bit-for-bit those of ``dynamics=analytic``."""
    collapsed = randomised_dynamics(robot, damping_scale=1.0, current_speed=0.0)
    plain = analytic_dynamics(robot)
    assert collapsed.feature_dim == plain.feature_dim
    torch.manual_seed(1)
    state = torch.randn(16, 3) * 0.5
    if robot == "husky":
        state[:, 1] = 0
    belief = plain.initial(torch.Size([16]))[1]
    belief[:, :2] = torch.rand(16, 2) - 0.5
    r_state, r_belief = collapsed.imagine_start(state, collapsed.initial(torch.Size([16]))[1])
    r_belief[:, : plain.belief_dim] = belief
    for _ in range(30):
        action = torch.rand(16, 2) * 2 - 1
        _, _, state, belief = plain.prior_step(state, belief, action)
        _, _, r_state, r_belief = collapsed.prior_step(r_state, r_belief, action)
        assert torch.equal(state, r_state)
        assert torch.equal(torch.cat([state, belief], -1),
                           torch.cat(collapsed.feature_parts(r_state, r_belief), -1))

    agents = {}
    for name, slot in (("plain", plain), ("collapsed", collapsed)):
        torch.manual_seed(0)
        agents[name] = PhysDreamerAgent(slot, **SMALL)
    agents["collapsed"].load_state_dict(agents["plain"].state_dict())
    batch = sim_batch(robot, batch=2, length=6)
    out = {}
    for name, agent in agents.items():
        torch.manual_seed(5)
        with torch.no_grad():
            latents = agent.world_model.observe(batch)
            trajectory = imagine(agent.losses()[1].starts(latents), agent.actor,
                                 agent.world_model, horizon=4)
            recurrent = agent.world_model.initial_recurrent(torch.Size([2]))
            first = torch.ones(2, 1, dtype=torch.bool)
            step = agent.world_model.filter_step(
                recurrent, batch["laser"][:, 0], batch["proprio"][:, 0], first
            )
            out[name] = (agent.world_model.feature(latents), trajectory["feature"],
                         trajectory["action"], agent.world_model.feature(step))
    for plain_value, collapsed_value in zip(out["plain"], out["collapsed"], strict=True):
        assert torch.equal(plain_value, collapsed_value)


def test_the_agent_reads_no_drawn_parameter(sim_batch):
    """Features (actor, value, reward) have the plain slot's size and are blind to the draws;
    filtering (replay and online) is nominal whatever the ranges."""
    torch.manual_seed(0)
    agent = PhysDreamerAgent(randomised_dynamics("heron"), **SMALL)
    model, dynamics = agent.world_model, agent.dynamics
    assert dynamics.feature_dim == analytic_dynamics("heron").feature_dim == 7
    assert model.feature_dim == model.env_feature_dim + 7
    state, belief = drawn(dynamics, 8)
    other = dynamics.imagine_start(state, belief)[1]
    assert not torch.equal(other, belief)
    assert torch.equal(torch.cat(dynamics.feature_parts(state, belief), -1),
                       torch.cat(dynamics.feature_parts(state, other), -1))
    batch = sim_batch("heron", batch=2, length=6)
    with torch.no_grad():
        latents = model.observe(batch)
    assert (latents["dyn", "belief"][..., 4:] == 0).all()
    nominal = analytic_dynamics("heron")
    plain = nominal.initial(torch.Size([2]))
    for k in range(6):  # the plain slot's filter, step by step: the same actuator belief
        previous_action = batch["action"][:, k - 1] if k else torch.zeros(2, 2)
        _, _, _, b = nominal.prior_step(*plain, previous_action)
        plain = (batch["proprio"][:, k], b)
        torch.testing.assert_close(latents["dyn", "belief"][:, k, :4], b, rtol=0, atol=0)


@pytest.mark.parametrize("robot", ROBOTS)
def test_gradients_reach_the_actions(robot):
    model = randomised_dynamics(robot, current_speed=(0.2, 0.5))
    state, belief = drawn(model, 8)
    actions = (torch.rand(10, 8, 2) * 0.4 - 0.2).requires_grad_()  # small: slew not saturated
    for action in actions:
        _, _, state, belief = model.prior_step(state, belief, action)
    (grad,) = torch.autograd.grad(state.square().sum(), actions)
    assert torch.isfinite(grad).all()
    assert (grad.abs().sum(dim=-1) > 0).float().mean() > 0.9
    # exact (no straight-through surrogate) in float64, at a drawn perturbation
    exact = randomised_dynamics(robot, current_speed=(0.2, 0.5), straight_through=False).double()
    state, belief = drawn(exact, 2, seed=4)
    state = torch.tensor([[0.7, -0.2, 0.3], [-0.4, 0.1, -0.5]], dtype=torch.float64)
    if robot == "husky":
        state[:, 1] = 0
    belief = belief.double()
    belief[:, :2] = torch.tensor([[0.31, 0.52], [-0.27, 0.13]], dtype=torch.float64)
    action = belief[:, :2] + 0.05 * torch.rand(2, 2, generator=torch.Generator().manual_seed(3),
                                               dtype=torch.float64)
    hidden = belief[:, belief.shape[1] - exact.hidden_dim :].clone()

    def step(state, actuator, action):
        return exact.prior_step(state, torch.cat([actuator, hidden], -1), action)[2:]

    actuator = belief[:, : belief.shape[1] - exact.hidden_dim].clone()
    inputs = (state.requires_grad_(), actuator.requires_grad_(), action.requires_grad_())
    assert torch.autograd.gradcheck(step, inputs)


def test_config_option_builds_the_slot_and_checks_its_ranges():
    for robot, kind in (("heron", RandomisedHeronDynamics), ("husky", RandomisedHuskyDynamics)):
        cfg = compose_cfg(
            "dynamics=analytic_randomised", f"robot={robot}", "agent.model.env_stoch=4",
            "agent.model.env_deter=8", "agent.model.env_hidden=8", "agent.model.cnn_depth=2",
            "robot.n_beams=64",
        )
        schema.validate(cfg)
        agent = build_agent(cfg)
        assert isinstance(agent.dynamics, kind)
        assert agent.dynamics.damping_range == (1.0, 2.5)
        if robot == "heron":
            assert agent.dynamics.speed_range == (0.0, 0.5)
            assert agent.dynamics.direction_range == (-math.pi, math.pi)
    for bad in (dict(damping_scale=(0.0, 2.0)), dict(damping_scale=(2.0, 1.0)),
                dict(current_speed=(-0.1, 0.2)), dict(current_speed=(0.1, 0.2, 0.3)),
                dict(damping_scale=(1.0, 60.0))):
        with pytest.raises(ValueError):
            randomised_dynamics("heron", **bad)
    with pytest.raises(ValueError, match="'boat'"):
        randomised_dynamics("boat")
