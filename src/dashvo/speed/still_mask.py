"""Cells of the image where road points stand still while the road flows past: the own
hood, a dashboard, a timestamp overlay. They stop giving road points, and the points followed
there are let go (`speed.plane.still_mask`). A point is seen to stand still in two ways: it
stayed put where the window's road length moved the road by several pixels, or, needing no
length (at first the hood's points may be all the road points there are), it stayed put for
a second on the near road while the camera moved."""

from __future__ import annotations

import math

import numpy as np

from dashvo.speed.region import grid_index

# A point is seen to stand still when the road's motion puts it this many px away and it
# moved less than `min_motion_px`; a cell with that many such votes (and more than twice its
# moving votes) is left out of the road region.
STILL_PREDICTED_PX = 3.0
STILL_VOTES = 3
# Without a length to predict with (the hood's points may be all there is at first): a point
# within this many camera heights ahead that was followed this long (s) and stayed within
# this many px of where it was taken, while the camera moved, is seen to stand still. Road
# that near moves by several px a second at walking pace (KITTI's camera: 7 px per metre
# driven at 8 heights, 18 at 5).
STILL_NEAR_H = 8.0
STILL_HELD_S = 1.0
STILL_DRIFT_PX = 1.0
# A point that is lost and taken again at the same pixel (within STILL_DRIFT_PX) this many
# times over STILL_HELD_S, while the camera moved, is seen to stand still too: a timestamp's
# glyphs are the strongest corners of the road region, and the road that flows behind them
# makes Lucas-Kanade lose them within a window, so they are never held for a second.
STILL_RETAKEN = 3


class StillMask:
    """Votes per `cell` px square of a `width` x `height` image: seen still, seen moving."""

    def __init__(self, width: int, height: int, cell: int, enabled: bool = True):
        self.cell = cell
        self.enabled = enabled
        shape = (math.ceil(height / cell), math.ceil(width / cell))
        self._still = np.zeros(shape, np.int32)
        self._moving = np.zeros(shape, np.int32)
        self.changed = True  # since the road region was last drawn

    def vote(self, still_xy: np.ndarray, moving_xy: np.ndarray) -> None:
        """One window's points (K, 2) px seen still and seen moving with the road."""
        if not self.enabled:
            return
        c = self.cell
        for xy, votes in ((still_xy, self._still), (moving_xy, self._moving)):
            if len(xy):
                np.add.at(votes, grid_index(xy, votes.shape, c), 1)
                self.changed = True

    def cells(self) -> np.ndarray:
        """(rows, cols) bool: the cells left out of the road."""
        return (self._still >= STILL_VOTES) & (self._still > 2 * self._moving)

    def outside(self, xy: np.ndarray) -> np.ndarray:
        """(N,) bool: the points (N, 2) px that are not in a still cell."""
        still = self.cells()
        if not still.any():
            return np.ones(len(xy), bool)
        return ~still[grid_index(xy, still.shape, self.cell)]


class RetakenSpots:
    """Where corners were taken, pixel by pixel, to see a corner taken again and again at the
    same pixel: a streak per pixel (its first and last take, s, and the takes in it), joined
    by a take within STILL_DRIFT_PX of it while its last take is under STILL_HELD_S old."""

    def __init__(self, width: int, height: int):
        self._since = np.full((height, width), np.nan, np.float32)
        self._last = np.full((height, width), np.nan, np.float32)
        self._count = np.zeros((height, width), np.uint8)

    def take(self, xy: np.ndarray, time: float) -> np.ndarray:
        """Record corners (K, 2) px taken at `time` (s); returns (K,) s, for each the time its
        streak began if its pixel has now been taken STILL_RETAKEN times or more over
        STILL_HELD_S or more, else NaN."""
        if len(xy) == 0:
            return np.zeros(0)
        h, w = self._count.shape
        yi, xi = grid_index(xy, (h, w))
        r = int(math.floor(STILL_DRIFT_PX))
        dy, dx = (a.ravel() for a in np.mgrid[-r:r + 1, -r:r + 1])
        ny = np.clip(yi[:, None] + dy, 0, h - 1)
        nx = np.clip(xi[:, None] + dx, 0, w - 1)
        with np.errstate(invalid="ignore"):  # NaN: never taken
            live = self._last[ny, nx] >= time - STILL_HELD_S
        # a take joins the earliest live streak near it (the streak stays where it began,
        # so a corner that drifts leaves it), or begins its own
        since = np.where(live, self._since[ny, nx], np.inf)
        j = np.argmin(since, axis=1)
        rows = np.arange(len(xy))
        joined = live[rows, j]
        cy = np.where(joined, ny[rows, j], yi)
        cx = np.where(joined, nx[rows, j], xi)
        count = np.where(joined, self._count[cy, cx].astype(np.int64) + 1, 1)
        began = np.where(joined, since[rows, j], time)
        self._since[cy, cx] = began
        self._last[cy, cx] = time
        self._count[cy, cx] = np.minimum(count, 255)
        again = (count >= STILL_RETAKEN) & (time - began >= STILL_HELD_S)
        return np.where(again, began, np.nan).astype(np.float64)
