"""The shore-following task as a Gymnasium environment (docs/design.md §3).

The robot (Heron or Husky) must keep ``target_distance`` (10 m) from the shore of a lake while
driving forward at its target speed. Observation: ``laser`` (n_beams,) ranges in m and
``proprio`` (3,) = (u, v, r) body-frame velocity over ground; action (2,) in [−1, 1]. Reward
``r = r_distance + r_velocity`` (max 3.5). No termination: a collision with the shore is reported
in ``info["collision"]`` and the contact stops the robot; episodes end by truncation
(``max_episode_steps`` = 500 when made through the registered ids).
"""

from __future__ import annotations

import math
from numbers import Integral
from typing import Any

import gymnasium as gym
import numpy as np

from envs.lakes import Lake, evaluation_lake, held_out_lake, peninsula_lake, random_lake
from envs.lidar import DEFAULT_FOV, Lidar
from envs.params import ROBOTS, Perturbation
from envs.render import LakeRenderer
from envs.robots import Robot, make_robot

LASER_FOV = DEFAULT_FOV
LASER_MIN_RANGE = 0.3  # m
LASER_MAX_RANGE = 20.0  # m
PROPRIO_LIMIT = 5.0  # |u|, |v|, |r| bound of the observation space
DISTANCE_REWARD_FLOOR = -20.0
TARGET_DISTANCE = 10.0  # m, the default ``target_distance``
REVERSING_SPEED = -0.25  # m/s; below it the velocity reward is REVERSING_REWARD
REVERSING_REWARD = -0.625
LAKE_KINDS = ("random", "evaluation", "held_out")


def distance_reward(distance: float, target_distance: float) -> float:
    """``max(−20, 2.5 (1 − 0.5 e²))`` with ``e = |d* − d|``."""
    error = target_distance - distance
    return max(DISTANCE_REWARD_FLOOR, 2.5 * (1.0 - 0.5 * error * error))


def velocity_reward(forward_speed: float, target_speed: float) -> float:
    """``1 − |v* − u| / v*`` for ``u > −0.25`` m/s, −0.625 when reversing faster."""
    if forward_speed <= REVERSING_SPEED:
        return REVERSING_REWARD
    return 1.0 - abs(target_speed - forward_speed) / target_speed


def check_action(action: Any) -> tuple[float, float]:
    """The action as two floats clipped to [−1, 1]; ValueError on a wrong shape, NaN or ±inf."""
    array = np.asarray(action, dtype=np.float64)
    if array.shape != (2,):
        raise ValueError(f"action must have shape (2,), got shape {array.shape}")
    if not np.isfinite(array).all():
        problem = "NaN" if np.isnan(array).any() else "inf"
        raise ValueError(f"action contains {problem}: {array.tolist()}")
    a0, a1 = array.tolist()
    return min(max(a0, -1.0), 1.0), min(max(a1, -1.0), 1.0)


def _require(condition: bool, name: str, requirement: str, value: Any) -> None:
    if not condition:
        raise ValueError(f"{name} must be {requirement}, got {value!r}")


