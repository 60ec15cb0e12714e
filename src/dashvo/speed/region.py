"""The road region below the horizon where road points are sampled (pure arrays)."""

from __future__ import annotations

import cv2
import numpy as np

from dashvo.camera.model import CameraModel
from dashvo.errors import ConfigError


def trapezoid_corners(width: int, height: int, horizon_row: float, cx: float, top: float,
                      bottom: float, top_width: float, bottom_width: float) -> np.ndarray:
    """(4, 2) corners (x, y px) of the road trapezoid: its top edge `top` of the way from the
    horizon to the image bottom, its bottom edge at `bottom` * height, centred on column `cx`."""
    h_row = min(max(horizon_row, 0.0), height - 2.0)
    y0 = h_row + top * (height - 1 - h_row)
    y1 = bottom * (height - 1)
    if y1 <= y0 + 2:
        raise ConfigError(
            f"speed road region is empty: horizon at row {horizon_row:.0f} of {height}, region "
            f"rows {y0:.0f}..{y1:.0f} (lower speed.region_top or raise speed.region_bottom)"
        )
    half0, half1 = top_width * width / 2, bottom_width * width / 2
    return np.array([[cx - half0, y0], [cx + half0, y0], [cx + half1, y1], [cx - half1, y1]])


def polygon_mask(width: int, height: int, corners: np.ndarray) -> np.ndarray:
    """(H, W) bool mask, True inside the polygon `corners` (K, 2)."""
    mask = np.zeros((height, width), np.uint8)
    cv2.fillPoly(mask, [np.round(corners).astype(np.int32)], 1)
    return mask.astype(bool)


class LensMask:
    """Places polygons of ideal (pinhole) pixels on `camera`'s distorted image, `step` px at
    a time (a corridor on the road, drawn with K alone, on the image the lens makes): where
    each image pixel looks is worked out once, here. Without distortion `polygon_mask` is
    the same and cheaper."""

    def __init__(self, camera: CameraModel, step: int = 4):
        self.width, self.height, self.step = camera.width, camera.height, step
        grid = camera.ideal_grid(step)
        self.seen = np.isfinite(grid).all(axis=2)
        flat = grid[self.seen]
        self.lo = flat.min(axis=0)
        self.cols, self.rows = (np.ceil((flat.max(axis=0) - self.lo) / step).astype(int) + 2)
        at = np.where(self.seen[..., None], (grid - self.lo) / step, 0.0)
        self.ix = np.clip(np.round(at[..., 0]).astype(int), 0, self.cols - 1)
        self.iy = np.clip(np.round(at[..., 1]).astype(int), 0, self.rows - 1)

    def __call__(self, corners: np.ndarray) -> np.ndarray:
        """(H, W) bool, True where a pixel's ideal position lies inside `corners` (K, 2)."""
        scaled = (np.asarray(corners, dtype=np.float64) - self.lo) / self.step
        canvas = polygon_mask(int(self.cols), int(self.rows), scaled)
        small = canvas[self.iy, self.ix] & self.seen
        h, w = small.shape
        big = cv2.resize(small.astype(np.uint8), (w * self.step, h * self.step),
                         interpolation=cv2.INTER_NEAREST)
        return big[: self.height, : self.width].astype(bool)


def grid_index(xy: np.ndarray, shape: tuple[int, ...], cell: int = 1
               ) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) int (N,) of the `cell` px squares of a grid of `shape` (rows, cols) that
    the points `xy` (N, 2) px fall in, clamped to the grid: `grid[rows, cols]` reads a mask
    (cell 1) or a coarser grid at the points."""
    xy = np.asarray(xy)
    rows = np.clip((xy[:, 1] // cell).astype(int), 0, shape[0] - 1)
    cols = np.clip((xy[:, 0] // cell).astype(int), 0, shape[1] - 1)
    return rows, cols


def clip_mask(mask: np.ndarray, horizon_row: float, margin: int) -> np.ndarray:
    """`mask` with the rows at or above the horizon (+1 px) and a `margin` px border cleared,
    so every road point has a finite ground distance and a whole patch."""
    out = mask.copy()
    out[: int(np.floor(horizon_row)) + 2] = False
    if margin > 0:
        out[:margin] = False
        out[-margin:] = False
        out[:, :margin] = False
        out[:, -margin:] = False
    return out


def mask_coords(mask: np.ndarray) -> np.ndarray:
    """(M, 2) float (x, y px) of the True pixels of `mask` (H, W), for `sample_points`."""
    ys, xs = np.nonzero(mask)
    return np.stack([xs, ys], axis=1).astype(np.float64)


def sample_points(coords: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """`n` points (x, y px) drawn uniformly at random from the region pixels `coords` (M, 2)
    (with replacement); (n, 2), or (0, 2) when the region is empty."""
    if len(coords) == 0 or n <= 0:
        return np.zeros((0, 2))
    return coords[rng.integers(0, len(coords), size=n)]


def texture_score(image: np.ndarray, x: float, y: float, half: int) -> float:
    """Smaller eigenvalue of the mean structure tensor of the (2 half)^2 patch centred at
    (x, y) px, in grey levels^2 per px^2: large only where the patch has texture in every
    direction (not on smooth asphalt, not along a single lane line)."""
    xi, yi = int(x), int(y)
    w = image[yi - half: yi + half, xi - half: xi + half].astype(np.float32)
    if w.shape[0] < 3 or w.shape[1] < 3:
        return 0.0
    gx = w[1:, 1:] - w[1:, :-1]
    gy = w[1:, 1:] - w[:-1, 1:]
    sxx, syy, sxy = float((gx * gx).mean()), float((gy * gy).mean()), float((gx * gy).mean())
    return 0.5 * (sxx + syy) - float(np.sqrt(0.25 * (sxx - syy) ** 2 + sxy * sxy))
