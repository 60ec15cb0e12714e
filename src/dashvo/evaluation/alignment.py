"""Align an estimated trajectory onto the reference (none, se3, sim3, scale)."""

from __future__ import annotations

import numpy as np

from dashvo.errors import FormatError
from dashvo.trajectory.align import Alignment, umeyama

ALIGN_MODES = ("none", "se3", "sim3", "scale")


def fit_alignment(ref_pos: np.ndarray, est_pos: np.ndarray, mode: str = "sim3",
                  n_frames: int | None = None) -> Alignment:
    """Umeyama fit of est (N, 3) onto ref (N, 3) positions.

    `mode`: none (identity), se3 (rotation + translation), sim3 (+ scale), scale (scale +
    translation, no rotation). `n_frames` fits on the first n pairs only.
    """
    if mode not in ALIGN_MODES:
        raise FormatError(f"unknown alignment {mode!r} (known: {', '.join(ALIGN_MODES)})")
    if mode == "none":
        return Alignment(np.eye(3), np.zeros(3), 1.0)
    n = len(ref_pos) if n_frames is None or n_frames <= 0 else min(n_frames, len(ref_pos))
    if n < 3 and mode != "scale":
        raise FormatError(f"alignment on {n} poses: needs at least 3")
    src, dst = np.asarray(est_pos)[:n], np.asarray(ref_pos)[:n]
    if mode == "se3":
        return umeyama(src, dst, with_scale=False)
    if mode == "sim3":
        return umeyama(src, dst, with_scale=True)
    return umeyama(src, dst, with_scale=True, with_rotation=False)


def apply_alignment(al: Alignment, poses: np.ndarray) -> np.ndarray:
    """(N, 4, 4) poses -> aligned copies: R_al @ R_i, s R_al p_i + t_al."""
    out = np.array(poses, dtype=np.float64, copy=True)
    out[:, :3, :3] = al.R @ out[:, :3, :3]
    out[:, :3, 3] = al.apply(out[:, :3, 3])
    return out
