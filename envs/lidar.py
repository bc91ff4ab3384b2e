"""2D laser scanner: rays cast in numpy against the shore segments (docs/design.md §3 "Sensors").

Segments have radius 0. Per-call work is kept small by a grid cache: for each cell of a grid
over the segments' bounding box, the segments that any point of that cell can see within
``max_range`` are found on the cell's first visit and kept contiguously; a scan intersects each
of them only with the beams inside the angle it subtends.
"""

from __future__ import annotations

import math

import numpy as np

_INDEX_EPS = 1e-7  # beams, widens each segment's interval so a beam through a vertex is kept


def distance_to_segments(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Exact distance from each point to the nearest of the segments.

    points (M, 2), segments (S, 2, 2) as (start, end) → (M,) float64.
    """
    start = segments[:, 0]
    return _point_segment_distances(points, start, segments[:, 1] - start).min(axis=1)


def _point_segment_distances(points: np.ndarray, start: np.ndarray, edge: np.ndarray) -> np.ndarray:
    """points (M, 2), segments as start (S, 2) + edge (S, 2) → (M, S) point-segment distances."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    ex, ey = edge[:, 0], edge[:, 1]
    rx = points[:, :1] - start[:, 0]  # (M, S)
    ry = points[:, 1:] - start[:, 1]
    along = (rx * ex + ry * ey) / np.maximum(ex * ex + ey * ey, 1e-300)
    np.clip(along, 0.0, 1.0, out=along)
    rx -= along * ex
    ry -= along * ey
    return np.hypot(rx, ry)


class _CellCandidates:
    """Segments as start and edge points, (S, 2) and transposed (2, S), contiguous, and the
    squared edge lengths (S,) (rotation-invariant, so a scan need not recompute them)."""

    __slots__ = ("start", "edge", "start_t", "edge_t", "edge_sq")

    def __init__(self, start: np.ndarray, edge: np.ndarray) -> None:
        self.start, self.edge = np.ascontiguousarray(start), np.ascontiguousarray(edge)
        self.start_t, self.edge_t = np.ascontiguousarray(start.T), np.ascontiguousarray(edge.T)
        self.edge_sq = np.maximum(np.einsum("ks,ks->s", self.edge_t, self.edge_t), 1e-300)


DEFAULT_FOV = float(np.deg2rad(255.0))


def beam_angles(n_beams: int, fov: float = DEFAULT_FOV) -> np.ndarray:
    """(n_beams,) body-frame beam angles: 0 = forward, positive to the left, evenly over ``fov``."""
    return np.linspace(-fov / 2.0, fov / 2.0, n_beams)


class Lidar:
    """A planar laser scanner against fixed segments (the shoreline).

    ``angles`` (n_beams,) are the beam angles in the body frame: 0 = forward (+x), positive to
    the left, spread evenly over ``fov`` centred forward. ``scan`` returns ranges clipped to
    [min_range, max_range]; a beam with no return within max_range reads max_range.
    """

    def __init__(
        self,
        segments: np.ndarray,
        n_beams: int = 256,
        fov: float = DEFAULT_FOV,
        min_range: float = 0.3,
        max_range: float = 20.0,
        cell_size: float = 5.0,
    ) -> None:
        segments = np.asarray(segments, dtype=np.float64)
        if segments.ndim != 3 or segments.shape[1:] != (2, 2) or len(segments) == 0:
            raise ValueError(f"segments must have shape (S, 2, 2), got {segments.shape}")
        if not 0.0 <= min_range < max_range:
            raise ValueError(f"need 0 <= min_range < max_range, got {min_range}, {max_range}")
        if n_beams < 2 or not 0.0 < fov <= 2.0 * np.pi or cell_size <= 0.0:
            raise ValueError(f"bad n_beams={n_beams}, fov={fov} or cell_size={cell_size}")
        self.n_beams = n_beams
        self.fov = float(fov)
        self.min_range = float(min_range)
        self.max_range = float(max_range)
        self.cell_size = float(cell_size)
        self.angles = beam_angles(n_beams, fov)
        self._step = self.angles[1] - self.angles[0]
        self._turn = 2.0 * np.pi / self._step  # one full turn, in beams
        self._no_return = np.full(n_beams, self.max_range)
        self._cos = np.cos(self.angles)
        self._sin = np.sin(self.angles)
        self._all = _CellCandidates(segments[:, 0], segments[:, 1] - segments[:, 0])
        self._origin = segments.reshape(-1, 2).min(axis=0)
        extent = segments.reshape(-1, 2).max(axis=0) - self._origin
        self._shape = tuple(int(n) for n in np.floor(extent / cell_size).astype(int) + 1)
        self._cells: dict[tuple[int, int], _CellCandidates] = {}  # filled on first visit

    def _cell(self, ix: int, iy: int) -> _CellCandidates:
        """The segments within reach of any point of cell (ix, iy), cached on first use.

        A point in a cell is at most half a diagonal from the cell centre, so every segment that
        point can see within max_range lies within max_range + half-diagonal of the centre.
        """
        cell = self._cells.get((ix, iy))
        if cell is None:
            centre = self._origin + (np.array([ix, iy]) + 0.5) * self.cell_size
            reach = self.max_range + self.cell_size * np.sqrt(0.5)
            start, edge = self._all.start, self._all.edge
            near = _point_segment_distances(centre, start, edge)[0] <= reach
            cell = self._cells[ix, iy] = _CellCandidates(start[near], edge[near])
        return cell

    def _candidates(self, x: float, y: float) -> tuple[_CellCandidates, bool]:
        """The cached segments for the cell holding (x, y) and whether they are a cell's subset."""
        ix = math.floor((x - self._origin[0]) / self.cell_size)
        iy = math.floor((y - self._origin[1]) / self.cell_size)
        if 0 <= ix < self._shape[0] and 0 <= iy < self._shape[1]:
            return self._cell(ix, iy), True
        return self._all, False

    def scan(self, x: float, y: float, yaw: float) -> np.ndarray:
        """Ranges of all beams from pose (x, y, yaw) → (n_beams,) float32."""
        return self.measure(x, y, yaw)[0]

    def measure(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, float]:
        """The scan from pose (x, y, yaw) and the exact distance from (x, y) to the shore, in one
        pass over the cached segments → ((n_beams,) float32, float).

        Each candidate segment is seen from the origin under an angular interval; only the
        beams inside that interval are intersected with it, so the work is about the number of
        (beam, segment) hits rather than beams × candidates.
        """
        seg, cached = self._candidates(x, y)
        c, s = math.cos(yaw), math.sin(yaw)
        to_body = np.array(((c, s), (-s, c)))
        origin = np.array(((c * x + s * y,), (c * y - s * x,)))  # (2, 1) robot, body frame
        ux, uy = u = to_body @ seg.start_t - origin  # (2, S) segment starts
        fx, fy = f = to_body @ seg.edge_t  # (2, S) segment edges, body frame
        cross = ux * fy - uy * fx
        uu, uf = np.einsum("ks,ks->s", u, u), np.einsum("ks,ks->s", u, f)
        start_angle = np.arctan2(uy, ux)
        sweep = np.arctan2(cross, uu + uf)  # start → end
        lo = np.minimum(start_angle, start_angle + sweep)
        beam, owner = self._beams_between(lo, lo + np.abs(sweep))
        # ray t·d meets the segment's line u + s·f at t = (u × f) / (d × f)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = cross[owner] / (self._cos[beam] * fy[owner] - self._sin[beam] * fx[owner])
        ranges = self._no_return.copy()
        np.fmin.at(ranges, beam, t)  # fmin skips the NaN of a beam along a segment
        np.maximum(ranges, self.min_range, out=ranges)
        # nearest point of segment i: u + a f, a = clip(−u·f / |f|², 0, 1)
        along = np.minimum(np.maximum(uf / -seg.edge_sq, 0.0), 1.0)
        nearest_sq = (uu + along * (uf + uf + along * seg.edge_sq)).min(initial=np.inf)
        distance = math.sqrt(max(nearest_sq, 0.0))
        if cached and distance > self.max_range:  # a cell's subset is exact only within range
            distance = self.distance(x, y)
        return ranges.astype(np.float32), distance

    def _beams_between(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Beams whose body-frame angle lies in [lo_i, hi_i] (mod 2π), intervals (S,) with
        -π <= lo_i <= π and hi_i - lo_i < π → (beam index, interval index) pairs (P,)."""
        first = (lo - self.angles[0]) / self._step - _INDEX_EPS  # fractional beam indices
        last = (hi - self.angles[0]) / self._step + _INDEX_EPS
        owner = np.arange(len(lo))
        wraps = np.nonzero((hi > np.pi) | (lo < -np.pi))[0]
        if len(wraps):  # intervals passing behind the robot: take them one turn round too
            shift = np.where(hi[wraps] > np.pi, -self._turn, self._turn)
            first = np.concatenate([first, first[wraps] + shift])
            last = np.concatenate([last, last[wraps] + shift])
            owner = np.concatenate([owner, wraps])
        first = np.maximum(np.ceil(first), 0.0)
        count = (np.minimum(np.floor(last), self.n_beams - 1) - first + 1.0).astype(np.intp)
        np.maximum(count, 0, out=count)
        offset = np.cumsum(count) - count
        beam = np.arange(count.sum()) + np.repeat(first.astype(np.intp) - offset, count)
        return beam, np.repeat(owner, count)

    def distance(self, x: float, y: float) -> float:
        """Exact distance from (x, y) to the nearest segment.

        The cell cache holds every segment within max_range of any point of the cell, so a
        cached nearest distance <= max_range is exact; otherwise all segments are searched.
        """
        seg, cached = self._candidates(x, y)
        point = np.array([x, y], dtype=np.float64)
        if cached and len(seg.start):
            d = _point_segment_distances(point, seg.start, seg.edge).min()
            if d <= self.max_range:
                return float(d)
        return float(_point_segment_distances(point, self._all.start, self._all.edge).min())
