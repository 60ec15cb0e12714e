"""Forward speed over time from per-window measurements: a robust Kalman filter for a live
run, and a Rauch-Tung-Striebel smoother with noise levels fitted to the run for the files.

The speed is a random walk (`accel_noise`: standard deviation of its change per square root
of a second). A window's measurement is its road-plane length over its duration, with the
length's standard error. A measurement more than `gate` standard deviations from the
prediction is rejected, unless `reset_after` such measurements in a row agree with one
another: then the filter was wrong (it started on an outlier, or the speed jumped) and starts
again from them. Windows without a measurement keep the predicted speed, so the speed is held,
never dropped to zero, through stretches without road.

The stated standard errors leave out what the plane model misses (a camera that bobs on a
walker, a road that is not flat), and how fast the speed changes depends on the footage (a
car, a walker). The causal filter scales the stated variances by what its own innovations
show; the smoother picks the speed change and the measurement noise scale that make the whole
run's measurements most likely (a robust likelihood: each measurement may be an outlier with
a small probability), then smooths with them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_OUTLIER_SHARE = 0.05  # prior share of outliers in the likelihood of the noise fit
_Q_FACTORS = (1 / 64, 1 / 16, 1 / 4, 1.0, 4.0)  # speed changes tried, times the configured one
_R_FACTORS = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0)  # measurement variance scales tried
# log-likelihood by which the backward pass must beat the forward one (an outlier costs ~8)
_BACKWARD_MARGIN = 3.0


@dataclass(frozen=True)
class FusedSpeed:
    """The filter's speed after one window: `speed` and `sigma` (unit/s), and whether the
    window's own measurement was used (`accepted`) or rejected as an outlier (`rejected`)."""

    speed: float
    sigma: float
    accepted: bool
    rejected: bool


@dataclass(frozen=True)
class SmoothedSpeeds:
    """The smoother's speed (W,) and standard error (W,) per window, and the noise it used:
    `accel_noise` (unit/s per sqrt(s)) and `noise_scale` (of the stated variances).
    `erratic`: the fit chose the largest speed change it may, i.e. consecutive windows
    disagree more than the configured speed changes allow (a poor measurement)."""

    times: np.ndarray
    speeds: np.ndarray
    sigmas: np.ndarray
    accel_noise: float
    noise_scale: float
    erratic: bool = False


