"""The simulated robots: pymunk bodies, actuator models and forces (docs/design.md §3).

One control step (``CONTROL_DT`` = 1/12 s) holds the action ``a`` constant over ``SUBSTEPS`` = 5
physics substeps of h = ``SUBSTEP_DT`` = 1/60 s. Each substep, in this order:

1. **Slew** the command towards ``a``: ``c <- c + clip(a - c, -s, s)`` (per component; Heron
   s = 0.2 on the normalised command, Husky s = (3 m/s², 6 rad/s²)·h on the physical twist).
2. **Lag** the actuator output ``y`` towards its target ``y* = g(c)`` with the exact discretisation
   of a first-order lag over a substep of held target: ``y <- y + α (y* - y)``,
   ``α = 1 - exp(-h / τ)``. Heron: ``g`` is the piecewise-linear thrust map (np.interp), τ = 0.05 s;
   Husky: ``g(c) = c`` (twist in m/s, rad/s), τ = 0.1 s · damping_scale.
3. **Forces / velocity** from the pymunk state at the start of the substep.
   Heron: ``ν = R(ψ)ᵀ V`` (body-frame velocity over ground), ``ν_r = ν - R(ψ)ᵀ c_w`` (c_w the
   world-frame current), body force ``f = (T_L + T_R - k(X_u + X_uu|u_r|) u_r,
   -k(Y_v + Y_vv|v_r|) v_r)``, torque ``n = y_T (T_R - T_L) - k(N_r + N_rr|r|) r``; pymunk gets the
   world force ``R(ψ) f`` and the torque ``n``. Husky: the force and torque that bring the
   velocity to the lagged twist ``(u⁺, r⁺)`` in one substep, ``F = m (R(ψ + r h) (u⁺, 0) − V)/h``,
   ``n = I (r⁺ − r)/h`` (ψ + r h is the heading once pymunk has moved the body), so that the body
   has no lateral velocity and the contact impulses, applied after, stop it at the shore.
4. **pymunk** ``space.step(h)`` (gravity 0, space damping 1.0 = none): positions first with the
   velocity at the start of the substep (``ψ <- ψ + ω h``, ``p <- p + V h``), then contact
   detection, then velocities (``V <- V + h F / m``, ``ω <- ω + h n / I``), then the contact
   impulses (the shore stops the robot).

Without contact this gives, in the body frame, for the Heron (explicit Euler on the velocities):
``ν⁺_xy = Rot(-r h) (ν_xy + h f(ν) / m)``, ``r⁺ = r + h n(ν) / I``, with r the yaw rate before the
substep and ``Rot(-θ) (a, b) = (a cos θ + b sin θ, −a sin θ + b cos θ)`` re-expressing the
world-frame velocity in the body frame rotated during the substep. This is Fossen's model with
zero added mass (m11 = m22 = m): the rotation of the frame is exactly the Coriolis term
``(r v, -r u)``, so pymunk needs no explicit Coriolis force. For the Husky ``ν⁺ = (u⁺, 0, r⁺)``.
The shore is static radius-0 segments; a contact with it during a step is reported as a collision.
"""

from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod

import numpy as np
import pymunk

from envs.params import SUBSTEP_DT, SUBSTEPS, HeronParams, HuskyParams

ROBOT_COLLISION_TYPE = 1
SHORE_COLLISION_TYPE = 2
CONTACT_SLOP = 0.005  # m, allowed overlap before pymunk pushes the robot out of the shore


def lag_gain(time_constant: float, dt: float = SUBSTEP_DT) -> float:
    """Exact per-substep gain α = 1 − exp(−dt/τ) of a first-order lag."""
    return 1.0 - math.exp(-dt / time_constant)


def slew(command: float, target: float, max_change: float) -> float:
    """Move ``command`` towards ``target`` by at most ``max_change``."""
    return command + min(max(target - command, -max_change), max_change)


def piecewise_linear(x: float, xs: tuple[float, ...], ys: tuple[float, ...]) -> float:
    """``np.interp(x, xs, ys)`` for one float (constant beyond the ends), without numpy's
    per-call overhead; ``xs`` increasing."""
    i = bisect.bisect_right(xs, x)
    if i == 0:
        return ys[0]
    if i == len(xs):
        return ys[-1]
    x0, x1 = xs[i - 1], xs[i]
    return ys[i - 1] + (ys[i] - ys[i - 1]) * (x - x0) / (x1 - x0)


