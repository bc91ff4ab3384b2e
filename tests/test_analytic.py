"""Analytic dynamics: open-loop agreement with the simulator's robots, gradients, the thrust map,
the slot's surface."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from conftest import OPEN_WATER, START_HEADING, assert_tracks, held_actions, predict, simulate

from envs.params import HeronParams
from envs.robots import Heron, Husky
from physdreamer.agent.dynamics.analytic import (
    AnalyticHeronDynamics,
    AnalyticHuskyDynamics,
    PiecewiseLinear,
    analytic_dynamics,
)
from physdreamer.agent.dynamics.randomised import RandomisedHeronDynamics

CURRENT_DIRECTION = -2.0  # rad, world frame
CONDITIONS = {"nominal": (1.0, 0.0), "damping_x2": (2.0, 0.0), "current": (1.0, 0.4)}


def make_pair(robot: str, damping_scale: float, current_speed: float):
    """The simulator's robot and the analytic model told the same perturbation."""
    pose = (0.0, 0.0, START_HEADING)
    if robot == "heron":
        current = (
            current_speed * math.cos(CURRENT_DIRECTION),
            current_speed * math.sin(CURRENT_DIRECTION),
        )
        sim = Heron(OPEN_WATER, pose, damping_scale=damping_scale, current=current)
    else:
        sim = Husky(OPEN_WATER, pose, damping_scale=damping_scale)
    model = analytic_dynamics(
        robot,
        damping_scale=damping_scale,
        current_speed=current_speed,
        current_direction=CURRENT_DIRECTION - START_HEADING,
    )
    return sim, model


@pytest.mark.parametrize("condition", list(CONDITIONS))
@pytest.mark.parametrize("robot", ["heron", "husky"])
def test_open_loop_matches_the_simulator(robot, condition):
    pairs = [make_pair(robot, *CONDITIONS[condition]) for _ in range(3)]
    sims, model = [sim for sim, _ in pairs], pairs[0][1]  # 3 robots, one batched model
    actions = held_actions(3)
    assert_tracks(simulate(sims, actions), predict(model, *model.initial(torch.Size([3])), actions))


@pytest.mark.parametrize("robot", ["heron", "husky"])
def test_the_perturbation_changes_the_prediction(robot):
    """Guards the comparison above: a model told the wrong damping visibly disagrees."""
    sim, _ = make_pair(robot, 2.0, 0.0)
    wrong = analytic_dynamics(robot)
    state, belief = wrong.initial(torch.Size([1]))
    action = torch.tensor([[0.8, 0.6]])
    max_error = 0.0
    for _ in range(24):
        sim.step(0.8, 0.6)
        _, _, state, belief = wrong.prior_step(state, belief, action)
        max_error = max(max_error, np.abs(np.array(sim.body_velocity) - state[0].numpy()).max())
    assert max_error > 0.05


@pytest.mark.parametrize(
    ("damping_scale", "command"), [(1.0, 0.40), (2.0, 0.57)], ids=["nominal", "damping_x2"]
)
def test_heron_cruise_command_holds_one_metre_per_second(damping_scale, command):
    """docs/design.md §3: ≈ 0.40 on both thrusters holds 1 m/s (0.57 with damping ×2)."""
    model = AnalyticHeronDynamics(damping_scale=damping_scale)
    state, belief = model.initial(torch.Size([1]))
    action = torch.full((1, 2), command)
    for _ in range(240):
        _, _, state, belief = model.prior_step(state, belief, action)
    assert state[0, 0].item() == pytest.approx(1.0, abs=0.03)
    assert state[0, 1:].abs().max().item() < 1e-6


@pytest.mark.parametrize("robot", ["heron", "husky"])
def test_gradients_reach_the_actions(robot):
    model = analytic_dynamics(robot, current_speed=0.4)
    state, belief = model.initial(torch.Size([8]))
    actions = (torch.rand(10, 8, 2) * 0.4 - 0.2).requires_grad_()  # small: slew not saturated
    for action in actions:
        _, _, state, belief = model.prior_step(state, belief, action)
    (grad,) = torch.autograd.grad(state.square().sum(), actions)
    assert torch.isfinite(grad).all()
    assert (grad.abs().sum(dim=-1) > 0).float().mean() > 0.9


@pytest.mark.parametrize("robot", ["heron", "husky"])
def test_a_saturated_slew_passes_a_straight_through_gradient(robot):
    model = analytic_dynamics(robot)
    state, belief = model.initial(torch.Size([16]))
    action = torch.where(torch.arange(16)[:, None] % 2 == 0, 1.0, -1.0).expand(16, 2)
    belief[:, :2] = -action  # the command at the opposite extreme: slew-limited all step long
    grads, states = {}, {}
    for straight_through in (False, True):
        model.straight_through = straight_through
        leaf = action.clone().requires_grad_()
        _, _, states[straight_through], _ = model.prior_step(state, belief, leaf)
        (grads[straight_through],) = torch.autograd.grad(states[straight_through][:, 0].sum(), leaf)
    torch.testing.assert_close(states[True], states[False])  # the same forward pass
    assert grads[False].abs().max() == 0  # the exact gradient of a saturated limit
    assert (grads[True].sum(-1) > 0).all()  # more command, more forward speed


