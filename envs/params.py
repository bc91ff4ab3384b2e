"""The robots' physical parameters: the one source of truth for the simulator and the agent's
analytic dynamics (``physdreamer.agent.dynamics.analytic``). Values from docs/design.md §3."""

from __future__ import annotations

import math
from dataclasses import dataclass

CONTROL_DT = 1.0 / 12.0  # s, one agent step
SUBSTEPS = 5  # physics substeps per control step
SUBSTEP_DT = CONTROL_DT / SUBSTEPS  # 1/60 s
# The substep integrates damping explicitly: the Heron's yaw rate diverges once
# SUBSTEP_DT * N_r * damping_scale / I_z > 2, i.e. damping_scale > ~200.
MAX_DAMPING_SCALE = 50.0


@dataclass(frozen=True)
class HeronParams:
    """Clearpath Heron USV, Fossen 3-DOF relative to the water (no added mass)."""

    mass: float = 28.0  # kg
    inertia: float = 10.0  # kg m^2 (I_z)
    linear_damping: tuple[float, float, float] = (16.45, 15.80, 6.0)  # X_u, Y_v, N_r
    quadratic_damping: tuple[float, float, float] = (2.942, 2.762, 5.0)  # X_uu, Y_vv, N_rr
    thruster_x: float = -0.53  # m, both thrusters
    thruster_y: float = 0.378  # m, +-y
    # piecewise-linear command -> thrust (N) map
    thrust_cmd: tuple[float, ...] = (-1.0, -0.8, -0.6, -0.4, -0.2, 0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
    thrust_newton: tuple[float, ...] = (
        -19.88, -16.52, -12.6, -5.6, -1.4, 0.0, 2.24, 9.52, 21.28, 28.0, 33.6,
    )
    thrust_lag: float = 0.05  # s, first-order lag of the thrust
    slew_per_substep: float = 0.2  # command change per 1/60 s
    length: float = 1.35  # m, hull footprint (collision box)
    width: float = 0.98  # m
    target_speed: float = 1.0  # m/s, v* of the velocity reward


@dataclass(frozen=True)
class HuskyParams:
    """Clearpath Husky UGV: slew-limited twist command, then a first-order lag; no slip."""

    mass: float = 56.6  # kg
    length: float = 0.99  # m
    width: float = 0.67  # m
    max_speed: float = 1.0  # m/s at command 1
    max_yaw_rate: float = 2.0  # rad/s at command 1
    max_accel: tuple[float, float] = (3.0, 6.0)  # m/s^2, rad/s^2 (command slew)
    lag: float = 0.1  # s, first-order velocity lag (scaled by damping_scale)
    target_speed: float = 0.8  # m/s, v* of the velocity reward


ROBOTS: dict[str, type] = {"heron": HeronParams, "husky": HuskyParams}


@dataclass(frozen=True)
class Perturbation:
    """What differs from the nominal task (docs/design.md §3). Acts on the Heron; for the Husky,
    ``damping_scale`` scales its lag."""

    damping_scale: float = 1.0
    current_speed: float = 0.0  # m/s
    current_direction: float | None = 0.0  # rad in the world frame; None = random per episode
    proprio_noise: float = 0.0  # sigma of Gaussian noise on (u, v, r)
    laser_noise: float = 0.0  # sigma (m) of Gaussian range noise
    laser_dropout: float = 0.0  # probability that a beam returns max range

    def __post_init__(self) -> None:
        for name in ("damping_scale", "current_speed", "proprio_noise", "laser_noise",
                     "laser_dropout"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")
        if not 0 < self.damping_scale <= MAX_DAMPING_SCALE:
            raise ValueError(
                f"damping_scale must be in (0, {MAX_DAMPING_SCALE:g}], got {self.damping_scale} "
                f"(the explicit 1/{round(1 / SUBSTEP_DT)} s physics substep diverges above ~200)"
            )
        for name in ("current_speed", "proprio_noise", "laser_noise"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.laser_dropout < 1.0:
            raise ValueError(f"laser_dropout must be in [0, 1), got {self.laser_dropout}")


