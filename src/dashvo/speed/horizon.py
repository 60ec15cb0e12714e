"""Horizon row estimated from the road points themselves (pure maths).

Under the flat-ground model every road point tracked over the same frames must give the same
speed, whatever its row. With the horizon row `vh` wrong, the points' ground-distance rates
`(1/(v0 - vh) - 1/(v1 - vh)) / dt` drift with the row (too fast near the horizon when `vh` is
too low in the image). The estimate is the `vh` on a grid that makes the log-rates of each
frame's points most alike (L1 deviation from the frame's mean, capped so that mis-tracked points
count little), over a bounded buffer of recent measurements.
"""

from __future__ import annotations

from collections import deque

import numpy as np


def horizon_cost(vh: np.ndarray, frame: np.ndarray, v0: np.ndarray, v1: np.ndarray,
                 dt: np.ndarray, cap: float = 0.4) -> np.ndarray:
    """Cost (K,) of each candidate horizon row `vh` (K,) px for measurements (M,): `frame` ids,
    rows `v0` -> `v1` px over `dt` s. Measurements at or above a candidate horizon cost `cap`."""
    vh = np.asarray(vh, dtype=np.float64)[:, None]
    d0, d1 = v0[None, :] - vh, v1[None, :] - vh
    valid = (d0 > 1.0) & (d1 > 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = (1.0 / d0 - 1.0 / d1) / dt[None, :]
        lr = np.log(rate)
    valid &= np.isfinite(lr)
    lr = np.where(valid, lr, 0.0)
    ids = np.unique(frame, return_inverse=True)[1]
    n_groups = int(ids.max()) + 1
    cost = np.empty(len(vh))
    for k in range(len(vh)):
        w = valid[k].astype(np.float64)
        sums = np.bincount(ids, weights=lr[k] * w, minlength=n_groups)
        counts = np.bincount(ids, weights=w, minlength=n_groups)
        mean = np.where(counts > 0, sums / np.maximum(counts, 1), 0.0)
        dev = np.minimum(np.abs(lr[k] - mean[ids]), cap)
        # a frame's single valid point says nothing about the spread: no cost, but invalid
        # measurements cost the cap so the horizon cannot escape above every point
        alone = counts[ids] < 2
        dev = np.where(valid[k], np.where(alone, 0.0, dev), cap)
        cost[k] = dev.sum()
    return cost


class HorizonEstimator:
    """Bounded buffer of (frame, v0, v1, dt) road-point measurements and the horizon row that
    fits them best, searched in [lo, hi] px in `step` px."""

    def __init__(self, lo: float, hi: float, step: float = 0.5, capacity: int = 600,
                 min_measurements: int = 60, min_frames: int = 8):
        self.grid = np.arange(lo, hi + step / 2, step)
        self.min_measurements = min_measurements
        self.min_frames = min_frames
        self._buf: deque = deque(maxlen=capacity)

    def add(self, frame: int, v0: float, v1: float, dt: float, min_motion: float = 0.5) -> None:
        """Record a point that moved from row `v0` to `v1` (px) in `dt` s (tiny motions skipped)."""
        if dt > 0 and v1 - v0 >= min_motion:
            self._buf.append((frame, v0, v1, dt))

    def ready(self) -> bool:
        if len(self._buf) < self.min_measurements:
            return False
        return len({m[0] for m in self._buf}) >= self.min_frames

    def estimate(self) -> float | None:
        """Best horizon row (px), or None until enough measurements are in."""
        if not self.ready():
            return None
        a = np.array(self._buf, dtype=np.float64)
        cost = horizon_cost(self.grid, a[:, 0].astype(np.int64), a[:, 1], a[:, 2], a[:, 3])
        k = int(np.argmin(cost))
        if k in (0, len(self.grid) - 1):
            return None  # at the edge of the search: not a trustworthy minimum
        return float(self.grid[k])
