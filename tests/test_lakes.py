"""Lakes: procedural shapes, the trimmed follow line, validation and spawning."""

import numpy as np
import pytest

from envs.lakes import (
    Lake,
    evaluation_lake,
    follow_line,
    held_out_lake,
    peninsula_lake,
    random_lake,
    unfollowed_fraction,
    validate_lake,
)
from envs.lidar import Lidar


def distance_to_shore(points: np.ndarray, shore: np.ndarray) -> np.ndarray:
    """Brute-force distance of points (M, 2) to the closed polygon (N, 2)."""
    a, b = shore, np.roll(shore, -1, axis=0)
    rel = points[:, None] - a[None]
    lam = np.clip((rel * (b - a)).sum(-1) / ((b - a) ** 2).sum(-1), 0.0, 1.0)
    return np.hypot(*np.moveaxis(rel - lam[..., None] * (b - a), -1, 0)).min(axis=1)


def along_closed(line: np.ndarray, step: float) -> np.ndarray:
    """Points every ~step m along a closed polyline (M, 2)."""
    closed = np.concatenate([line, line[:1]])
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(closed, axis=0).T))])
    at = np.arange(0.0, arc[-1], step)
    return np.stack([np.interp(at, arc, closed[:, 0]), np.interp(at, arc, closed[:, 1])], 1)