class ShoreFollowingEnv(gym.Env):
    """Shore following on a lake with a Heron USV or a Husky UGV.

    ``lake``: "random" (a new random lake per episode drawn from the env's RNG, or the fixed
    ``random_lake(lake_seed)`` when ``lake_seed`` is given), "evaluation" (the hairpin lake),
    "held_out" (``held_out_lake(lake_seed or 0)``), or a ``Lake``. With ``peninsula_share`` > 0
    that share of the random lakes per episode is a :func:`envs.lakes.peninsula_lake` (a wedge
    peninsula whose tip the follow line turns round). Perturbations act on the Heron;
    for the Husky ``damping_scale`` scales its velocity lag. ``current_direction`` (rad, world
    frame) None draws it per episode. Spawn on the follow line, uniform ±``spawn_lateral`` m,
    at a uniformly random arc position, or ``spawn_before_turn`` m of line before the lake's
    sharpest turn (e.g. the evaluation lake's hairpin), heading along the line with the shore
    on the right; ``spawn_reversed_share`` of the episodes head the other way (shore on the
    left; the reward is the same both ways).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 12}

    def __init__(
        self,
        robot: str = "heron",
        n_beams: int = 256,
        lake: str | Lake = "random",
        lake_seed: int | None = None,
        peninsula_share: float = 0.0,
        target_distance: float = TARGET_DISTANCE,
        target_speed: float | None = None,
        damping_scale: float = 1.0,
        current_speed: float = 0.0,
        current_direction: float | None = 0.0,
        proprio_noise: float = 0.0,
        laser_noise: float = 0.0,
        laser_dropout: float = 0.0,
        spawn_lateral: float = 3.0,
        spawn_before_turn: float | None = None,
        spawn_reversed_share: float = 0.0,
        render_mode: str | None = None,
    ) -> None:
        _require(robot in ROBOTS, "robot", f"one of {sorted(ROBOTS)}", robot)
        _require(isinstance(n_beams, Integral) and n_beams >= 2, "n_beams", "an int >= 2", n_beams)
        _require(isinstance(lake, Lake) or lake in LAKE_KINDS, "lake", f"a Lake or one of "
                 f"{LAKE_KINDS}", lake)
        _require(lake_seed is None or (isinstance(lake_seed, Integral) and lake_seed >= 0),
                 "lake_seed", "None or an int >= 0", lake_seed)
        _require(lake_seed is None or lake in ("random", "held_out"), "lake_seed",
                 "None unless lake is 'random' or 'held_out'", lake_seed)
        _require(0.0 <= peninsula_share <= 1.0, "peninsula_share", "in [0, 1]", peninsula_share)
        _require(peninsula_share == 0.0 or (lake == "random" and lake_seed is None),
                 "peninsula_share", "0 unless lake is 'random' with no lake_seed", peninsula_share)
        _require(0 < target_distance < LASER_MAX_RANGE, "target_distance",
                 f"in (0, {LASER_MAX_RANGE}) m", target_distance)
        _require(target_speed is None or target_speed > 0, "target_speed", "None or > 0",
                 target_speed)
        _require(current_direction is None or math.isfinite(current_direction),
                 "current_direction", "None or a finite angle in rad", current_direction)
        _require(math.isfinite(spawn_lateral) and spawn_lateral >= 0, "spawn_lateral",
                 "finite and >= 0", spawn_lateral)
        _require(spawn_before_turn is None or math.isfinite(spawn_before_turn),
                 "spawn_before_turn", "None or a finite distance in m", spawn_before_turn)
        _require(0.0 <= spawn_reversed_share <= 1.0, "spawn_reversed_share", "in [0, 1]",
                 spawn_reversed_share)
        _require(render_mode in (None, *self.metadata["render_modes"]), "render_mode",
                 f"None or one of {self.metadata['render_modes']}", render_mode)
        self.perturbation = Perturbation(
            damping_scale=damping_scale,
            current_speed=current_speed,
            current_direction=current_direction,
            proprio_noise=proprio_noise,
            laser_noise=laser_noise,
            laser_dropout=laser_dropout,
        )
        self.robot_name = robot
        self.params = ROBOTS[robot]()
        self.n_beams = int(n_beams)
        self.target_distance = float(target_distance)
        self.target_speed = float(target_speed or self.params.target_speed)
        self.spawn_lateral = float(spawn_lateral)
        self.spawn_before_turn = spawn_before_turn
        self.spawn_reversed_share = float(spawn_reversed_share)
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Dict(
            laser=gym.spaces.Box(0.0, LASER_MAX_RANGE, (n_beams,), np.float32),
            proprio=gym.spaces.Box(-PROPRIO_LIMIT, PROPRIO_LIMIT, (3,), np.float32),
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._fixed_lake = self._fixed_lake_of(lake, lake_seed)
        self.peninsula_share = float(peninsula_share)
        self.lake: Lake | None = None
        self.lidar: Lidar | None = None
        self.robot: Robot | None = None
        self.current = np.zeros(2, dtype=np.float32)  # world-frame water current, m/s
        self._renderer: LakeRenderer | None = None
        self._trail: list[tuple[float, float]] = []
        self._laser = np.zeros(n_beams, dtype=np.float32)

    def _fixed_lake_of(self, lake: str | Lake, lake_seed: int | None) -> Lake | None:
        """The lake of every episode, or None for a new random lake per episode."""
        if isinstance(lake, Lake):
            return lake
        if lake == "evaluation":
            return evaluation_lake(self.target_distance)
        if lake == "held_out":
            return held_out_lake(int(lake_seed or 0), target_distance=self.target_distance)
        if lake_seed is not None:
            return random_lake(int(lake_seed), target_distance=self.target_distance)
        return None

    def _make_lidar(self, lake: Lake) -> Lidar:
        """The laser scanner of ``lake`` (built once per lake)."""
        return Lidar(
            lake.segments,
            n_beams=self.n_beams,
            fov=LASER_FOV,
            min_range=LASER_MIN_RANGE,
            max_range=LASER_MAX_RANGE,
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        rng = self.np_random
        lake = self._fixed_lake
        if lake is None:
            lake_seed = int(rng.integers(2**31 - 1))
            peninsula = self.peninsula_share > 0.0 and rng.random() < self.peninsula_share
            draw = peninsula_lake if peninsula else random_lake
            lake = draw(lake_seed, target_distance=self.target_distance)
        if lake is not self.lake:
            self.lake, self.lidar, self._renderer = lake, self._make_lidar(lake), None
        p = self.perturbation
        direction = p.current_direction
        if direction is None:
            direction = float(rng.uniform(-math.pi, math.pi))
        self.current = np.array(
            [p.current_speed * math.cos(direction), p.current_speed * math.sin(direction)],
            dtype=np.float32,
        )
        lateral = float(rng.uniform(-self.spawn_lateral, self.spawn_lateral))
        arc = None
        if self.spawn_before_turn is not None:
            arc = lake.sharpest_turn_arc - self.spawn_before_turn
        x, y, yaw = lake.spawn_pose(rng, lateral, arc)
        if self.spawn_reversed_share > 0.0 and rng.random() < self.spawn_reversed_share:
            yaw = math.remainder(yaw + math.pi, 2 * math.pi)
        pose = (x, y, yaw)
        self.robot = make_robot(
            self.robot_name, lake.segments, pose, p.damping_scale, tuple(self.current.tolist())
        )
        self._trail = [pose[:2]] if self.render_mode else []
        return self._observe(collision=False)

    def step(
        self, action: Any
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self.robot is None:
            raise RuntimeError("call reset() before step()")
        collision = self.robot.step(*check_action(action))
        obs, info = self._observe(collision)
        reward = float(info["reward_distance"]) + float(info["reward_velocity"])
        if self.render_mode:
            self._trail.append(self.robot.pose[:2])
        return obs, reward, False, False, info

    def _observe(self, collision: bool) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Observation and info of the current state (rewards from the true state)."""
        x, y, yaw = self.robot.pose
        velocity = self.robot.body_velocity
        ranges, distance = self.lidar.measure(x, y, yaw)
        self._laser = self._noisy_laser(ranges)
        proprio = np.asarray(velocity, dtype=np.float32)
        if self.perturbation.proprio_noise > 0:
            proprio += self.np_random.normal(0.0, self.perturbation.proprio_noise, 3)
        obs = {"laser": self._laser, "proprio": np.clip(proprio, -PROPRIO_LIMIT, PROPRIO_LIMIT)}
        info = {
            "reward_distance": np.float32(distance_reward(distance, self.target_distance)),
            "reward_velocity": np.float32(velocity_reward(velocity[0], self.target_speed)),
            "distance": np.float32(distance),
            "pose": np.array([x, y, yaw], dtype=np.float32),
            "collision": np.float32(collision),
            "current": self.current.copy(),
        }
        return obs, info

    def _noisy_laser(self, ranges: np.ndarray) -> np.ndarray:
        """Gaussian range noise, clipped to the scanner's range, then drop-outs at max range."""
        p = self.perturbation
        if p.laser_noise > 0:
            ranges += self.np_random.normal(0.0, p.laser_noise, ranges.shape).astype(np.float32)
            np.clip(ranges, LASER_MIN_RANGE, LASER_MAX_RANGE, out=ranges)
        if p.laser_dropout > 0:
            ranges[self.np_random.random(ranges.shape) < p.laser_dropout] = LASER_MAX_RANGE
        return ranges

    def render(self) -> np.ndarray | None:
        """The current frame (H, W, 3) uint8 when ``render_mode="rgb_array"``, else None."""
        if self.render_mode is None or self.robot is None:
            return None
        if self._renderer is None:
            self._renderer = LakeRenderer(self.lake)
        x, y, yaw = self.robot.pose
        beams = self.lidar.angles[self._laser < LASER_MAX_RANGE] + yaw
        ranges = self._laser[self._laser < LASER_MAX_RANGE]
        hits = np.stack([x + ranges * np.cos(beams), y + ranges * np.sin(beams)], axis=1)
        size = (self.params.length, self.params.width)
        return self._renderer.draw(np.array([x, y, yaw]), size, np.array(self._trail), hits)
