"""Dynamics randomisation in imagination (the paper's future work, issue 8 item 4): the
analytic slot (``analytic.py``) whose damping scale and water current are drawn per imagined
trajectory from configured ranges, so that an actor trained on nominal data meets perturbed
physics in imagination.

Where the parameters live: in the slot's latent, as the last components of ``belief`` — the
extra damping ``k − 1`` and, for the Heron, the current in the body frame ``(c_u, c_v)``. The
prior step reads them; it passes ``k − 1`` on unchanged and turns the current with the robot
(``−r h`` per substep: a constant world-frame current), exactly as the plain slot turns its
configured one. A zero belief is the nominal robot (``k = 1``, no current), so the filters —
over replay, online while acting, in ``mode=eval``, for the open-loop prediction of Fig. 2 —
all run the plain analytic slot's equations with nominal parameters: the initial latent is
zero and the posterior step keeps the belief.

When they are drawn: at an imagination start (:meth:`imagine_start`, which
``physdreamer.agent.imagination.imagine`` calls on the filtered start latents), one independent draw
per imagined trajectory, held for its whole rollout. ``k ~ U[damping_scale]``, the current's
speed ``~ U[current_speed]`` and its direction relative to the robot's heading at the start
``~ U[current_direction]`` (default: the whole circle).

What the agent reads: not the parameters. :meth:`feature_parts` leaves them out of the
features of the actor, the value and the reward head (``feature_dim`` is the plain slot's
without a current), so the actor learns one policy for the whole range (it can only infer the
perturbation from the velocities it sees) and acts on real data exactly as it acted in
imagination; the filter's parameters (nominal) never reach an action. A policy that read them
would be shown the nominal values at evaluation and act as the nominal policy does, and a
reward head trained on filtered latents would see values it never saw in training.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from envs.params import MAX_DAMPING_SCALE, SUBSTEP_DT, HeronParams, HuskyParams
from physdreamer.agent.dynamics.analytic import AnalyticHeronDynamics, AnalyticHuskyDynamics
from physdreamer.agent.dynamics.base import DynamicsModel

FULL_CIRCLE = (-math.pi, math.pi)


def _range(name: str, value: float | Sequence[float], low: float, high: float = math.inf):
    """``value`` (a number, or ``[lo, hi]``) as a float pair ``lo <= hi`` inside ``[low, high]``
    (``low`` excluded for the damping scale, see the callers)."""
    pair = (value, value) if isinstance(value, int | float) else tuple(value)
    if len(pair) != 2:
        raise ValueError(f"{name} must be a number or a range [low, high], got {value!r}")
    lo, hi = float(pair[0]), float(pair[1])
    if not (math.isfinite(lo) and math.isfinite(hi) and low <= lo <= hi <= high):
        raise ValueError(
            f"{name} must be a range [low, high] within [{low}, {high}], got {value!r}"
        )
    return lo, hi


def _uniform(bounds: tuple[float, float], like: torch.Tensor) -> torch.Tensor:
    """``U[bounds]`` draws ``[*B, 1]`` shaped after ``like [*B, n]``; a collapsed range is its
    value and draws nothing (the RNG stream is then the plain slot's)."""
    lo, hi = bounds
    shape = (*like.shape[:-1], 1)
    if lo == hi:
        return like.new_full(shape, lo)
    return lo + (hi - lo) * torch.rand(shape, device=like.device, dtype=like.dtype)


def _damping_range(value) -> tuple[float, float]:
    lo, hi = _range("damping_scale", value, 0.0, MAX_DAMPING_SCALE)
    if lo <= 0:
        raise ValueError(f"damping_scale must be > 0, got {value!r}")
    return lo, hi


class RandomisedHeronDynamics(AnalyticHeronDynamics):
    """The analytic Heron with per-trajectory damping scale and current (module doc).

    ``belief [*B, 7]`` = (slewed command L, R; lagged thrust L, R as a fraction of the maximum;
    ``k − 1``; current ``c_u, c_v`` in the body frame, m/s). Features: ``(u, v, r)`` and the
    first four belief components, as the plain slot without a current. ``damping_scale`` and
    ``current_speed`` are ranges ``[low, high]`` (a number: that value always);
    ``current_direction`` a range in rad relative to the heading at the imagination start, or
    None for the whole circle. ``std``, ``straight_through``: as the plain slot.
    """

    belief_dim = 7
    #: belief components that are drawn parameters, not features (the last ones)
    hidden_dim = 3

    def __init__(
        self,
        params: HeronParams | None = None,
        *,
        damping_scale: float | Sequence[float] = (1.0, 2.5),
        current_speed: float | Sequence[float] = (0.0, 0.5),
        current_direction: float | Sequence[float] | None = None,
        std: float = 1e-3,
        straight_through: bool = True,
        control_steps: int = 1,
    ) -> None:
        super().__init__(
            params, std=std, straight_through=straight_through, control_steps=control_steps
        )  # nominal buffers
        self.belief_dim = type(self).belief_dim
        self.damping_range = _damping_range(damping_scale)
        self.speed_range = _range("current_speed", current_speed, 0.0)
        self.direction_range = _range(
            "current_direction",
            FULL_CIRCLE if current_direction is None else current_direction,
            -math.inf,
        )

    @property
    def feature_dim(self) -> int:
        return self.state_dim + self.belief_dim - self.hidden_dim

    def feature_parts(self, state: torch.Tensor, belief: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """``(state, actuator belief)``: the drawn parameters are not features."""
        return state, belief[..., : -self.hidden_dim]

    def perturbation(self, belief: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The parameters a latent carries: ``(damping scale [*B, 1], body-frame current
        [*B, 2])``."""
        return 1.0 + belief[..., 4:5], belief[..., 5:7]

    def imagine_start(
        self, state: torch.Tensor, belief: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``belief`` with one fresh draw of ``(k − 1, c_u, c_v)`` per trajectory."""
        extra = _uniform(self.damping_range, belief) - 1.0
        if self.speed_range == (0.0, 0.0):  # no current: its direction is not drawn
            current = belief.new_zeros(*belief.shape[:-1], 2)
        else:
            speed = _uniform(self.speed_range, belief)
            direction = _uniform(self.direction_range, belief)
            current = speed * torch.cat([direction.cos(), direction.sin()], -1)
        return state, torch.cat([belief[..., :4], extra, current], -1)

    def prior_step(
        self, state: torch.Tensor, belief: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(state [*B, 3], belief [*B, 7], action [*B, 2])`` -> ``(next state, std, next
        state, next belief)`` under the latent's own parameters."""
        scale, current = self.perturbation(belief)
        nu, command, thrust, current = self._substeps(
            state, belief[..., 0:2], belief[..., 2:4], current, action,
            scale * self.linear_damping, scale * self.quadratic_damping,
        )
        next_belief = torch.cat([command, thrust, belief[..., 4:5], current], -1)
        return nu, self.std.expand_as(nu), nu, next_belief


class RandomisedHuskyDynamics(AnalyticHuskyDynamics):
    """The analytic Husky with a per-trajectory damping scale (its lag ``τ = lag · k``; the
    current does not act on the Husky, as in the simulator).

    ``belief [*B, 3]`` = (slewed twist command − lagged twist (u, r); ``k − 1``). Features: the
    plain slot's. ``damping_scale`` a range ``[low, high]`` (or a number).
    """

    belief_dim = 3
    hidden_dim = 1

    def __init__(
        self,
        params: HuskyParams | None = None,
        *,
        damping_scale: float | Sequence[float] = (1.0, 2.5),
        std: float = 1e-3,
        straight_through: bool = True,
        control_steps: int = 1,
    ) -> None:
        super().__init__(
            params, std=std, straight_through=straight_through, control_steps=control_steps
        )
        self.damping_range = _damping_range(damping_scale)

    @property
    def feature_dim(self) -> int:
        return self.state_dim + self.belief_dim - self.hidden_dim

    def feature_parts(self, state: torch.Tensor, belief: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """``(state, actuator belief)``: the drawn damping scale is not a feature."""
        return state, belief[..., : -self.hidden_dim]

    def perturbation(self, belief: torch.Tensor) -> torch.Tensor:
        """The damping scale a latent carries ``[*B, 1]``."""
        return 1.0 + belief[..., 2:3]

    def imagine_start(
        self, state: torch.Tensor, belief: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``belief`` with one fresh draw of ``k − 1`` per trajectory."""
        extra = _uniform(self.damping_range, belief) - 1.0
        return state, torch.cat([belief[..., :2], extra], -1)

    def prior_step(
        self, state: torch.Tensor, belief: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(state [*B, 3], belief [*B, 3], action [*B, 2])`` -> ``(next state, std, next
        state, next belief)`` under the latent's own damping scale."""
        extra = belief[..., 2:3]
        # the lag's gain 1 − exp(−h / τ) in float64, as the simulator and the plain slot do
        alpha = 1.0 - torch.exp(-SUBSTEP_DT / (self.params.lag * (1.0 + extra.double())))
        alpha = alpha.to(belief.dtype)
        next_state, offset = self._substeps(state, belief[..., :2], action, alpha)
        next_belief = torch.cat([offset, extra], -1)
        return next_state, self.std.expand_as(next_state), next_state, next_belief


def randomised_dynamics(
    robot: str,
    *,
    params: HeronParams | HuskyParams | None = None,
    damping_scale: float | Sequence[float] = (1.0, 2.5),
    current_speed: float | Sequence[float] = (0.0, 0.5),
    current_direction: float | Sequence[float] | None = None,
    std: float = 1e-3,
    straight_through: bool = True,
    control_steps: int = 1,
) -> DynamicsModel:
    """The randomised analytic dynamics of ``robot`` ("heron" | "husky"), ranges as in
    :class:`RandomisedHeronDynamics`. The ``current_*`` ranges are ignored for the Husky (one
    config serves both, as for :func:`~physdreamer.agent.dynamics.analytic.analytic_dynamics`)."""
    common = dict(params=params, damping_scale=damping_scale, std=std,
                  straight_through=straight_through, control_steps=control_steps)
    if robot == "heron":
        return RandomisedHeronDynamics(
            **common, current_speed=current_speed, current_direction=current_direction
        )
    if robot == "husky":
        return RandomisedHuskyDynamics(**common)
    raise ValueError(f"unknown robot {robot!r}; choose one of ['heron', 'husky']")
