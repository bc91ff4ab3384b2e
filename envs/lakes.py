"""Lakes for shore following (docs/design.md §3 "Lakes"): a shoreline polygon and the line to
follow.

Conventions: the shore is a closed counter-clockwise polygon (water on its left, land on its
right), ~1 m segments, first vertex not repeated. The follow line is the inward offset of the
shore at the target distance, with the loops that form behind tight bends trimmed; it is also
counter-clockwise. A robot spawned by :meth:`Lake.spawn_pose` travels along the follow line's
direction (counter-clockwise around the lake), so the shore is always on its RIGHT.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from envs.lidar import distance_to_segments

SHORE_SPACING = 1.0  # m, shore segment length
TOLERANCE = 0.5  # m, allowed deviation of the follow line from the target distance
MAX_UNFOLLOWED = 0.2  # fraction of the shore that the trimmed follow line may leave out
MIN_FOLLOW_LENGTH = 100.0  # m, so that a 500-step episode (≈ 42 m) does not lap the lake
MAX_JOIN_TURN = 0.1  # rad, offset joins turning more than this are drawn as arcs or loops
RADIUS_RANGE = (35.0, 60.0)  # m, mean radius of a random lake
MAX_ATTEMPTS = 100  # random shapes tried per seed before giving up
PENINSULA_REACH = (0.5, 0.85)  # share of the lake's radius a random peninsula reaches inwards
PENINSULA_HALF_ANGLE = (0.3, 0.8)  # rad, half the angle a random peninsula spans at its root
PENINSULA_TIP_RADIUS = (1.5, 4.0)  # m, a random peninsula's rounded tip
BEND_RADIUS = 14.0  # m, least radius of a peninsula lake's water-side bends (follow line: 4 m)
# disjoint random streams for random, held-out and peninsula lakes
_TRAIN_STREAM, _HELD_OUT_STREAM, _PENINSULA_STREAM = 0, 1, 2


@dataclass(frozen=True, eq=False)
class Lake:
    """A shoreline (N, 2) and its follow line (K, 2), both closed, counter-clockwise."""

    shore: np.ndarray
    follow_line: np.ndarray
    name: str

    def __post_init__(self) -> None:
        for field in ("shore", "follow_line"):
            points = np.array(getattr(self, field), dtype=np.float64)
            if points.ndim != 2 or points.shape[1] != 2 or len(points) < 3:
                raise ValueError(f"{field} must have shape (N >= 3, 2), got {points.shape}")
            points.setflags(write=False)
            object.__setattr__(self, field, points)

    @cached_property
    def segments(self) -> np.ndarray:
        """(N, 2, 2) shore segments (p_i, p_{i+1}), the last one closing the polygon."""
        return _closed_segments(self.shore)

    @cached_property
    def _follow_arc(self) -> np.ndarray:
        """(K + 1,) cumulative arc length along the closed follow line, starting at 0."""
        return np.concatenate([[0.0], np.cumsum(_edge_lengths(self.follow_line))])

    @property
    def follow_length(self) -> float:
        """Length (m) of one lap of the follow line."""
        return float(self._follow_arc[-1])

    def contains(self, xy: np.ndarray) -> bool | np.ndarray:
        """Whether points are on the water: xy (2,) → bool, or (M, 2) → (M,) bool."""
        points = np.asarray(xy, dtype=np.float64)
        inside = _points_in_polygon(points.reshape(-1, 2), self.shore)
        return bool(inside[0]) if points.ndim == 1 else inside

    @cached_property
    def sharpest_turn_arc(self) -> float:
        """Arc position (m along the follow line) where it turns most (the evaluation lake's
        hairpin)."""
        return float(self._follow_arc[sharpest_turn_index(self.follow_line)])

    def spawn_pose(
        self, rng: np.random.Generator, lateral: float, arc: float | None = None
    ) -> tuple[float, float, float]:
        """(x, y, yaw) on the follow line at arc position ``arc`` (m, wrapped to one lap;
        None: uniformly random).

        The pose is shifted ``lateral`` m along the line's left normal (positive = toward the
        lake interior, away from the shore) and heads along the line, so the shore is on the
        robot's right.
        """
        arc = rng.uniform(0.0, self.follow_length) if arc is None else arc % self.follow_length
        k = int(np.searchsorted(self._follow_arc, arc, side="right")) - 1
        start = self.follow_line[k]
        edge = self.follow_line[(k + 1) % len(self.follow_line)] - start
        length = np.hypot(*edge)
        direction = edge / length
        point = start + (arc - self._follow_arc[k]) / length * edge
        point = point + lateral * np.array([-direction[1], direction[0]])
        return float(point[0]), float(point[1]), float(np.arctan2(direction[1], direction[0]))


def sharpest_turn_index(line: np.ndarray, window: int = 10) -> int:
    """The vertex of a closed polyline ``[K, 2]`` where its heading turns most within
    ``window`` vertices."""
    heading = np.unwrap(np.arctan2(*np.diff(np.vstack([line, line[:1]]), axis=0).T[::-1]))
    turn = np.abs(np.roll(heading, -window) - heading)
    turn[-window:] = 0.0
    return (int(np.argmax(turn)) + window // 2) % len(line)


# --- polygon geometry ---------------------------------------------------------------------


def _closed_segments(points: np.ndarray) -> np.ndarray:
    """(N, 2) closed polyline → (N, 2, 2) segments (p_i, p_{i+1 mod N})."""
    return np.stack([points, np.roll(points, -1, axis=0)], axis=1)


def _edge_lengths(points: np.ndarray) -> np.ndarray:
    """(N, 2) closed polyline → (N,) segment lengths."""
    return np.hypot(*(np.roll(points, -1, axis=0) - points).T)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z of the cross product of 2D vectors (..., 2) × (..., 2) → (...)."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _signed_area(points: np.ndarray) -> float:
    """Shoelace area of a closed polygon (N, 2); positive when counter-clockwise."""
    x, y = points.T
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd rule: points (M, 2) inside the closed polygon (N, 2) → (M,) bool."""
    a, b = polygon, np.roll(polygon, -1, axis=0)
    px, py = points[:, :1], points[:, 1:]
    straddles = (a[:, 1] > py) != (b[:, 1] > py)  # (M, N)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return (straddles & (px < x_cross)).sum(axis=1) % 2 == 1