def build_space(segments: np.ndarray) -> pymunk.Space:
    """A pymunk space (gravity 0, no damping) with the shore ``segments`` (N, 2, 2) as static
    radius-0 segments."""
    space = pymunk.Space()
    space.gravity = (0.0, 0.0)
    space.damping = 1.0
    space.collision_slop = CONTACT_SLOP
    shore = [
        pymunk.Segment(space.static_body, (a[0], a[1]), (b[0], b[1]), 0.0)
        for a, b in np.asarray(segments, dtype=float).tolist()
    ]
    for shape in shore:
        shape.collision_type = SHORE_COLLISION_TYPE
        shape.friction = 0.0
        shape.elasticity = 0.0
    space.add(*shore)
    return space


class Robot(ABC):
    """A rigid box robot in a pymunk space with a static shore.

    ``step(a0, a1)`` runs one control step (``SUBSTEPS`` substeps, see the module docstring) and
    returns whether the robot touched the shore. ``pose`` is (x, y, yaw) with yaw in (−π, π];
    ``body_velocity`` is (u, v, r), the body-frame velocity over ground.
    """

    def __init__(
        self,
        segments: np.ndarray,
        pose: tuple[float, float, float],
        mass: float,
        moment: float,
        size: tuple[float, float],
    ) -> None:
        self.space = build_space(segments)
        self.body = pymunk.Body(mass, moment)
        self.body.position = (float(pose[0]), float(pose[1]))
        self.body.angle = float(pose[2])
        self.shape = pymunk.Poly.create_box(self.body, size)
        self.shape.collision_type = ROBOT_COLLISION_TYPE
        self.shape.friction = 0.0
        self.shape.elasticity = 0.0
        self.space.add(self.body, self.shape)
        self._touching = False
        self.space.on_collision(
            ROBOT_COLLISION_TYPE, SHORE_COLLISION_TYPE, pre_solve=self._on_contact
        )

    def _on_contact(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        self._touching = True

    def step(self, a0: float, a1: float) -> bool:
        """One control step with the action (a0, a1) ∈ [−1, 1]²; True if the shore was touched."""
        self._touching = False
        for _ in range(SUBSTEPS):
            self._actuate(a0, a1)
            self.space.step(SUBSTEP_DT)
        return self._touching

    @abstractmethod
    def _actuate(self, a0: float, a1: float) -> None:
        """Steps 1–3 of a substep: slew, lag, then set forces or velocities on the body."""

    @staticmethod
    @abstractmethod
    def mirrored_action(a0, a1):
        """The action ``(a0, a1)`` (floats or arrays) of the left-right mirror image of the
        motion ``(a0, a1)`` drives: the robots are symmetric about their forward axis."""

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x, y, yaw), yaw wrapped to (−π, π]."""
        x, y = self.body.position
        yaw = math.remainder(self.body.angle, math.tau)
        return x, y, yaw

    @property
    def body_velocity(self) -> tuple[float, float, float]:
        """(u, v, r): forward, lateral (left +) velocity over ground in m/s, yaw rate in rad/s."""
        vx, vy = self.body.velocity
        c, s = math.cos(self.body.angle), math.sin(self.body.angle)
        return c * vx + s * vy, -s * vx + c * vy, self.body.angular_velocity


class Heron(Robot):
    """Clearpath Heron USV: action (left, right) thruster commands; Fossen 3-DOF damping relative
    to a constant world-frame ``current`` (m/s), both damping matrices scaled by ``damping_scale``.
    """

    def __init__(
        self,
        segments: np.ndarray,
        pose: tuple[float, float, float],
        params: HeronParams | None = None,
        damping_scale: float = 1.0,
        current: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        params = params or HeronParams()
        super().__init__(
            segments, pose, params.mass, params.inertia, (params.length, params.width)
        )
        self.params = params
        self.current = (float(current[0]), float(current[1]))
        self._linear = tuple(damping_scale * d for d in params.linear_damping)
        self._quadratic = tuple(damping_scale * d for d in params.quadratic_damping)
        self._alpha = lag_gain(params.thrust_lag)
        self.command = [0.0, 0.0]  # slewed (left, right) command
        self.thrust = [0.0, 0.0]  # lagged (left, right) thrust, N

    @staticmethod
    def mirrored_action(a0, a1):
        return a1, a0  # the thrusters swap sides

    def _actuate(self, a0: float, a1: float) -> None:
        p, cmd, thrust = self.params, self.command, self.thrust
        cmd[0] = slew(cmd[0], a0, p.slew_per_substep)
        cmd[1] = slew(cmd[1], a1, p.slew_per_substep)
        for side in (0, 1):
            target = piecewise_linear(cmd[side], p.thrust_cmd, p.thrust_newton)
            thrust[side] += self._alpha * (target - thrust[side])

        body = self.body
        vx, vy = body.velocity
        r = body.angular_velocity
        c, s = math.cos(body.angle), math.sin(body.angle)
        u_r = c * (vx - self.current[0]) + s * (vy - self.current[1])
        v_r = -s * (vx - self.current[0]) + c * (vy - self.current[1])
        (xu, yv, nr), (xuu, yvv, nrr) = self._linear, self._quadratic
        fx = thrust[0] + thrust[1] - (xu + xuu * abs(u_r)) * u_r
        fy = -(yv + yvv * abs(v_r)) * v_r
        body.force = (c * fx - s * fy, s * fx + c * fy)
        body.torque = p.thruster_y * (thrust[1] - thrust[0]) - (nr + nrr * abs(r)) * r


class Husky(Robot):
    """Clearpath Husky UGV: action (forward, angular) ∈ [−1, 1]² scaled to (m/s, rad/s),
    slew-limited, lagged with τ = ``lag · damping_scale``; no lateral velocity. The body is dynamic,
    so the shore contact stops it."""

    def __init__(
        self,
        segments: np.ndarray,
        pose: tuple[float, float, float],
        params: HuskyParams | None = None,
        damping_scale: float = 1.0,
    ) -> None:
        params = params or HuskyParams()
        moment = params.mass * (params.length**2 + params.width**2) / 12.0
        super().__init__(segments, pose, params.mass, moment, (params.length, params.width))
        self.params = params
        self._alpha = lag_gain(params.lag * damping_scale)
        self._max_change = (params.max_accel[0] * SUBSTEP_DT, params.max_accel[1] * SUBSTEP_DT)
        self._mass_rate = params.mass / SUBSTEP_DT
        self._moment_rate = moment / SUBSTEP_DT
        self.command = [0.0, 0.0]  # slewed twist command (m/s, rad/s)
        self.twist = [0.0, 0.0]  # lagged twist (m/s, rad/s)

    @staticmethod
    def mirrored_action(a0, a1):
        return a0, -a1  # the same speed, the opposite turn

    def _actuate(self, a0: float, a1: float) -> None:
        p, cmd, twist = self.params, self.command, self.twist
        cmd[0] = slew(cmd[0], a0 * p.max_speed, self._max_change[0])
        cmd[1] = slew(cmd[1], a1 * p.max_yaw_rate, self._max_change[1])
        twist[0] += self._alpha * (cmd[0] - twist[0])
        twist[1] += self._alpha * (cmd[1] - twist[1])

        body = self.body
        vx, vy = body.velocity
        r = body.angular_velocity
        heading = body.angle + r * SUBSTEP_DT  # the body's heading when pymunk sets velocities
        body.force = (
            self._mass_rate * (twist[0] * math.cos(heading) - vx),
            self._mass_rate * (twist[0] * math.sin(heading) - vy),
        )
        body.torque = self._moment_rate * (twist[1] - r)


#: the robot classes by name
ROBOT_CLASSES: dict[str, type[Robot]] = {"heron": Heron, "husky": Husky}


def make_robot(
    name: str,
    segments: np.ndarray,
    pose: tuple[float, float, float],
    damping_scale: float = 1.0,
    current: tuple[float, float] = (0.0, 0.0),
) -> Robot:
    """The robot ``name`` ("heron" | "husky") at ``pose`` on a lake with shore ``segments``.
    The current acts on the Heron only."""
    if name == "heron":
        return Heron(segments, pose, damping_scale=damping_scale, current=current)
    if name == "husky":
        return Husky(segments, pose, damping_scale=damping_scale)
    raise ValueError(f"robot must be 'heron' or 'husky', got {name!r}")
