"""Absolute trajectory error on positions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dashvo.evaluation.stats import ErrorStats, error_stats


@dataclass
class ATEResult:
    """Position error per pose `errors` (N,) metres (reference units) and their stats."""

    stats: ErrorStats
    errors: np.ndarray


def ate(ref_pos: np.ndarray, est_pos: np.ndarray) -> ATEResult:
    """ATE of aligned estimate positions (N, 3) against reference positions (N, 3)."""
    e = np.linalg.norm(np.asarray(est_pos) - np.asarray(ref_pos), axis=1)
    return ATEResult(error_stats(e), e)