class SpeedFilter:
    """Call `update(time, measurement, sigma)` once per window in time order (measurement NaN
    when the window has none), then `smoothed()`. Keeps three floats per window."""

    def __init__(self, accel_noise: float, gate: float = 3.0, reset_after: int = 3,
                 allow_reverse: bool = False, adapt: int = 10):
        self.q = accel_noise * accel_noise
        self._beta = 1.0 / adapt if adapt > 0 else 0.0
        self.noise_scale = 1.0  # the factor the stated variances are multiplied by
        self.gate = gate
        self.reset_after = reset_after
        self.allow_reverse = allow_reverse
        self.v = math.nan
        self.P = math.inf
        self._t: float | None = None
        self._pending: list[tuple[float, float]] = []  # rejected in a row: (z, sigma)
        self._excess = 1.0
        self._meas: list[tuple[float, float, float]] = []  # per window: time, z, sigma

    def update(self, time: float, z: float, sigma: float) -> FusedSpeed:
        """The speed at `time` (s) given this window's measurement `z` +- `sigma`."""
        self._meas.append((time, z, sigma))
        if self._t is not None and math.isfinite(self.v):
            self.P += self.q * max(time - self._t, 0.0)
        self._t = time
        accepted = rejected = False
        if _usable(z, sigma):
            R0 = sigma * sigma
            if math.isfinite(self.v) and self._beta > 0:
                nu = z - self.v
                ratio = min(max((nu * nu - self.P) / R0, 0.0), 4.0 * self.gate * self.gate)
                self._excess = (1 - self._beta) * self._excess + self._beta * ratio
                self.noise_scale = max(1.0, self._excess)
            step = _step(self.v, self.P, z, R0 * self.noise_scale, self.gate, self._pending,
                         self.reset_after)
            self.v, self.P, accepted, rejected, _ = step
        if not self.allow_reverse and math.isfinite(self.v):
            self.v = max(self.v, 0.0)
        sd = math.sqrt(self.P) if math.isfinite(self.P) else math.inf
        return FusedSpeed(self.v, sd, accepted, rejected)

    def smoothed(self, fit: bool = True) -> SmoothedSpeeds:
        """Every window's speed using all of them. With `fit`, the speed change and the
        measurement noise scale are those that make this run's measurements most likely (on
        a small grid around the configured speed change); else the configured ones. Windows
        before the first measurement take the first smoothed speed; NaN if there was none."""
        if not self._meas:
            z0 = np.zeros(0)
            return SmoothedSpeeds(z0, z0, z0, math.sqrt(self.q), 1.0)
        t, z, s = (np.array(c, dtype=np.float64) for c in zip(*self._meas))
        q, r = self.q, 1.0
        if fit and np.count_nonzero(np.isfinite(z) & np.isfinite(s)) >= 8:
            best = -math.inf
            for qf in _Q_FACTORS:
                for rf in _R_FACTORS:
                    ll = _forward(t, z, s, self.q * qf, rf, self.gate, self.reset_after)[1]
                    if ll > best:
                        best, q, r = ll, self.q * qf, rf
        rows, ll = _forward(t, z, s, q, r, self.gate, self.reset_after)
        vs, ps = _rts(rows)
        # A pass keeps what it starts on and rejects what disagrees until `reset_after`
        # measurements agree: begun on a few bad windows (the hood's points before they are
        # seen to stand still), it rejects the good ones after them. The same pass run
        # backwards starts on the other end; the speed is a random walk either way, so the
        # smoothed speeds of the likelier pass stand.
        rows_b, ll_b = _forward(t[-1] - t[::-1], z[::-1], s[::-1], q, r, self.gate,
                                self.reset_after)
        if ll_b > ll + _BACKWARD_MARGIN:
            vs, ps = (a[::-1] for a in _rts(rows_b))
        if not self.allow_reverse:
            vs = np.maximum(vs, 0.0)
        erratic = fit and q >= self.q * _Q_FACTORS[-1]
        return SmoothedSpeeds(t, vs, np.sqrt(ps), math.sqrt(q), r, erratic)


def _usable(z: float, sigma: float) -> bool:
    return math.isfinite(z) and math.isfinite(sigma) and sigma > 0


def _step(v: float, P: float, z: float, R: float, gate: float,
          pending: list[tuple[float, float]], reset_after: int
          ) -> tuple[float, float, bool, bool, bool]:
    """One measurement update: (v, P, accepted, rejected, restarted). `pending` holds the
    measurements rejected in a row (changed in place)."""
    if not math.isfinite(v):
        pending.clear()
        return z, R, True, False, True
    nu = z - v
    S = P + R
    if nu * nu <= gate * gate * S:
        k = P / S
        pending.clear()
        return v + k * nu, P * (1.0 - k), True, False, False
    pending.append((z, math.sqrt(R)))
    if len(pending) >= reset_after:
        zs = np.array([p[0] for p in pending[-reset_after:]])
        ss = np.array([p[1] for p in pending[-reset_after:]])
        if float(np.ptp(zs)) <= 2.0 * gate * float(np.sqrt((ss * ss).mean())):
            pending.clear()
            return float(np.median(zs)), float(np.median(ss)) ** 2, True, False, True
    return v, P, False, True, False