def _self_intersections(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Crossings of non-adjacent segments of a closed polyline (M, 2).

    Returns segment indices i < j (M',) and the crossing points (M', 2). Segment k runs from
    p_k to p_{k+1}; each segment is taken half-open, so a shared vertex counts once. Only
    pairs whose bounding boxes overlap are tested (a sweep over x).
    """
    m = len(points)
    edge = np.roll(points, -1, axis=0) - points
    lo = np.minimum(points, points + edge)
    hi = np.maximum(points, points + edge)
    order = np.argsort(lo[:, 0], kind="stable")
    window_end = np.searchsorted(lo[order, 0], hi[order, 0], side="right")
    count = np.maximum(window_end - np.arange(m) - 1, 0)  # later sorted segments overlapping in x
    first = np.repeat(np.arange(m), count)
    second = first + 1 + np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    i, j = np.minimum(order[first], order[second]), np.maximum(order[first], order[second])
    keep = (j - i > 1) & (j - i < m - 1)  # not adjacent, the closing segment included
    keep &= (lo[i, 1] <= hi[j, 1]) & (lo[j, 1] <= hi[i, 1])
    i, j = i[keep], j[keep]
    w = points[j] - points[i]
    den = edge[i, 0] * edge[j, 1] - edge[i, 1] * edge[j, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, 0] * edge[j, 1] - w[:, 1] * edge[j, 0]) / den  # along segment i
        u = (w[:, 0] * edge[i, 1] - w[:, 1] * edge[i, 0]) / den  # along segment j
    cross = (t >= 0.0) & (t < 1.0) & (u >= 0.0) & (u < 1.0)
    sort = np.lexsort((j[cross], i[cross]))
    i, j, t = i[cross][sort], j[cross][sort], t[cross][sort]
    return i, j, points[i] + t[:, None] * edge[i]


def _trim_loops(points: np.ndarray, orientation: float) -> np.ndarray:
    """Remove self-intersection loops from a closed polyline (M, 2) → (K, 2), simple.

    A crossing of segments i < j splits the polyline into two closed loops; the one with the
    smaller signed area × orientation goes (orientation +1 keeps counter-clockwise parts, -1
    clockwise ones), its vertices replaced by the crossing point. Behind a bend tighter than
    the offset distance that is the reversed swallowtail; where a neck is too narrow, the
    smaller of the two parts. Disjoint loops go in one pass, nested or touching ones in the
    next.
    """
    while True:
        i, j, crossing = _self_intersections(points)
        if len(i) == 0:
            return points
        m = len(points)
        after = np.roll(points, -1, axis=0)
        twice_area = np.concatenate([[0.0], np.cumsum(_cross(points, after))])  # prefix sums
        inner_area = (  # loop crossing → p_{i+1} → … → p_j → crossing
            twice_area[j] - twice_area[i + 1]
            + _cross(crossing, points[i + 1]) + _cross(points[j], crossing)
        )  # fmt: skip
        outer_area = (  # loop crossing → p_{j+1} → … → p_i → crossing
            twice_area[m] - twice_area[j + 1] + twice_area[i]
            + _cross(crossing, after[j]) + _cross(points[i], crossing)
        )  # fmt: skip
        use_inner = orientation * inner_area <= orientation * outer_area
        inner = j - i  # vertices i+1..j lie between the two crossing segments
        anchor = np.where(use_inner, i, j)  # the kept vertex right before the crossing point
        count = np.where(use_inner, inner, m - inner)
        removed = np.zeros(m, dtype=bool)
        claimed = np.zeros(m, dtype=bool)  # removed vertices plus both anchors of each loop
        inserts: list[tuple[int, np.ndarray]] = []
        for k in np.argsort(count, kind="stable"):
            span = (anchor[k] + np.arange(count[k] + 2)) % m
            if claimed[span].any():
                continue
            claimed[span] = True
            removed[span[1:-1]] = True
            inserts.append((int(anchor[k]), crossing[k]))
        kept_before = np.cumsum(~removed)  # number of kept vertices up to and including each
        positions = [kept_before[a] for a, _ in inserts]
        points = np.insert(points[~removed], positions, [c for _, c in inserts], axis=0)


def _raw_offset(shore: np.ndarray, distance: float) -> np.ndarray:
    """Untrimmed inward offset of a counter-clockwise polygon (N, 2) → (M, 2).

    Segment offsets are joined at each vertex by the mitre point when the shore turns by at
    most MAX_JOIN_TURN; by an arc of the given radius around the vertex at sharper right turns
    (the offset expands there); and by both offset end points at sharper left turns, which
    leaves a loop for :func:`_trim_loops`.
    """
    edge = np.roll(shore, -1, axis=0) - shore
    normal_angle = np.arctan2(edge[:, 1], edge[:, 0]) + np.pi / 2  # left (water-side) normal
    before = np.roll(normal_angle, 1)  # normal of the segment ending at each vertex
    turn = np.angle(np.exp(1j * (normal_angle - before)))  # (-pi, pi], left turns positive
    mitre = np.abs(turn) <= MAX_JOIN_TURN
    arc_points = np.ceil(np.abs(turn) / MAX_JOIN_TURN).astype(int) + 1
    counts = np.where(mitre, 1, np.where(turn > 0, 2, arc_points))
    owner = np.repeat(np.arange(len(shore)), counts)
    first = np.cumsum(counts) - counts
    frac = (np.arange(counts.sum()) - first[owner]) / np.maximum(counts[owner] - 1, 1)
    angle = before[owner] + np.where(mitre[owner], 0.5, frac) * turn[owner]
    reach = distance / np.where(mitre, np.cos(0.5 * turn), 1.0)[owner]
    return shore[owner] + reach[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)


def _drop_duplicates(points: np.ndarray, min_gap: float = 1e-3) -> np.ndarray:
    """Remove vertices closer than min_gap to their predecessor on a closed polyline."""
    keep = _edge_lengths(np.roll(points, 1, axis=0)) >= min_gap
    return points[keep]


def follow_line(shore: np.ndarray, distance: float) -> np.ndarray:
    """The inward offset (K, 2) of a counter-clockwise shore (N, 2) at ``distance``, with the
    loops behind tight bends trimmed; counter-clockwise. (Of a clockwise polygon: the outward
    offset, clockwise.)"""
    raw = _drop_duplicates(_raw_offset(shore, distance))
    return _drop_duplicates(_trim_loops(raw, np.sign(_signed_area(shore))))


def unfollowed_fraction(lake: Lake, target_distance: float) -> float:
    """Fraction of the shore (of its ~1 m spaced vertices) farther than target_distance +
    TOLERANCE from the follow line.

    Trimmed loops leave shore unfollowed: the end of a bay tighter than the target distance,
    or a whole channel narrower than twice of it.
    """
    gap = distance_to_segments(lake.shore, _closed_segments(lake.follow_line))
    return float(np.mean(gap > target_distance + TOLERANCE))


# --- validation -----------------------------------------------------------------------------


def validate_lake(lake: Lake, target_distance: float = 10.0) -> None:
    """Check a lake is usable for shore following; raise ValueError naming the failed check."""
    shore, line = lake.shore, lake.follow_line

    def fail(check: str, detail: str) -> None:
        raise ValueError(f"lake {lake.name!r} failed check '{check}': {detail}")

    if not (np.isfinite(shore).all() and np.isfinite(line).all()):
        fail("finite", "non-finite coordinates")
    spacing = _edge_lengths(shore)
    if not (0.5 * SHORE_SPACING <= spacing.min() and spacing.max() <= 1.5 * SHORE_SPACING):
        fail("shore spacing", f"segments {spacing.min():.2f}..{spacing.max():.2f} m")
    for name, polygon in (("shore", shore), ("follow line", line)):
        if _signed_area(polygon) <= 0.0:
            fail(f"{name} counter-clockwise", "signed area is not positive")
        if len(_self_intersections(polygon)[0]):
            fail(f"{name} simple", "the polygon intersects itself")
    if not lake.contains(line).all():
        fail("follow line on water", "part of the follow line is on land")
    samples = np.concatenate([line, 0.5 * (line + np.roll(line, -1, axis=0))])
    error = np.abs(distance_to_segments(samples, lake.segments) - target_distance)
    if error.max() > TOLERANCE:
        fail("follow line distance", f"{error.max():.2f} m off the target distance")
    unfollowed = unfollowed_fraction(lake, target_distance)
    if unfollowed > MAX_UNFOLLOWED:
        fail("width", f"{unfollowed:.0%} of the shore unfollowed (narrower than 2 × distance?)")
    if lake.follow_length < MIN_FOLLOW_LENGTH:
        fail("size", f"follow line {lake.follow_length:.0f} m < {MIN_FOLLOW_LENGTH:.0f} m")


# --- lake shapes ----------------------------------------------------------------------------


def _resample_closed(points: np.ndarray, spacing: float) -> np.ndarray:
    """Resample a dense closed curve (M, 2) at equal arc steps close to ``spacing``."""
    arc = np.concatenate([[0.0], np.cumsum(_edge_lengths(points))])
    n = max(3, int(round(arc[-1] / spacing)))
    target = np.linspace(0.0, arc[-1], n, endpoint=False)
    closed = np.concatenate([points, points[:1]])
    return np.stack([np.interp(target, arc, closed[:, k]) for k in range(2)], axis=1)


def _polar_curve(radius: np.ndarray) -> np.ndarray:
    """Star-shaped closed curve from radii (M,) at evenly spaced angles → (M, 2), CCW."""
    theta = np.linspace(0.0, 2.0 * np.pi, len(radius), endpoint=False)
    return radius[:, None] * np.stack([np.cos(theta), np.sin(theta)], axis=1)


_THETA = np.linspace(0.0, 2.0 * np.pi, 4096, endpoint=False)


def _random_star_radius(rng: np.random.Generator) -> np.ndarray:
    """r(θ) (4096,) = R (1 + Σ_k a_k cos(kθ + φ_k)), k = 2..8: a smooth spectrum,
    a_k ≤ k^-1.5, so Σ a_k < 0.93 and r > 0."""
    mean_radius = rng.uniform(*RADIUS_RANGE)
    k = np.arange(2, 9)
    amplitude = rng.uniform(0.0, k**-1.5)
    phase = rng.uniform(0.0, 2.0 * np.pi, len(k))
    return mean_radius * (1.0 + (amplitude * np.cos(np.outer(_THETA, k) + phase)).sum(axis=1))


def _random_star_shore(rng: np.random.Generator) -> np.ndarray:
    """A random star-shaped shore (N, 2) of :func:`_random_star_radius`."""
    return _resample_closed(_polar_curve(_random_star_radius(rng)), SHORE_SPACING)


def _wedge(radius: np.ndarray, direction: float, reach: float, half_angle: float) -> np.ndarray:
    """The radii (4096,) with a wedge peninsula cut in from the shore at angle ``direction``,
    its tip ``reach`` of the radius there, narrowing linearly over ``half_angle`` rad."""
    offset = np.angle(np.exp(1j * (_THETA - direction)))
    root = np.interp(direction % (2.0 * np.pi), _THETA, radius)
    return radius - reach * root * np.clip(1.0 - np.abs(offset) / half_angle, 0.0, None)


def _peninsula_shore(radius: np.ndarray, tip_radius: float) -> np.ndarray:
    """The shore (N, 2) of radii with a wedge cut in: its water-side bends opened to
    :data:`BEND_RADIUS`, the tip rounded to ``tip_radius``."""
    raw = _resample_closed(_polar_curve(radius), 0.5 * SHORE_SPACING)
    return _resample_closed(_opened(raw, BEND_RADIUS, tip_radius), SHORE_SPACING)


def _random_peninsula_shore(rng: np.random.Generator) -> np.ndarray:
    """A random star-shaped shore with one random wedge peninsula."""
    radius = _wedge(
        _random_star_radius(rng), rng.uniform(0.0, 2.0 * np.pi),
        rng.uniform(*PENINSULA_REACH), rng.uniform(*PENINSULA_HALF_ANGLE),
    )
    return _peninsula_shore(radius, rng.uniform(*PENINSULA_TIP_RADIUS))


def _lake_from_shore(shore: np.ndarray, target_distance: float, name: str) -> Lake:
    """Build the follow line for a shore and validate the result."""
    lake = Lake(shore, follow_line(shore, target_distance), name)
    validate_lake(lake, target_distance)
    return lake


def _drawn_lake(
    stream: int, index: int, target_distance: float, name: str,
    shore_of: Callable[[np.random.Generator], np.ndarray] = _random_star_shore,
) -> Lake:
    """First valid lake whose shore ``shore_of`` draws from the seed sequence
    (stream, index, try)."""
    errors = []
    for attempt in range(MAX_ATTEMPTS):
        rng = np.random.default_rng([stream, index, attempt])
        try:
            return _lake_from_shore(shore_of(rng), target_distance, name)
        except ValueError as error:
            errors.append(str(error))
    raise RuntimeError(f"no valid lake in {MAX_ATTEMPTS} attempts for {name}: {errors[-1]}")


def random_lake(seed: int, target_distance: float = 10.0) -> Lake:
    """A procedural star-shaped lake, valid, deterministic in ``seed``."""
    return _drawn_lake(_TRAIN_STREAM, seed, target_distance, f"random-{seed}")


def held_out_lake(index: int, target_distance: float = 10.0) -> Lake:
    """A star-shaped lake from a random stream disjoint from :func:`random_lake`'s."""
    return _drawn_lake(_HELD_OUT_STREAM, index, target_distance, f"held-out-{index}")


def peninsula_lake(seed: int, target_distance: float = 10.0) -> Lake:
    """A random star-shaped lake with one wedge peninsula (random direction, reach, width and
    tip radius: :data:`PENINSULA_REACH` ...), whose follow line turns a hairpin round its tip
    like the evaluation lake's; valid, deterministic in ``seed``."""
    return _drawn_lake(
        _PENINSULA_STREAM, seed, target_distance, f"peninsula-{seed}", _random_peninsula_shore
    )


def _opened(shore: np.ndarray, radius: float, tip_radius: float) -> np.ndarray:
    """Round a counter-clockwise shore (N, 2): the water's convex corners get at least
    ``radius``, the land's convex corners (a peninsula's tip) ``tip_radius``.

    Morphological opening of the water, (water ⊖ (radius + tip_radius)) ⊕ radius, done with
    polygon offsets; elsewhere the shore moves ``tip_radius`` out onto the water.
    """
    eroded = follow_line(shore, radius + tip_radius)
    return follow_line(eroded[::-1], radius)[::-1]  # left of a clockwise polygon = outwards


def evaluation_lake(target_distance: float = 10.0) -> Lake:
    """The fixed evaluation lake: a wedge peninsula reaching 40 m into it makes the follow
    line turn a narrow hairpin around the peninsula's tip (paper Fig. 5c).

    The shape is fixed: its water-side bends have radii >= 14 m, so at the default target
    distance the follow line bends no tighter than 4 m; the peninsula's tip has a 2 m radius.
    """
    base = 52.0 * (1.0 + 0.10 * np.cos(2.0 * _THETA + 0.5) + 0.04 * np.cos(3.0 * _THETA + 2.0))
    offset = np.angle(np.exp(1j * (_THETA - np.pi / 2)))  # peninsula points south from the north
    wedge = 42.0 * np.clip(1.0 - np.abs(offset) / 0.5, 0.0, None)
    return _lake_from_shore(_peninsula_shore(base - wedge, 2.0), target_distance, "hairpin")