def headings(line: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unwrapped heading of each segment of a closed polyline and the arc at its start."""
    edge = np.roll(line, -1, axis=0) - line
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*edge.T))[:-1]])
    return np.unwrap(np.arctan2(edge[:, 1], edge[:, 0])), arc


def two_laps(lake: Lake) -> tuple[np.ndarray, np.ndarray]:
    """The follow line's unwrapped heading and arc over two laps, so windows wrap round."""
    heading, arc = headings(lake.follow_line)
    lap = np.concatenate([heading, heading + heading[-1] - heading[0]])
    return lap, np.concatenate([arc, arc + lake.follow_length])


def clockwise_turn(lake: Lake, span: float = 60.0) -> float:
    """The most the follow line turns clockwise (degrees, round a peninsula's tip) within
    ``span`` m of arc."""
    lap, arcs = two_laps(lake)
    n = len(lake.follow_line)
    end = np.searchsorted(arcs, arcs[:n] + span)
    return float(np.degrees(max(lap[k] - lap[k : end[k]].min() for k in range(n))))


def circle(radius: float, n: int) -> np.ndarray:
    theta = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return radius * np.stack([np.cos(theta), np.sin(theta)], axis=1)


def square(side: float) -> np.ndarray:
    """Counter-clockwise square with 1 m segments, centred at the origin."""
    s = np.arange(-side / 2, side / 2)
    h = np.full_like(s, side / 2)
    return np.concatenate([np.stack(p, 1) for p in ((s, -h), (h, s), (-s, h), (-h, -s))])


def test_random_lakes_are_valid_and_follow_line_within_band():
    for seed in range(200):
        lake = random_lake(seed)
        validate_lake(lake)
        assert 35.0 <= np.hypot(*lake.shore.T).mean() <= 65.0
        spacing = np.hypot(*(np.roll(lake.shore, -1, axis=0) - lake.shore).T)
        assert np.abs(spacing - 1.0).max() < 0.1
        error = distance_to_shore(along_closed(lake.follow_line, 0.25), lake.shore) - 10.0
        assert np.abs(error).max() <= 0.5, (seed, np.abs(error).max())
        assert lake.contains(lake.follow_line).all()


def test_lakes_are_deterministic_and_streams_disjoint():
    a, b = random_lake(7), random_lake(7)
    np.testing.assert_array_equal(a.shore, b.shore)
    np.testing.assert_array_equal(a.follow_line, b.follow_line)
    assert a.shore.shape != random_lake(8).shore.shape or not np.allclose(
        a.shore, random_lake(8).shore
    )
    held = held_out_lake(7)
    validate_lake(held)
    assert held.shore.shape != a.shore.shape or not np.allclose(held.shore, a.shore)
    np.testing.assert_array_equal(held.shore, held_out_lake(7).shore)


def test_target_distance_is_respected():
    lake = random_lake(3, target_distance=6.0)
    validate_lake(lake, target_distance=6.0)
    error = distance_to_shore(along_closed(lake.follow_line, 0.25), lake.shore) - 6.0
    assert np.abs(error).max() <= 0.5


def test_evaluation_lake_has_a_followable_hairpin():
    lake = evaluation_lake()
    validate_lake(lake)
    heading, arc = headings(lake.follow_line)
    total = heading[-1] - heading[0]
    assert total == pytest.approx(2 * np.pi, abs=0.5)  # one counter-clockwise lap
    # within 60 m of arc the line turns clockwise (around the peninsula tip) by more than 150°
    assert clockwise_turn(lake) > 150.0
    # curvature radius, as arc / |turn| over 3 m windows, at least 3 m everywhere
    lap, arcs = two_laps(lake)
    end = np.searchsorted(arcs, arc + 3.0)
    turn = np.abs(lap[end] - lap[: len(arc)])
    assert (3.0 / np.maximum(turn, 1e-12)).min() >= 3.0


def test_peninsula_lakes_are_valid_and_turn_hairpins_the_star_lakes_do_not():
    turns = []
    for seed in range(40):
        lake = peninsula_lake(seed)
        validate_lake(lake)
        error = distance_to_shore(along_closed(lake.follow_line, 0.25), lake.shore) - 10.0
        assert np.abs(error).max() <= 0.5, (seed, np.abs(error).max())
        turns.append(clockwise_turn(lake))
    np.testing.assert_array_equal(peninsula_lake(3).shore, peninsula_lake(3).shore)
    star = max(clockwise_turn(random_lake(seed)) for seed in range(40))
    assert clockwise_turn(evaluation_lake()) > 150.0 > star
    assert np.mean(np.array(turns) > 150.0) >= 0.2  # hairpins like the evaluation lake's
    assert np.median(turns) > star


def test_sharpest_turn_of_the_evaluation_lake_is_its_hairpin():
    lake = evaluation_lake()
    heading, arc = headings(lake.follow_line)
    at = lake.sharpest_turn_arc
    near = np.abs(arc - at) <= 10.0
    # within 10 m either side of it the line turns clockwise, around the tip, by more than 90°
    assert np.degrees(heading[near].max() - heading[near].min()) > 90.0
    assert np.degrees(heading[near][0] - heading[near][-1]) > 90.0
    rng = np.random.default_rng(0)
    x, y, _ = lake.spawn_pose(rng, 0.0, at)
    assert (x, y) == pytest.approx(lake.spawn_pose(rng, 0.0, at + lake.follow_length)[:2])
    assert distance_to_shore(np.array([[x, y]]), lake.shore)[0] == pytest.approx(10.0, abs=0.5)


def test_follow_line_of_a_circle_is_the_inner_circle():
    line = follow_line(circle(40.0, 251), 10.0)
    np.testing.assert_allclose(np.hypot(*line.T), 40.0 - 10.0 / np.cos(np.pi / 251), rtol=1e-12)


def test_follow_line_trims_the_loops_of_a_squares_corners():
    shore = square(100.0)
    line = follow_line(shore, 10.0)
    # the inner square of side 80, corners exact: the four offset loops are cut away
    assert np.abs(line).max() == pytest.approx(40.0, abs=1e-9)
    np.testing.assert_allclose(distance_to_shore(line, shore), 10.0, atol=1e-9)
    x, y = line.T
    area = 0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
    assert area == pytest.approx(80.0**2, rel=1e-9)
    # the shore within ~6.8 m of each corner is farther than 10.5 m from the line
    lake = Lake(shore, line, "square")
    unfollowed = 8 * (10.0 - np.sqrt(10.5**2 - 10.0**2)) / 400.0
    assert unfollowed_fraction(lake, 10.0) == pytest.approx(unfollowed, abs=0.01)
    validate_lake(lake)


def test_validate_rejects_bad_lakes():
    shore = circle(40.0, 251)
    good = follow_line(shore, 10.0)
    cases = {
        "counter-clockwise": Lake(shore[::-1], good[::-1], "clockwise"),
        "follow line distance": Lake(shore, follow_line(shore, 12.0), "offset 12"),
        "size": Lake(circle(15.0, 94), follow_line(circle(15.0, 94), 10.0), "pond"),
        "shore spacing": Lake(circle(40.0, 60), good, "coarse"),
    }
    for check, lake in cases.items():
        with pytest.raises(ValueError, match=check):
            validate_lake(lake)


def polar_shore(radius: np.ndarray) -> np.ndarray:
    """Shore r(θ) for radii at evenly spaced angles, resampled at ~1 m, counter-clockwise."""
    theta = np.linspace(0.0, 2.0 * np.pi, len(radius), endpoint=False)
    closed = radius[:, None] * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    closed = np.concatenate([closed, closed[:1]])
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(closed, axis=0).T))])
    at = np.linspace(0.0, arc[-1], int(arc[-1]), endpoint=False)
    return np.stack([np.interp(at, arc, closed[:, 0]), np.interp(at, arc, closed[:, 1])], 1)


