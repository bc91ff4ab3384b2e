"""The robots' equations (docs/design.md §3) as the ``analytic`` dynamics slot: batched,
differentiable torch that reproduces the simulator's substeps (``envs/robots.py``) in the body
frame.

One agent step = ``control_steps`` control steps (the agent's action repeat) of ``SUBSTEPS``
substeps of h = ``SUBSTEP_DT`` each, with the action held, each substep in the
simulator's order: slew the command, lag the actuator, forces from the state at the start of
the substep, semi-implicit Euler. pymunk integrates the world-frame velocity and then the
heading, so in the body frame of the next substep the planar velocity is rotated by ``−r h``:
``(u, v)⁺ = Rot(−r h) ((u, v) + h f / m)``; with m11 = m22 this rotation is exactly Fossen's
Coriolis term ``(r v, −r u)``. The model has no parameters (buffers only) and is never trained.

``state`` = x = (u, v, r), the body-frame velocity over ground. ``belief`` = the actuator state
(see each class). The posterior is the observed x; decode is the identity on the state. The
prior std is the constant ``std``.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from envs.params import SUBSTEP_DT, SUBSTEPS, HeronParams, HuskyParams
from physdreamer.agent.dynamics.base import DynamicsModel
from physdreamer.agent.rssm import SEQUENCE_KEYS


def slew_bounds(max_change: float | torch.Tensor, substeps: int) -> torch.Tensor:
    """How far a slew-limited command can move in ``j = 1 .. substeps`` substeps of at most
    ``max_change`` each (a float or a ``[D]`` tensor): ``[substeps, 1]`` or ``[substeps, D]``."""
    steps = torch.arange(1, substeps + 1, dtype=torch.float32)[:, None]
    return steps * torch.as_tensor(max_change, dtype=torch.float32)


def held_slew(
    command: torch.Tensor, target: torch.Tensor, bounds: torch.Tensor, straight_through: bool
) -> torch.Tensor:
    """The slew-limited ``command [*B, D]`` after each substep towards a held ``target``, with
    ``bounds`` = :func:`slew_bounds` ``[substeps, 1 | D]``: ``[*B, substeps, D]``. With the
    target held, the command after ``j`` substeps is ``command + clamp(target − command, ±j
    max_change)``, so all substeps come at once.
    ``straight_through``: the backward pass treats the limit as absent (gradient 1 w.r.t.
    ``target``), so a saturated actuator still tells the actor which way to push; the exact
    gradient there is 0, which starves imagination of action gradients while the actor explores
    with large, fast-changing actions. The forward value is the same either way."""
    change = (target - command).unsqueeze(-2)
    limited = torch.maximum(torch.minimum(change, bounds), -bounds)
    if straight_through:
        limited = change + (limited - change).detach()
    return command.unsqueeze(-2) + limited


def lag_matrices(alpha: float, substeps: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The first-order lag ``y_j = y_{j−1} + alpha (u_j − y_{j−1})`` over ``n = substeps`` held
    inputs in closed form, ``y_j = β^j y_0 + Σ_i alpha β^{j−i} u_i`` with ``β = 1 − alpha``:
    ``(weights [n, n]`` (lower-triangular), ``decay [n, 1])`` for :func:`held_lag`."""
    j = torch.arange(substeps, dtype=torch.float32)
    beta = 1.0 - alpha
    weights = (alpha * beta ** (j[:, None] - j[None, :])).tril()
    return weights, (beta ** (j + 1.0))[:, None]


def held_lag(
    initial: torch.Tensor, inputs: torch.Tensor, weights: torch.Tensor, decay: torch.Tensor
) -> torch.Tensor:
    """The lag of :func:`lag_matrices` from ``initial [*B, D]`` over ``inputs [*B, n, D]``, all
    substeps at once: ``[*B, n, D]``."""
    return decay * initial.unsqueeze(-2) + weights @ inputs


def lag_gain(time_constant: float) -> float:
    """Exact per-substep gain ``1 − exp(−h/τ)`` of a first-order lag with held target."""
    return 1.0 - math.exp(-SUBSTEP_DT / time_constant)


