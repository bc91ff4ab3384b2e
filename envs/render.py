"""A numpy raster renderer of the shore-following scene: land, water, follow line, lidar hits,
robot, trail. Returns (H, W, 3) uint8 frames; no plotting library needed."""

from __future__ import annotations

import math

import numpy as np

from envs.lakes import Lake

LAND = (96, 128, 72)
WATER = (58, 108, 168)
FOLLOW_LINE = (235, 235, 170)
TRAIL = (250, 150, 40)
LIDAR_HIT = (230, 40, 40)
ROBOT = (250, 250, 250)


class LakeRenderer:
    """Draws one lake. The background (land, water, follow line) is rasterised once.

    ``width`` is the image width in pixels; the height follows the lake's aspect ratio with a
    ``margin`` (m) of land around the shore.
    """

    def __init__(self, lake: Lake, width: int = 480, margin: float = 5.0) -> None:
        low = lake.shore.min(axis=0) - margin
        high = lake.shore.max(axis=0) + margin
        self.metres_per_pixel = float((high[0] - low[0]) / width)
        height = int(math.ceil((high[1] - low[1]) / self.metres_per_pixel))
        self._origin = np.array([low[0], high[1]])  # world coordinates of the top-left corner
        water = polygon_mask(self.to_pixels(lake.shore), (height, width))
        self.background = np.where(water[..., None], WATER, LAND).astype(np.uint8)
        closed_line = np.concatenate([lake.follow_line, lake.follow_line[:1]])
        draw_polyline(self.background, self.to_pixels(closed_line), FOLLOW_LINE)

    def to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """World points (M, 2) in m → pixel coordinates (M, 2) as float (row, col)."""
        xy = np.asarray(xy, dtype=float)
        return np.stack(
            [self._origin[1] - xy[:, 1], xy[:, 0] - self._origin[0]], axis=1
        ) / self.metres_per_pixel

    def to_world(self, rows_cols: np.ndarray) -> np.ndarray:
        """Pixel coordinates (M, 2) (row, col) → world points (M, 2) in m."""
        scaled = np.asarray(rows_cols, dtype=float) * self.metres_per_pixel
        return np.stack([self._origin[0] + scaled[:, 1], self._origin[1] - scaled[:, 0]], axis=1)

    def draw(
        self,
        pose: np.ndarray,
        robot_size: tuple[float, float],
        trail: np.ndarray | None = None,
        hits: np.ndarray | None = None,
    ) -> np.ndarray:
        """The frame (H, W, 3) uint8 with the trail (T, 2), the lidar hit points (B, 2) (world m)
        and the robot as a box ``robot_size`` = (length, width) m at ``pose`` (x, y, yaw)."""
        frame = self.background.copy()
        if trail is not None and len(trail) > 1:
            draw_polyline(frame, self.to_pixels(trail), TRAIL)
        if hits is not None and len(hits):
            draw_points(frame, self.to_pixels(hits), LIDAR_HIT, radius=1)
        self._draw_box(frame, pose, robot_size, ROBOT)
        return frame

    def _draw_box(
        self, frame: np.ndarray, pose: np.ndarray, size: tuple[float, float], color: tuple
    ) -> None:
        """Fill the pixels whose centres lie in the box ``size`` at ``pose``, at least 3 px wide."""
        half = np.maximum(np.asarray(size) / 2, 1.5 * self.metres_per_pixel)
        reach = float(np.hypot(*half))
        centre = self.to_pixels(np.asarray(pose[:2])[None])[0]
        radius = int(math.ceil(reach / self.metres_per_pixel)) + 1
        low = np.maximum(np.floor(centre).astype(int) - radius, 0)
        high = np.minimum(np.floor(centre).astype(int) + radius + 1, frame.shape[:2])
        if np.any(high <= low):
            return
        rows, cols = np.meshgrid(np.arange(low[0], high[0]), np.arange(low[1], high[1]))
        pixels = np.stack([rows.ravel(), cols.ravel()], axis=1)
        offset = self.to_world(pixels + 0.5) - np.asarray(pose[:2])
        c, s = math.cos(pose[2]), math.sin(pose[2])
        along = c * offset[:, 0] + s * offset[:, 1]
        across = -s * offset[:, 0] + c * offset[:, 1]
        inside = (np.abs(along) <= half[0]) & (np.abs(across) <= half[1])
        frame[pixels[inside, 0], pixels[inside, 1]] = color
        bow = pixels[inside & (along > 0.5 * half[0])]
        frame[bow[:, 0], bow[:, 1]] = LIDAR_HIT  # the front third marks the heading


def draw_points(frame: np.ndarray, rows_cols: np.ndarray, color: tuple, radius: int = 0) -> None:
    """Paint squares of half-side ``radius`` px at the pixel coordinates (M, 2); clipped."""
    centres = np.floor(rows_cols).astype(int)
    offsets = np.arange(-radius, radius + 1)
    dr, dc = np.meshgrid(offsets, offsets)
    points = (centres[:, None, :] + np.stack([dr.ravel(), dc.ravel()], axis=1)[None]).reshape(-1, 2)
    keep = (points >= 0).all(axis=1) & (points[:, 0] < frame.shape[0])
    keep &= points[:, 1] < frame.shape[1]
    frame[points[keep, 0], points[keep, 1]] = color


def draw_polyline(frame: np.ndarray, rows_cols: np.ndarray, color: tuple) -> None:
    """Paint the open polyline through the pixel coordinates (M, 2), sampled every ½ px."""
    starts, ends = rows_cols[:-1], rows_cols[1:]
    counts = np.maximum(np.ceil(2 * np.abs(ends - starts).max(axis=1)).astype(int), 1)
    segment = np.repeat(np.arange(len(counts)), counts)
    first = np.cumsum(counts) - counts
    fraction = (np.arange(counts.sum()) - np.repeat(first, counts)) / np.repeat(counts, counts)
    points = starts[segment] + fraction[:, None] * (ends[segment] - starts[segment])
    draw_points(frame, np.concatenate([points, rows_cols[-1:]]), color)


def polygon_mask(rows_cols: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Scanline even-odd fill: the (H, W) bool mask of the pixels whose centres lie inside the
    closed polygon with vertices (N, 2) in pixel coordinates (row, col)."""
    start, end = rows_cols, np.roll(rows_cols, -1, axis=0)
    centre_rows = np.arange(shape[0])[:, None] + 0.5  # (H, 1)
    straddles = (start[:, 0] > centre_rows) != (end[:, 0] > centre_rows)  # (H, N)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (centre_rows - start[:, 0]) / (end[:, 0] - start[:, 0])
    crossing = np.where(straddles, start[:, 1] + t * (end[:, 1] - start[:, 1]), np.inf)
    # a pixel is inside when an odd number of crossings lie left of its centre
    columns = np.arange(shape[1]) + 0.5
    left_of = np.sort(crossing, axis=1)  # (H, N), inf last
    count = np.stack([np.searchsorted(row, columns) for row in left_of])
    return count % 2 == 1
