"""Combining per-point speeds into one per frame, and moving-average smoothing (pure maths)."""

from __future__ import annotations

import numpy as np


def combine_speeds(speeds: np.ndarray, method: str = "median", trim: float = 0.2,
                   quantile: float = 0.75) -> float:
    """One speed from the finite per-point speeds `speeds` (N,): "max" (the paper's choice),
    "median", "trimmed" (mean after cutting `trim` of the values at each end) or "quantile"
    (the `quantile` quantile: lost and lagging road points read slow far more often than
    fast, so an upper quantile corrects the median's low bias). NaN when there is none."""
    s = np.asarray(speeds, dtype=np.float64)
    s = s[np.isfinite(s)]
    if s.size == 0:
        return float("nan")
    if method == "max":
        return float(s.max())
    if method == "median":
        return float(np.median(s))
    if method == "quantile":
        return float(np.quantile(s, quantile))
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


def fill_carried(values: np.ndarray, lead: float | None = None) -> np.ndarray:
    """NaNs replaced by the last finite value before them; leading NaNs by `lead`, else the
    first finite value (0 when there is none). (N,) -> (N,)."""
    v = np.asarray(values, dtype=np.float64).copy()
    finite = np.isfinite(v)
    if not finite.any():
        return np.zeros_like(v)
    idx = np.where(finite, np.arange(v.size), 0)
    np.maximum.accumulate(idx, out=idx)
    out = v[idx]
    first = int(np.argmax(finite))
    out[:first] = v[first] if lead is None or not np.isfinite(lead) else lead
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


def fit_rate_and_shift(v0: np.ndarray, v1: np.ndarray, horizon: float,
                       min_points: int = 3, min_spread: float = 10.0) -> tuple[float, float]:
    """One frame's ground rate `k` (1/s-free: (1/(v0-vh) - 1/(v1-vh)) for all points alike)
    and common row shift `b` (px, the camera's pitch rotation between the frames) from rows
    `v0` -> `v1` (N,) px of the frame's road points: least squares on
    `v1 - v0 = b + k (v0 - vh)(v1 - vh)`, refitted once without the worst third of the points.
    (NaN, NaN) with fewer than `min_points` points or rows spread over less than `min_spread` px."""
    v0 = np.asarray(v0, dtype=np.float64)
    v1 = np.asarray(v1, dtype=np.float64)
    ok = np.isfinite(v0) & np.isfinite(v1) & (v0 > horizon) & (v1 > horizon)
    v0, v1 = v0[ok], v1[ok]
    if v0.size < min_points or np.ptp(v0) < min_spread:
        return float("nan"), float("nan")
    x = (v0 - horizon) * (v1 - horizon)
    y = v1 - v0
    use = np.ones(v0.size, dtype=bool)
    k = b = float("nan")
    for _ in range(2):
        A = np.stack([x[use], np.ones(use.sum())], axis=1)
        (k, b), *_ = np.linalg.lstsq(A, y[use], rcond=None)
        r = np.abs(y - (b + k * x))
        if v0.size >= 2 * min_points:
            use = r <= np.quantile(r, 0.67)
        else:
            break
    return float(k), float(b)
