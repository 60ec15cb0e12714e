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