def test_validate_rejects_a_narrow_lake():
    """Two 50 m lobes joined by a 12 m wide neck: the banks' offset lines cross in the neck,
    and no single follow line can serve both lobes."""
    theta = np.linspace(0.0, 2.0 * np.pi, 8000, endpoint=False)
    shore = polar_shore(50.0 * (0.12 + 0.88 * np.cos(theta) ** 2))
    with pytest.raises(ValueError, match="width"):
        validate_lake(Lake(shore, follow_line(shore, 10.0), "dumbbell"))
    wide = polar_shore(50.0 * (0.5 + 0.5 * np.cos(theta) ** 2))  # a 50 m wide neck is fine
    validate_lake(Lake(wide, follow_line(wide, 10.0), "wide dumbbell"))


def test_contains():
    lake = Lake(circle(40.0, 251), follow_line(circle(40.0, 251), 10.0), "circle")
    assert lake.contains(np.array([0.0, 0.0])) is True
    assert lake.contains(np.array([45.0, 0.0])) is False
    inside = lake.contains(np.array([[10.0, 10.0], [0.0, -39.0], [30.0, 30.0]]))
    np.testing.assert_array_equal(inside, [True, True, False])


def test_spawn_pose_on_follow_line_with_shore_on_the_right():
    rng = np.random.default_rng(0)
    for lake in [evaluation_lake(), *(random_lake(s) for s in range(5))]:
        lidar = Lidar(lake.segments)
        right = lidar.angles < 0.0
        left_clear = []
        for _ in range(40):
            x, y, yaw = lake.spawn_pose(rng, 0.0)
            distance = lidar.distance(x, y)
            assert distance == pytest.approx(10.0, abs=0.5)
            ranges = lidar.scan(x, y, yaw)
            assert ranges[right].min() == pytest.approx(distance, abs=0.05)
            left_clear.append(ranges[~right].min() > distance + 0.5)
        assert np.mean(left_clear) >= 0.8  # the far shore is rarely as near on the left
        offsets = rng.uniform(-3.0, 3.0, 100)
        errors = [lidar.distance(*lake.spawn_pose(rng, o)[:2]) - 10.0 - o for o in offsets]
        assert np.mean(np.abs(errors) < 0.5) >= 0.9


def test_spawn_pose_offsets_toward_the_interior():
    lake = Lake(circle(40.0, 251), follow_line(circle(40.0, 251), 10.0), "circle")
    rng = np.random.default_rng(1)
    for lateral in (-3.0, 0.0, 2.5):
        x, y, yaw = lake.spawn_pose(rng, lateral)
        assert np.hypot(x, y) == pytest.approx(30.0 - lateral, abs=0.05)
        # counter-clockwise travel: heading is the position angle + 90°
        assert np.cos(yaw - np.arctan2(y, x) - np.pi / 2) == pytest.approx(1.0, abs=1e-3)


def test_random_lakes_retry_until_valid_for_a_larger_distance():
    """About half of the shapes are too narrow for 20 m: the derived retries must find
    valid ones."""
    for seed in range(10):
        lake = random_lake(seed, target_distance=20.0)
        validate_lake(lake, target_distance=20.0)
        np.testing.assert_array_equal(lake.shore, random_lake(seed, 20.0).shore)
