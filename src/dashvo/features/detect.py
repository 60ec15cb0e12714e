"""FAST corners on a grid of cells, refilled only where a cell runs short of features."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Cell:
    """A grid cell: pixel bounds [x0, x1) x [y0, y1), FAST threshold and feature target."""

    x0: int
    y0: int
    x1: int
    y1: int
    threshold: int
    target: int


def make_grid(width: int, height: int, rows: int, cols: int, thresholds: list[int],
              targets: list[int], border: int = 0) -> list[Cell]:
    """Cells covering the image minus `border`; per-row thresholds/targets (one value = all rows).

    A row's target is shared equally by its cells.
    """
    xs = np.linspace(border, width - border, cols + 1).round().astype(int)
    ys = np.linspace(border, height - border, rows + 1).round().astype(int)
    cells = []
    for r in range(rows):
        thr = thresholds[r] if len(thresholds) > 1 else thresholds[0]
        tgt = targets[r] if len(targets) > 1 else targets[0]
        for c in range(cols):
            cells.append(Cell(int(xs[c]), int(ys[r]), int(xs[c + 1]), int(ys[r + 1]), int(thr),
                              max(1, int(round(tgt / cols)))))
    return cells


def count_per_cell(cells: list[Cell], points: np.ndarray) -> np.ndarray:
    """Number of `points` (N, 2) inside each cell."""
    counts = np.zeros(len(cells), dtype=int)
    if len(points) == 0:
        return counts
    for i, c in enumerate(cells):
        inside = ((points[:, 0] >= c.x0) & (points[:, 0] < c.x1)
                  & (points[:, 1] >= c.y0) & (points[:, 1] < c.y1))
        counts[i] = int(inside.sum())
    return counts


def detect_in_cell(image: np.ndarray, cell: Cell, want: int, existing: np.ndarray,
                   min_distance: float, allowed: np.ndarray | None = None) -> np.ndarray:
    """Up to `want` strongest FAST corners in `cell`, at least `min_distance` from `existing`
    (M, 2) and from each other, only where `allowed` (H, W) uint8 is non-zero (None:
    anywhere). Returns (K, 2) float32 pixel positions."""
    if want <= 0:
        return np.empty((0, 2), np.float32)
    roi = image[cell.y0:cell.y1, cell.x0:cell.x1]
    mask = None if allowed is None else allowed[cell.y0:cell.y1, cell.x0:cell.x1]
    fast = cv2.FastFeatureDetector.create(threshold=cell.threshold, nonmaxSuppression=True)
    kps = fast.detect(roi, mask)
    if not kps:
        return np.empty((0, 2), np.float32)
    kps = sorted(kps, key=lambda k: -k.response)
    pts = np.array([k.pt for k in kps], dtype=np.float32) + np.array([cell.x0, cell.y0], np.float32)
    # Greedy minimum-distance selection on an occupancy grid of cell size min_distance.
    d2 = min_distance * min_distance
    chosen: list[np.ndarray] = []
    taken = existing.reshape(-1, 2).astype(np.float32)
    if len(taken):
        near = cell_neighbourhood(taken, cell, min_distance)
        taken = taken[near]
    for p in pts:
        if len(taken) and np.min(((taken - p) ** 2).sum(axis=1)) < d2:
            continue
        chosen.append(p)
        taken = np.vstack([taken, p[None]]) if len(taken) else p[None].copy()
        if len(chosen) >= want:
            break
    return np.array(chosen, dtype=np.float32).reshape(-1, 2)


def cell_neighbourhood(points: np.ndarray, cell: Cell, margin: float) -> np.ndarray:
    """Mask of `points` within `margin` of the cell (the only ones that can block a corner)."""
    return ((points[:, 0] >= cell.x0 - margin) & (points[:, 0] < cell.x1 + margin)
            & (points[:, 1] >= cell.y0 - margin) & (points[:, 1] < cell.y1 + margin))


def refill(image: np.ndarray, cells: list[Cell], live: np.ndarray, refill_ratio: float,
           min_distance: float, max_features: int, allowed: np.ndarray | None = None
           ) -> np.ndarray:
    """New corners for the cells whose live count fell below `refill_ratio * target`, only
    where `allowed` (H, W) uint8 is non-zero (None: anywhere).

    A short cell is topped up to its target; the total stays within `max_features`.
    Returns (K, 2) float32.
    """
    counts = count_per_cell(cells, live)
    budget = max_features - len(live)
    new: list[np.ndarray] = []
    existing = live.reshape(-1, 2)
    for cell, n in zip(cells, counts):
        if budget <= 0:
            break
        if n >= refill_ratio * cell.target:
            continue
        pts = detect_in_cell(image, cell, min(cell.target - n, budget), existing, min_distance,
                             allowed)
        if len(pts):
            new.append(pts)
            existing = np.vstack([existing, pts])
            budget -= len(pts)
    return np.vstack(new).astype(np.float32) if new else np.empty((0, 2), np.float32)
