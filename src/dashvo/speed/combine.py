"""Combining per-point speeds into one per frame, and moving-average smoothing (pure maths)."""

from __future__ import annotations

import numpy as np


def combine_speeds(speeds: np.ndarray, method: str = "median", trim: float = 0.2) -> float:
    """One speed from the finite per-point speeds `speeds` (N,): "max" (the paper's choice),
    "median", or "trimmed" (mean after cutting `trim` of the values at each end).
    NaN when there is none."""
    s = np.asarray(speeds, dtype=np.float64)
    s = s[np.isfinite(s)]
    if s.size == 0:
        return float("nan")
    if method == "max":
        return float(s.max())
    if method == "median":
        return float(np.median(s))
    if method == "trimmed":
        s = np.sort(s)
        k = int(np.floor(trim * s.size))
        return float(s[k: s.size - k].mean()) if s.size - 2 * k > 0 else float(np.median(s))
    raise ValueError(f"unknown combination method {method!r}")


def centred_moving_average(times: np.ndarray, values: np.ndarray, valid: np.ndarray,
                           window: float) -> np.ndarray:
    """Centred moving average over time: for each sample, the mean of the valid `values` whose
    time lies within `window / 2` seconds of it (N,). Samples with no valid neighbour get NaN.
    `times` (N,) s increasing, `values` (N,), `valid` (N,) bool."""
    t = np.asarray(times, dtype=np.float64)
    x = np.where(valid, np.asarray(values, dtype=np.float64), 0.0)
    w = np.asarray(valid, dtype=np.float64)
    cx = np.concatenate([[0.0], np.cumsum(x)])
    cw = np.concatenate([[0.0], np.cumsum(w)])
    half = window / 2 + 1e-9
    lo = np.searchsorted(t, t - half, side="left")
    hi = np.searchsorted(t, t + half, side="right")
    n = cw[hi] - cw[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (cx[hi] - cx[lo]) / n
    return np.where(n > 0, out, np.nan)


def fill_carried(values: np.ndarray) -> np.ndarray:
    """NaNs replaced by the last finite value before them; leading NaNs by the first finite
    value (0 when there is none). (N,) -> (N,)."""
    v = np.asarray(values, dtype=np.float64).copy()
    finite = np.isfinite(v)
    if not finite.any():
        return np.zeros_like(v)
    idx = np.where(finite, np.arange(v.size), 0)
    np.maximum.accumulate(idx, out=idx)
    out = v[idx]
    first = int(np.argmax(finite))
    out[:first] = v[first]
    return out


class CausalMovingAverage:
    """Mean of the valid samples of the last `window` seconds (including the newest).
    Holds only those samples' (time, value) pairs."""

    def __init__(self, window: float):
        self.window = window
        self._t: list[float] = []
        self._v: list[float] = []

    def push(self, time: float, value: float | None) -> float:
        """Add a sample (`value` None or NaN: no valid sample); the current mean (NaN if none)."""
        if value is not None and np.isfinite(value):
            self._t.append(time)
            self._v.append(float(value))
        while self._t and self._t[0] < time - self.window - 1e-9:
            self._t.pop(0)
            self._v.pop(0)
        if not self._v:
            return float("nan")
        return float(np.mean(self._v))