class PiecewiseLinear(nn.Module):
    """``np.interp`` in torch: the piecewise-linear map through ``(xp, fp)`` (xp increasing),
    constant beyond the ends; batched over any shape, differentiable (slope of the segment)."""

    def __init__(self, xp: tuple[float, ...], fp: tuple[float, ...]) -> None:
        super().__init__()
        if len(xp) != len(fp) or len(xp) < 2:
            raise ValueError(f"need >= 2 matching points, got {len(xp)} and {len(fp)}")
        x = torch.tensor(xp, dtype=torch.float64)
        f = torch.tensor(fp, dtype=torch.float64)
        if not (x.diff() > 0).all():
            raise ValueError(f"xp must be strictly increasing, got {xp}")
        slope = f.diff() / x.diff()
        self.register_buffer("inner_breaks", x[1:-1].float().contiguous())
        self.register_buffer("slope", slope.float())
        self.register_buffer("intercept", (f[:-1] - slope * x[:-1]).float())
        self.low, self.high = float(xp[0]), float(xp[-1])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x [*B]`` -> ``f(x) [*B]``."""
        x = x.clamp(self.low, self.high)
        segment = torch.bucketize(x, self.inner_breaks)
        return self.intercept[segment] + self.slope[segment] * x


class FrameTurn(nn.Module):
    """Re-express body-frame vectors in the frame turned by ``angle`` (pymunk turns the heading
    after integrating the world-frame velocity): ``(a, b, c) -> (a cos + b sin, b cos − a sin,
    c)`` for the planar part ``(a, b)``; the last ``dim − 2`` components are kept."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        planar = torch.zeros(dim, dim)
        planar[0, 0] = planar[1, 1] = 1.0
        perpendicular = torch.zeros(dim, dim)  # x @ perpendicular = (b, −a, 0, ...)
        perpendicular[1, 0], perpendicular[0, 1] = 1.0, -1.0
        self.register_buffer("planar", planar)
        self.register_buffer("perpendicular", perpendicular)

    def forward(self, x: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
        """``x [*B, dim]``, ``angle [*B, 1]`` -> ``[*B, dim]``."""
        turned = torch.addcmul(x, torch.cos(angle) - 1.0, x @ self.planar)
        return torch.addcmul(turned, torch.sin(angle), x @ self.perpendicular)


class AnalyticDynamics(DynamicsModel):
    """Shared parts: constant std, posterior = observation, decode = state."""

    state_dim = 3
    trainable = False

    def __init__(self, std: float, control_steps: int = 1) -> None:
        super().__init__()
        if std <= 0:
            raise ValueError(f"std must be > 0, got {std}")
        if control_steps < 1:
            raise ValueError(f"control_steps must be >= 1, got {control_steps}")
        self.register_buffer("std", torch.tensor(float(std)))
        self.substeps = SUBSTEPS * control_steps  # physics substeps per agent step

    def posterior_step(
        self, belief: torch.Tensor, x: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(belief, x [*B, 3])`` -> ``(x, std, x)``: the observed velocity is the state."""
        return x, self.std.expand_as(x), x

    def decode(self, state: torch.Tensor, belief: torch.Tensor) -> torch.Tensor:
        """``x_hat [*B, 3]`` = the state."""
        return state


class AnalyticHeronDynamics(AnalyticDynamics):
    """Heron USV: Fossen 3-DOF relative to a constant current, zero added mass (docs/design.md §3):
    ``ν̇_r = M⁻¹(B T − D(ν_r) ν_r)`` with T = (T_L, T_R) the lagged thrust, B the thruster
    allocation (surge T_L + T_R, yaw y_T (T_R − T_L)), ``D = k diag(linear + quadratic |ν_r|)``.

    ``belief [*B, 4]`` = (slewed command L, R; lagged thrust L, R as a fraction of the maximum
    thrust, so that every feature the actor reads is of order 1), plus, when a current is
    modelled (``current_speed > 0``), the current's velocity in the body frame ``(c_u, c_v)``
    (``[*B, 6]``), which turns with ``−r h`` every substep. ``current_direction`` (rad) is the
    current's direction relative to the robot's heading at the start (``initial``): the model
    knows no world frame, so for the simulator's world-frame direction β and a start heading ψ0
    pass ``β − ψ0``. ``damping_scale`` (k) scales both damping matrices. A zero belief means:
    thrusters idle and no current; use ``initial`` to start with the current.
    ``straight_through``: the slew limit's surrogate gradient (:func:`held_slew`).
    """

    def __init__(
        self,
        params: HeronParams | None = None,
        *,
        damping_scale: float = 1.0,
        current_speed: float = 0.0,
        current_direction: float = 0.0,
        std: float = 1e-3,
        straight_through: bool = True,
        control_steps: int = 1,
    ) -> None:
        super().__init__(std, control_steps)
        p = params or HeronParams()
        self.straight_through = straight_through
        if damping_scale <= 0 or current_speed < 0:
            raise ValueError(
                f"need damping_scale > 0 and current_speed >= 0, got {damping_scale}, "
                f"{current_speed}"
            )
        self.params = p
        self.has_current = current_speed > 0
        self.belief_dim = 6 if self.has_current else 4
        max_thrust = max(abs(t) for t in p.thrust_newton)
        self.thrust_map = PiecewiseLinear(p.thrust_cmd, [t / max_thrust for t in p.thrust_newton])
        self.turn = FrameTurn(3)
        # constants of the actuator's closed form, derived (not in the state dict)
        bounds = slew_bounds(p.slew_per_substep, self.substeps)
        self.register_buffer("slew_bounds", bounds, persistent=False)
        weights, decay = lag_matrices(lag_gain(p.thrust_lag), self.substeps)
        self.register_buffer("lag_weights", weights, persistent=False)
        self.register_buffer("lag_decay", decay, persistent=False)
        arm = p.thruster_y
        allocation = max_thrust * torch.tensor([[1.0, 0.0, -arm], [1.0, 0.0, arm]])
        self.register_buffer("allocation", allocation)
        self.register_buffer("linear_damping", damping_scale * torch.tensor(p.linear_damping))
        self.register_buffer(
            "quadratic_damping", damping_scale * torch.tensor(p.quadratic_damping)
        )
        self.velocity_dt = SUBSTEP_DT * control_steps  # the velocity's substep
        self.register_buffer(
            "step_over_mass", self.velocity_dt / torch.tensor([p.mass, p.mass, p.inertia])
        )
        direction = torch.tensor([math.cos(current_direction), math.sin(current_direction)])
        self.register_buffer("initial_current", current_speed * direction)

    def initial(self, batch_shape: torch.Size, device: torch.device | None = None):
        """Zero velocity, idle thrusters, and the configured current (if any) in the body
        frame: ``(state [*B, 3], belief [*B, belief_dim])``."""
        state, belief = super().initial(batch_shape, device)
        if self.has_current:
            belief[..., 4:6] = self.initial_current.to(belief.device)
        return state, belief

    def prior_step(
        self, state: torch.Tensor, belief: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(state [*B, 3], belief [*B, belief_dim], action [*B, 2] = (left, right))`` ->
        ``(next state, std, next state, next belief)``."""
        current = belief[..., 4:6] if self.has_current else None
        nu, command, thrust, current = self._substeps(
            state, belief[..., 0:2], belief[..., 2:4], current, action,
            self.linear_damping, self.quadratic_damping,
        )
        parts = (command, thrust) if current is None else (command, thrust, current)
        return nu, self.std.expand_as(nu), nu, torch.cat(parts, -1)

    def filter(
        self, x: torch.Tensor, actions: torch.Tensor, keep: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """The filter of :class:`DynamicsModel`, batched over the slice: only the actuator
        (command and thrust, which do not depend on the velocity) runs step by step; each
        prior's velocity substeps start from the observed ``x_{k-1}`` and run for all ``k`` at
        once. Only when the belief is the actuator alone (4 values): a current, whose
        body-frame direction turns with the velocity, or parameters drawn into the belief (the
        randomised slot) filter step by step."""
        if self.belief_dim != 4:
            return super().filter(x, actions, keep)
        batch = keep.shape[0]
        command = thrust = x.new_zeros(batch, 2)
        forces, beliefs = [], []
        for keep_k, action in zip(keep.unsqueeze(-1).unbind(1), actions.unbind(1), strict=True):
            command, thrust = command * keep_k, thrust * keep_k
            force, command, thrust = self._actuate(command, thrust, action * keep_k)
            forces.append(force)
            beliefs.append(torch.cat([command, thrust], -1))
        previous = torch.cat([x.new_zeros(batch, 1, x.shape[-1]), x[:, :-1]], 1)
        previous = previous * keep.unsqueeze(-1)
        nu, _ = self._move(
            previous, torch.stack(forces, 1), None, self.linear_damping, self.quadratic_damping
        )
        std = self.std.expand_as(x)
        outs = (nu, std, x, std, x, torch.stack(beliefs, 1))
        return dict(zip(SEQUENCE_KEYS, outs, strict=True))

    def _substeps(
        self,
        nu: torch.Tensor,
        command: torch.Tensor,
        thrust: torch.Tensor,
        current: torch.Tensor | None,
        action: torch.Tensor,
        linear_damping: torch.Tensor,
        quadratic_damping: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """One agent step: ``(ν, command, thrust, body-frame current (c_u, c_v) or None,
        action)`` after ``self.substeps`` substeps, with damping matrices (diagonals) that broadcast
        against ``ν [*B, 3]`` (``[3]``, or ``[*B, 3]`` for per-trajectory parameters)."""
        forces, command, thrust = self._actuate(command, thrust, action)
        nu, current = self._move(nu, forces, current, linear_damping, quadratic_damping)
        return nu, command, thrust, current

    def _actuate(
        self, command: torch.Tensor, thrust: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The actuator over one agent step with ``action [*B, 2]`` held: the forces of the
        velocity's substeps ``[*B, SUBSTEPS, 3]`` (each the mean over its control_steps
        substeps) and the command and thrust after the step ``[*B, 2]``."""
        commands = held_slew(command, action, self.slew_bounds, self.straight_through)
        thrusts = held_lag(thrust, self.thrust_map(commands), self.lag_weights, self.lag_decay)
        forces = (thrusts @ self.allocation).unflatten(-2, (SUBSTEPS, -1)).mean(-2)
        return forces, commands[..., -1, :], thrusts[..., -1, :]

    def _move(
        self,
        nu: torch.Tensor,
        forces: torch.Tensor,
        current: torch.Tensor | None,
        linear_damping: torch.Tensor,
        quadratic_damping: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Semi-implicit Euler of ``ν [*B, 3]`` under ``forces [*B, SUBSTEPS, 3]``, relative to
        the body-frame current ``[*B, 2]`` (or None), which turns with the body."""
        if current is not None:  # (c_u, c_v, 0): no yaw component
            current = nn.functional.pad(current, (0, 1))
        for force in forces.unbind(-2):
            nu_r = nu if current is None else nu - current
            damping = torch.addcmul(linear_damping, quadratic_damping, nu_r.abs()) * nu_r
            turn = nu[..., 2:] * self.velocity_dt
            nu = self.turn(torch.addcmul(nu, force - damping, self.step_over_mass), turn)
            if current is not None:
                current = self.turn(current, turn)
        return nu, None if current is None else current[..., :2]


class AnalyticHuskyDynamics(AnalyticDynamics):
    """Husky UGV: twist command (forward, angular) scaled to (m/s, rad/s), slew-limited, then a
    first-order lag with τ = ``lag · damping_scale``; the velocity is the lagged twist
    ``(u, 0, r)`` (no lateral slip).

    ``belief [*B, 2]`` = the slewed twist command *minus* the lagged twist (u, r) held in the
    state, so that a zero belief (a slice starting from zero latents) means an actuator in
    steady state at the observed velocity, not a robot commanded to stop. In the simulator's
    terms: command = (u, r) + belief. ``straight_through``: the slew limit's surrogate
    gradient (:func:`held_slew`).
    """

    belief_dim = 2

    def __init__(
        self,
        params: HuskyParams | None = None,
        *,
        damping_scale: float = 1.0,
        std: float = 1e-3,
        straight_through: bool = True,
        control_steps: int = 1,
    ) -> None:
        super().__init__(std, control_steps)
        p = params or HuskyParams()
        self.straight_through = straight_through
        if damping_scale <= 0:
            raise ValueError(f"damping_scale must be > 0, got {damping_scale}")
        self.params = p
        self._alpha = lag_gain(p.lag * damping_scale)
        self.register_buffer("command_scale", torch.tensor([p.max_speed, p.max_yaw_rate]))
        self.register_buffer(
            "max_change", torch.tensor([a * SUBSTEP_DT for a in p.max_accel])
        )
        bounds = slew_bounds(self.max_change, self.substeps)
        self.register_buffer("slew_bounds", bounds, persistent=False)
        # (u, r) -> (u, 0, r)
        self.register_buffer("twist_to_state", torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))

    def prior_step(
        self, state: torch.Tensor, belief: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(state [*B, 3], belief [*B, 2], action [*B, 2] = (forward, angular))`` ->
        ``(next state, std, next state, next belief)``."""
        next_state, offset = self._substeps(state, belief, action, self._alpha)
        return next_state, self.std.expand_as(next_state), next_state, offset

    def _substeps(
        self,
        state: torch.Tensor,
        offset: torch.Tensor,
        action: torch.Tensor,
        alpha: float | torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One agent step: ``(state [*B, 3], command − twist [*B, 2], action)`` -> the next
        ``(state, command − twist)``, with the lag's per-substep gain ``alpha`` (a float, or a
        ``[*B, 1]`` tensor for per-trajectory parameters)."""
        twist = state[..., 0::2]
        target = action * self.command_scale
        commands = held_slew(twist + offset, target, self.slew_bounds, self.straight_through)
        for command in commands.unbind(-2):
            twist = twist.lerp(command, alpha)
        return twist @ self.twist_to_state, command - twist


def analytic_dynamics(robot: str, **overrides) -> DynamicsModel:
    """The analytic dynamics of ``robot`` ("heron" | "husky") with keyword ``overrides`` of its
    class (``params``, ``damping_scale``, ``std``, ``straight_through``, ``control_steps``;
    Heron also ``current_speed``, ``current_direction``). Like the simulator, the current acts on
    the Heron only: the ``current_*`` overrides are dropped for the Husky (one perturbation config
    serves both).
    """
    if robot == "heron":
        return AnalyticHeronDynamics(**overrides)
    if robot == "husky":
        current = {key for key in overrides if key.startswith("current_")}
        return AnalyticHuskyDynamics(
            **{k: v for k, v in overrides.items() if k not in current}
        )
    raise ValueError(f"unknown robot {robot!r}; choose one of ['heron', 'husky']")
