"""Simulator throughput: steps/s of ``env.step`` with random actions, both robots, 64/128/256
beams, with our grid-cached numpy lidar and, in the same run, a lidar that casts each beam with
pymunk's ``segment_query_first`` on the same lake (same episodes, same actions). Prints a
markdown table (best of ``--repeats`` interleaved runs); asserts nothing.

    python tests/bench/bench_env.py [--steps 2000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import pymunk

from envs import EPISODE_STEPS, Lake, Lidar, ShoreFollowingEnv
from envs.robots import build_space
from envs.shore_following import LASER_FOV, LASER_MAX_RANGE, LASER_MIN_RANGE


class PymunkQueryLidar(Lidar):
    """The same scanner, but each beam is one ``space.segment_query_first`` against the shore."""

    def __init__(self, segments: np.ndarray, **kwargs) -> None:
        super().__init__(segments, **kwargs)
        self._space = build_space(segments)
        self._filter = pymunk.ShapeFilter()

    def scan(self, x: float, y: float, yaw: float) -> np.ndarray:
        ends = np.stack([np.cos(self.angles + yaw), np.sin(self.angles + yaw)], axis=1)
        ends = (np.array([x, y]) + self.max_range * ends).tolist()
        ranges = np.full(self.n_beams, self.max_range)
        for beam, end in enumerate(ends):
            hit = self._space.segment_query_first((x, y), end, 0.0, self._filter)
            if hit is not None:
                ranges[beam] = hit.alpha * self.max_range
        return np.clip(ranges, self.min_range, self.max_range).astype(np.float32)

    def measure(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, float]:
        return self.scan(x, y, yaw), self.distance(x, y)


class PymunkLidarEnv(ShoreFollowingEnv):
    """The environment with the per-beam pymunk lidar."""

    def _make_lidar(self, lake: Lake) -> Lidar:
        return PymunkQueryLidar(lake.segments, n_beams=self.n_beams, fov=LASER_FOV,
                                min_range=LASER_MIN_RANGE, max_range=LASER_MAX_RANGE)


def steps_per_second(env: ShoreFollowingEnv, steps: int, seed: int = 0) -> float:
    """Random-action ``env.step`` rate over ``steps`` steps, resetting (untimed) each episode."""
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, 2)).astype(np.float32)
    elapsed = 0.0
    for episode, first in enumerate(range(0, steps, EPISODE_STEPS)):
        env.reset(seed=seed + episode)
        start = time.perf_counter()
        for action in actions[first : first + EPISODE_STEPS]:
            env.step(action)
        elapsed += time.perf_counter() - start
    return steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="timed steps per row and variant")
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    parser.add_argument("--lake", default="evaluation")
    args = parser.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"Python {platform.python_version()}, numpy {np.__version__}, pymunk {pymunk.version}")
    print("| robot | beams | ours (steps/s) | pymunk query (steps/s) | ratio |")
    print("|---|---|---|---|---|")
    for robot in ("heron", "husky"):
        for n_beams in (64, 128, 256):
            kwargs = dict(robot=robot, n_beams=n_beams, lake=args.lake)
            fast, slow = ShoreFollowingEnv(**kwargs), PymunkLidarEnv(**kwargs)
            ours, query = 0.0, 0.0
            for _ in range(args.repeats):  # interleaved, best of: robust to a busy machine
                ours = max(ours, steps_per_second(fast, args.steps))
                query = max(query, steps_per_second(slow, args.steps))
            print(f"| {robot} | {n_beams} | {ours:,.0f} | {query:,.0f} | {ours / query:.1f}x |")


if __name__ == "__main__":
    main()