def _forward(t: np.ndarray, z: np.ndarray, s: np.ndarray, q: float, r_scale: float,
             gate: float, reset_after: int) -> tuple[np.ndarray, float]:
    """A whole forward pass: rows (W, 5) of prior mean, prior variance, posterior mean,
    posterior variance, restart flag; and the robust log-likelihood of the measurements.
    Where the filter restarts from measurements it had rejected, the pass is redone from the
    first of them, so that those windows belong to the new stretch."""
    rows = np.full((len(t), 5), np.nan)
    v, P = math.nan, math.inf
    pending: list[tuple[float, float]] = []
    rejected: list[int] = []  # windows of the measurements in `pending`
    scale = np.nanmedian(np.abs(z[np.isfinite(z)])) if np.isfinite(z).any() else 1.0
    flat = _OUTLIER_SHARE / (10.0 * max(float(scale), 1e-9))  # outlier density
    ll = 0.0
    prev = None
    run = 0  # measurements accepted since the pass began or last restarted
    for k in range(len(t)):
        if prev is not None and math.isfinite(v):
            P += q * max(t[k] - prev, 0.0)
        prev = t[k]
        vp, Pp, restart = v, P, False
        if _usable(z[k], s[k]):
            R = s[k] * s[k] * r_scale
            if math.isfinite(v):
                S = P + R
                nu = z[k] - v
                ll += math.log((1 - _OUTLIER_SHARE) * math.exp(-0.5 * nu * nu / S)
                               / math.sqrt(2 * math.pi * S) + flat)
            # a pass that has followed many windows needs more of them to agree before it
            # gives them up (up to twice reset_after): begun on the good windows at the far
            # end, the backward pass does not restart on the few bad ones a run can begin with
            # (the hood's points before they are seen to stand still)
            need = max(reset_after, min(run, 2 * reset_after))
            v, P, accepted, was_rejected, restart = _step(v, P, z[k], R, gate, pending, need)
            run = 1 if restart else run + int(accepted)
            if was_rejected:
                rejected.append(k)
            elif restart and rejected:
                # a jump of the speed (or a start on bad windows) is as unlikely as an
                # outlier: without that cost a pass that restarts ties with one that rejects
                ll += math.log(flat)
                run = len(rejected) + 1
                v, P = _replay(rows, t, z, s, q, r_scale, rejected + [k])
                rejected.clear()
                continue
            else:
                rejected.clear()
        v = max(v, 0.0) if math.isfinite(v) else v
        rows[k] = (vp, Pp, v, P, float(restart))
    return rows, ll


def _replay(rows: np.ndarray, t: np.ndarray, z: np.ndarray, s: np.ndarray, q: float,
            r_scale: float, windows: list[int]) -> tuple[float, float]:
    """Filter again from the first of `windows` (the measurements that restarted the
    filter), every window from there to the last of them; returns the state after it."""
    first, last = windows[0], windows[-1]
    v, P = math.nan, math.inf
    for k in range(first, last + 1):
        if math.isfinite(v):
            P += q * max(t[k] - t[k - 1], 0.0)
        vp, Pp = v, P
        if _usable(z[k], s[k]):
            R = s[k] * s[k] * r_scale
            if not math.isfinite(v):
                v, P = z[k], R
            else:
                g = P / (P + R)
                v, P = v + g * (z[k] - v), P * (1 - g)
        v = max(v, 0.0) if math.isfinite(v) else v
        rows[k] = (vp, Pp, v, P, float(k == first))
    return v, P


def _rts(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rauch-Tung-Striebel smoothing of a random walk from the forward pass `rows`."""
    vp, Pp, vf, Pf, restart = rows.T
    vs, Ps = vf.copy(), Pf.copy()
    for k in range(len(vf) - 2, -1, -1):
        if restart[k + 1] or not (np.isfinite(vf[k]) and np.isfinite(Pp[k + 1])):
            continue  # before the first measurement, or the filter restarted at k + 1
        c = Pf[k] / Pp[k + 1]
        vs[k] = vf[k] + c * (vs[k + 1] - vf[k])
        Ps[k] = Pf[k] + c * c * (Ps[k + 1] - Pp[k + 1])
    finite = np.isfinite(vs)
    if finite.any():
        first = int(np.argmax(finite))
        vs[:first], Ps[:first] = vs[first], Ps[first]
    return vs, Ps
