"""The laser scanner against an independent brute-force ray caster, and its distance query."""

import numpy as np
import pytest

from envs.lakes import evaluation_lake, random_lake
from envs.lidar import Lidar


def brute_force_ranges(segments: np.ndarray, x: float, y: float, angles: np.ndarray) -> np.ndarray:
    """Nearest hit along each world-frame beam angle against every segment (side test)."""
    d = np.stack([np.cos(angles), np.sin(angles)], axis=1)[:, None, :]  # (B, 1, 2)
    p = segments[None, :, 0] - (x, y)  # (1, S, 2) endpoints relative to the origin
    q = segments[None, :, 1] - (x, y)
    side_p = d[..., 0] * p[..., 1] - d[..., 1] * p[..., 0]  # which side of the beam's line
    side_q = d[..., 0] * q[..., 1] - d[..., 1] * q[..., 0]
    crosses = (side_p * side_q <= 0.0) & (side_p != side_q)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = side_p / (side_p - side_q)
    point = p + lam[..., None] * (q - p)
    along = (point * d).sum(axis=-1)
    return np.where(crosses & (along >= 0.0), along, np.inf).min(axis=1)


def brute_force_distance(segments: np.ndarray, point: np.ndarray) -> float:
    """Distance to the nearest segment, by projecting onto each one."""
    a, b = segments[:, 0], segments[:, 1]
    lam = np.clip(((point - a) * (b - a)).sum(1) / ((b - a) ** 2).sum(1), 0.0, 1.0)
    return float(np.hypot(*(a + lam[:, None] * (b - a) - point).T).min())


def random_water_poses(lake, rng: np.random.Generator, n: int) -> np.ndarray:
    """n poses (x, y, yaw) uniformly on the water of a lake."""
    points = rng.uniform(lake.shore.min(axis=0), lake.shore.max(axis=0), size=(20 * n, 2))
    points = points[lake.contains(points)][:n]
    return np.column_stack([points, rng.uniform(-np.pi, np.pi, len(points))])


LAKES = [evaluation_lake()] + [random_lake(seed) for seed in range(4)]


@pytest.mark.parametrize("lake", LAKES, ids=lambda lake: lake.name)
def test_scan_matches_brute_force(lake):
    lidar = Lidar(lake.segments)
    rng = np.random.default_rng(len(lake.shore))
    # uniform water poses, plus poses near the shore where beams graze neighbouring segments
    near = [lake.spawn_pose(rng, lateral) for lateral in rng.uniform(-9.8, 3.0, 15)]
    poses = np.concatenate([random_water_poses(lake, rng, 25), near])
    for x, y, yaw in poses:
        ranges = lidar.scan(x, y, yaw)
        expected = np.clip(brute_force_ranges(lake.segments, x, y, lidar.angles + yaw), 0.3, 20.0)
        assert ranges.shape == (256,) and ranges.dtype == np.float32
        assert ranges.min() >= 0.3 and ranges.max() <= 20.0
        np.testing.assert_allclose(ranges, expected, atol=1e-4, rtol=0)


@pytest.mark.parametrize("lake", LAKES[:3], ids=lambda lake: lake.name)
def test_distance_matches_brute_force(lake):
    lidar = Lidar(lake.segments)
    rng = np.random.default_rng(1)
    lo, hi = lake.shore.min(axis=0), lake.shore.max(axis=0)
    # water, land, and far outside the cached grid
    points = np.concatenate([rng.uniform(lo, hi, (60, 2)), rng.uniform(lo - 80, hi + 80, (20, 2))])
    for point in points:
        expected = brute_force_distance(lake.segments, point)
        assert lidar.distance(*point) == pytest.approx(expected, abs=1e-9)
        yaw = rng.uniform(-np.pi, np.pi)
        _, distance = lidar.measure(*point, yaw)  # the one-pass distance (scan: test above)
        assert distance == pytest.approx(expected, abs=1e-9)


def wall(x: float, half_length: float = 50.0) -> np.ndarray:
    """A straight wall at x from y = -half_length to +half_length, in 1 m segments."""
    y = np.arange(-half_length, half_length + 1.0)
    points = np.stack([np.full_like(y, x), y], axis=1)
    return np.stack([points[:-1], points[1:]], axis=1)


def test_beam_angles_are_body_frame_left_positive():
    lidar = Lidar(wall(5.0))
    assert lidar.angles.shape == (256,)
    assert lidar.angles[0] == pytest.approx(-np.deg2rad(127.5))
    assert lidar.angles[-1] == pytest.approx(np.deg2rad(127.5))
    ahead = np.abs(lidar.angles) < np.deg2rad(60)
    np.testing.assert_allclose(lidar.scan(0, 0, 0)[ahead], 5 / np.cos(lidar.angles[ahead]), 1e-5)
    # facing +y the wall (at +x) is on the right: negative beam angles see it
    ranges = lidar.scan(0.0, 0.0, np.pi / 2)
    right = (lidar.angles < -np.deg2rad(30)) & (lidar.angles > -np.deg2rad(120))
    np.testing.assert_allclose(ranges[right], 5 / np.cos(lidar.angles[right] + np.pi / 2), 1e-5)
    assert (ranges[lidar.angles > 0] == 20.0).all()
    # facing away, 3 m from a wall of one long segment: the outer beams see it behind, the
    # segment subtends an angle across the robot's back (±180°)
    ranges = Lidar(np.array([[[5.0, -50.0], [5.0, 50.0]]])).scan(2.0, 0.0, np.pi)
    back = np.abs(lidar.angles) > np.deg2rad(100)
    np.testing.assert_allclose(ranges[back], -3 / np.cos(lidar.angles[back]), 1e-5)
    assert (ranges[np.abs(lidar.angles) < np.deg2rad(90)] == 20.0).all()


def test_ranges_are_clipped_and_no_return_reads_max_range():
    lidar = Lidar(wall(5.0))
    assert (lidar.scan(-30.0, 0.0, 0.0) == 20.0).all()  # wall 35 m ahead: out of range
    assert (lidar.scan(4.9, 0.0, 0.0) >= 0.3).all()
    assert lidar.scan(4.9, 0.0, 0.0)[128] == pytest.approx(0.3)
    assert lidar.distance(-30.0, 0.0) == pytest.approx(35.0)  # beyond the cache radius


def test_rejects_bad_arguments():
    with pytest.raises(ValueError, match="shape"):
        Lidar(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="min_range"):
        Lidar(wall(5.0), min_range=5.0, max_range=1.0)


def test_the_scan_of_the_mirrored_lake_is_the_scan_reversed():
    """What ``physdreamer.runs.replay.mirror_slices`` relies on: the beams are symmetric about
    forward, so mirroring the world (y -> -y) reverses the beams' order."""
    lake = evaluation_lake()
    segments, mirror = lake.segments, lake.segments * np.array([1.0, -1.0])
    x, y, yaw = lake.spawn_pose(np.random.default_rng(0), 0.0)  # on the follow line
    scan = Lidar(segments).scan(x, y, yaw)
    assert scan.min() < 15.0 and np.abs(scan - scan[::-1]).max() > 1.0  # near the shore, lopsided
    np.testing.assert_allclose(Lidar(mirror).scan(x, -y, -yaw), scan[::-1], atol=1e-4)