@pytest.mark.parametrize("robot", ["heron", "husky"])
def test_prior_step_gradient_is_exact(robot):
    model = analytic_dynamics(
        robot, current_speed=0.4, current_direction=1.0, straight_through=False
    ).double()
    generator = torch.Generator().manual_seed(3)
    state = torch.tensor([[0.7, -0.2, 0.3], [-0.4, 0.1, -0.5]], dtype=torch.float64)
    if robot == "husky":
        state[:, 1] = 0
    belief = model.initial(torch.Size([2]))[1].double()
    belief[:, :2] = torch.tensor([[0.31, 0.52], [-0.27, 0.13]])
    action = (belief[:, :2] + 0.05 * torch.rand(2, 2, generator=generator)).clone()

    def step(state, belief, action):
        return model.prior_step(state, belief, action)[2:]

    inputs = (state.requires_grad_(), belief.requires_grad_(), action.requires_grad_())
    assert torch.autograd.gradcheck(step, inputs)


def test_piecewise_linear_is_numpy_interp():
    p = HeronParams()
    interp = PiecewiseLinear(p.thrust_cmd, p.thrust_newton).double()
    x = torch.cat([torch.linspace(-1.3, 1.3, 501, dtype=torch.float64), torch.tensor(p.thrust_cmd)])
    expected = np.interp(x.numpy(), p.thrust_cmd, p.thrust_newton)
    mapped = interp(x.reshape(2, -1)).reshape(-1).numpy()
    np.testing.assert_allclose(mapped, expected, atol=1e-5)  # the map is stored in float32
    x = torch.tensor([0.1, 0.5, 1.2], requires_grad=True)
    (grad,) = torch.autograd.grad(interp(x.double()).sum(), x)
    assert grad.tolist() == pytest.approx([11.2, 58.8, 0.0])
    with pytest.raises(ValueError, match="increasing"):
        PiecewiseLinear((0.0, 0.0, 1.0), (0.0, 1.0, 2.0))


def test_the_slot_surface():
    heron, husky = analytic_dynamics("heron"), analytic_dynamics("husky", current_speed=0.4)
    assert isinstance(heron, AnalyticHeronDynamics) and isinstance(husky, AnalyticHuskyDynamics)
    assert (heron.belief_dim, husky.belief_dim) == (4, 2)
    assert analytic_dynamics("heron", current_speed=0.4).belief_dim == 6
    for model in (heron, husky):
        assert not model.trainable
        assert list(model.parameters()) == []
        state, belief = model.initial(torch.Size([4, 5]))
        assert state.shape == (4, 5, 3) and belief.shape == (4, 5, model.belief_dim)
        mean, std, next_state, next_belief = model.prior_step(state, belief, torch.ones(4, 5, 2))
        assert mean.shape == std.shape == next_state.shape == (4, 5, 3)
        assert next_belief.shape == belief.shape
        assert (std == 1e-3).all()
        x = torch.randn(4, 5, 3)
        post_mean, post_std, post_state = model.posterior_step(next_belief, x)
        assert torch.equal(post_mean, x) and torch.equal(post_state, x)
        assert post_std.shape == x.shape
        assert torch.equal(model.decode(post_state, next_belief), x)
    with pytest.raises(ValueError, match=r"'boat'.*\['heron', 'husky'\]"):
        analytic_dynamics("boat")


def test_initial_belief_holds_the_current_in_the_body_frame():
    model = AnalyticHeronDynamics(current_speed=0.4, current_direction=math.pi / 2)
    _, belief = model.initial(torch.Size([2]))
    assert belief[:, 4:].flatten().tolist() == pytest.approx([0.0, 0.4] * 2, abs=1e-7)
    turning = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    _, _, _, belief = model.prior_step(turning, belief, torch.zeros(2, 2))
    assert belief[0, 4:].norm().item() == pytest.approx(0.4, rel=1e-5)
    assert belief[0, 4].item() > 0.01, "turning left must turn the current rightwards"
    assert belief[1, 4:].tolist() == pytest.approx([0.0, 0.4], abs=1e-7)


@pytest.mark.parametrize(
    "make",
    [
        lambda: AnalyticHeronDynamics(),
        lambda: AnalyticHeronDynamics(control_steps=5),
        lambda: AnalyticHeronDynamics(current_speed=0.4, current_direction=1.0),
        lambda: RandomisedHeronDynamics(),
    ],
    ids=["k1", "k5", "current", "randomised"],
)
def test_the_batched_filter_is_the_step_by_step_one(make):
    """The Heron's filter runs the actuator step by step and the velocity for the whole slice
    at once: the same latents as filtering step by step, episode starts inside the slice
    included; a current or drawn parameters in the belief keep the step-by-step filter."""
    from physdreamer.agent.rssm import filter_sequence

    torch.manual_seed(0)
    model = make()
    x = 0.5 * torch.randn(4, 12, 3)
    actions = 2 * torch.rand(4, 12, 2) - 1
    keep = torch.ones(4, 12, dtype=torch.bool)
    keep[:, 0] = False
    keep[1, 6] = keep[3, 2] = False
    batched = model.filter(x, actions, keep)
    stepped = filter_sequence(model, x, actions, keep)
    assert batched.keys() == stepped.keys()
    for key, value in stepped.items():
        torch.testing.assert_close(batched[key], value, rtol=1e-5, atol=1e-6, msg=key)
    moved = model.filter(x, actions.flip(1), keep)["prior_mean"]
    assert not torch.allclose(moved, batched["prior_mean"])
