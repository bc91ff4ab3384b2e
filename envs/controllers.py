"""Scripted reactive shore-following controllers: they read only the laser and the proprio.

Guidance (both robots): the nearest laser return on the shore side (beams from the back on that
side up to ``front_margin`` past the bow) gives the distance ``d`` to the shore and its bearing
``β``; with the shore on the right, ``χ = β + π/2`` is the heading towards the shore (0 when
parallel). The commanded heading towards the shore is ``χ* = clip(k_d (d − d*), ±χ_max)`` and the
yaw-rate command ``ω* = k_χ (χ − χ*)`` (positive = turn away from a right-hand shore).
Speed: PI on the forward velocity u towards v*, around a feed-forward command.
Heron: (common, differential) thrust commands → (left, right) = (common − diff, common + diff),
with ``diff`` a P loop on the yaw-rate error. Husky: (forward, angular) = (speed, ω*) normalised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from envs.params import CONTROL_DT, HeronParams, HuskyParams


@dataclass(frozen=True)
class ControllerGains:
    """Gains of the scripted controller; distances in m, angles in rad, speeds in m/s."""

    distance: float = 0.2  # k_d, rad of heading per m of distance error
    max_heading: float = 0.8  # χ_max, rad
    heading: float = 2.0  # k_χ, rad/s of yaw rate per rad of heading error
    max_yaw_rate: float = 1.5  # rad/s, |ω*| bound
    speed_feedforward: float = 0.4  # command at the target speed
    speed_p: float = 0.5  # command per m/s of speed error
    speed_i: float = 0.3  # command per m of integrated speed error
    speed_windup: float = 2.0  # m, bound of the integrated speed error
    yaw_rate_p: float = 3.0  # command per rad/s of yaw-rate error (Heron differential, Husky)
    front_margin: float = math.radians(40)  # beams up to this angle past the bow (shore side)


MIN_DRIFT_SPEED = 0.5  # m/s, forward speed below which the drift angle atan2(v, u) is damped
HERON_GAINS = ControllerGains()
HUSKY_GAINS = ControllerGains(
    distance=0.3, heading=3.0, speed_feedforward=0.8, speed_p=0.3, speed_i=0.2, yaw_rate_p=0.0
)


def clip(x: float, bound: float) -> float:
    """x clipped to [−bound, bound]."""
    return min(max(x, -bound), bound)


class ShoreFollowingController:
    """PD heading / PI speed shore follower for ``robot`` ("heron" | "husky").

    ``angles`` (n_beams,) are the beam bearings (rad, 0 = forward, left +); ``shore_side`` is
    "right" or "left". Call ``reset()`` at each episode start and ``act(laser, proprio)`` each
    step: laser (n_beams,) ranges in m, proprio (3,) = (u, v, r) → action (2,) float32 in [−1, 1].
    """

    def __init__(
        self,
        robot: str,
        angles: np.ndarray,
        target_distance: float = 10.0,
        target_speed: float | None = None,
        shore_side: str = "right",
        gains: ControllerGains | None = None,
    ) -> None:
        if robot not in ("heron", "husky"):
            raise ValueError(f"robot must be 'heron' or 'husky', got {robot!r}")
        if shore_side not in ("right", "left"):
            raise ValueError(f"shore_side must be 'right' or 'left', got {shore_side!r}")
        self.robot = robot
        self.params = HeronParams() if robot == "heron" else HuskyParams()
        self.gains = gains or (HERON_GAINS if robot == "heron" else HUSKY_GAINS)
        self.target_distance = target_distance
        self.target_speed = target_speed or self.params.target_speed
        # mirror a left-hand shore so that the law is written once for a right-hand shore
        self._mirror = 1.0 if shore_side == "right" else -1.0
        bearings = np.asarray(angles, dtype=float) * self._mirror  # right of the bow < 0
        self._shore_beams = np.flatnonzero(bearings <= self.gains.front_margin)
        self._shore_bearings = bearings[self._shore_beams]
        self._speed_integral = 0.0

    def reset(self) -> None:
        """Clear the speed integrator."""
        self._speed_integral = 0.0

    def yaw_rate_command(self, laser: np.ndarray, drift: float = 0.0) -> float:
        """ω* (rad/s, positive = away from the shore) from the nearest shore-side return;
        ``drift`` = atan2(v, u) (mirrored) turns the heading error into a course error."""
        g = self.gains
        ranges = laser[self._shore_beams]
        nearest = int(np.argmin(ranges))
        towards_shore = self._shore_bearings[nearest] + math.pi / 2 - drift
        wanted = clip(g.distance * (ranges[nearest] - self.target_distance), g.max_heading)
        return clip(g.heading * (towards_shore - wanted), g.max_yaw_rate)

    def speed_command(self, forward_speed: float) -> float:
        """Normalised forward effort from the PI speed loop (anti-windup by clipping)."""
        g = self.gains
        error = self.target_speed - forward_speed
        self._speed_integral = clip(self._speed_integral + error * CONTROL_DT, g.speed_windup)
        scale = self.target_speed / self.params.target_speed
        return g.speed_feedforward * scale + g.speed_p * error + g.speed_i * self._speed_integral

    def act(self, laser: np.ndarray, proprio: np.ndarray) -> np.ndarray:
        """The action (2,) float32 for one observation."""
        u, v, r = (float(x) for x in proprio)
        drift = self._mirror * math.atan2(v, max(u, MIN_DRIFT_SPEED))
        yaw_rate = self._mirror * self.yaw_rate_command(np.asarray(laser), drift)  # left +
        forward = self.speed_command(u)
        turn = self.gains.yaw_rate_p * (yaw_rate - r)
        if self.robot == "heron":
            action = (forward - turn, forward + turn)
        else:
            action = (forward, (yaw_rate + turn) / self.params.max_yaw_rate)
        return np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)
