"""How late a reference speed comes against the visual speed: the delay that correlates them
best.

A GPS receiver's speed is the output of its navigation filter, read out and stored some time
after the motion it describes; a camera's GPMF track stamps it when stored. On the shared
GoPro walk the GPS speed correlates best with the visual speed 0.17-0.18 s later, in each of
seeds 0-4, while the visual speed follows KITTI's poses within 0.02 s (README). The delay is
reported beside the correlation at zero delay, which stays the check: the best of many delays
reads higher than a delay fixed beforehand would.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

# delays searched, either way: receivers' delays are tenths of a second, and every delay
# searched costs the clip's ends that much of its samples
MAX_LAG_S = 0.5
LAG_STEP_S = 0.01
MIN_SAMPLES = 10  # visual speeds paired with the reference at every delay searched
MIN_SPAN_S = 2.0  # and the time they span
MIN_CORR = 0.5  # below it, at its best delay, the speeds share too little to tell one


class SpeedLag(NamedTuple):
    """The delay (s; positive: the reference shows a speed after the video does) at which the
    reference speed correlates best with the visual speed, that correlation (Pearson), and the
    visual speeds paired at it."""

    lag_s: float
    corr: float
    n: int


def speed_lag(times: np.ndarray, speed: np.ndarray, ref_times: np.ndarray,
              ref_speed: np.ndarray, max_lag_s: float = MAX_LAG_S,
              step_s: float = LAG_STEP_S) -> SpeedLag | None:
    """The best delay of the reference `ref_speed` (M,) at increasing `ref_times` (M,) s against
    `speed` (N,) at `times` (N,) s, among delays of -max_lag_s..max_lag_s in steps of step_s.
    Only the visual speeds that every delay searched can pair take part, so that each delay is
    judged on the same samples. None when fewer than MIN_SAMPLES over MIN_SPAN_S are left,
    either speed is constant there, the best correlation is below MIN_CORR, or the best delay
    is an end of the search (no peak within it)."""
    t = np.asarray(times, dtype=np.float64)
    v = np.asarray(speed, dtype=np.float64)
    rt = np.asarray(ref_times, dtype=np.float64)
    rv = np.asarray(ref_speed, dtype=np.float64)
    ok = np.isfinite(rt) & np.isfinite(rv)
    rt, rv = rt[ok], rv[ok]
    if len(rt) < 2:
        return None
    keep = np.isfinite(t) & np.isfinite(v) & (t - max_lag_s >= rt[0]) & (t + max_lag_s <= rt[-1])
    t, v = t[keep], v[keep]
    if len(t) < MIN_SAMPLES or t[-1] - t[0] < MIN_SPAN_S or np.std(v) == 0:
        return None
    lags = np.arange(-round(max_lag_s / step_s), round(max_lag_s / step_s) + 1) * step_s
    vc = v - v.mean()
    r = np.full(len(lags), np.nan)
    for i, lag in enumerate(lags):  # one delay at a time: an hour's speeds stay one array
        rc = np.interp(t + lag, rt, rv)
        rc -= rc.mean()
        den = math.sqrt(float(rc @ rc) * float(vc @ vc))
        if den > 0:
            r[i] = float(rc @ vc) / den
    if not np.isfinite(r).any():
        return None
    best = int(np.nanargmax(r))
    if r[best] < MIN_CORR or best in (0, len(lags) - 1):
        return None
    return SpeedLag(float(lags[best]), float(r[best]), len(t))
