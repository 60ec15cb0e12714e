"""A window's motion with the gyro's rotation (`--imu auto`), and the run's gyro prior as it
learns the footage: time offset, axis mapping and bias from the VO's own windows.

`estimate_with_prior` runs the essential matrix as always (its rotation is what the prior
is checked against), then takes the gyro's rotation (PRIOR) or the mean of both when they
agree (FUSED) and solves the translation direction for it
(`dashvo.motion.known_rotation`). `GyroPriorSession` gives each window its prior rotation
and sees each window's VO rotation afterwards, in window order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from dashvo.config import ImuConfig, MotionConfig, PriorUse
from dashvo.motion.essential import (
    MotionContext,
    MotionEstimate,
    MotionStatus,
    RotationSource,
    estimate_motion,
    hold,
    spread_points,
)
from dashvo.motion.known_rotation import fuse_rotation, translation_given_rotation
from dashvo.telemetry.imu import fit_axis_mapping
from dashvo.trajectory.poses import rot_to_rotvec, rotation_angle_deg

if TYPE_CHECKING:  # scipy.spatial, loaded only with --imu auto
    from dashvo.telemetry.imu_prior import RotationPrior


def estimate_with_prior(pts0: np.ndarray, pts1: np.ndarray, K: np.ndarray, cfg: MotionConfig,
                        R_prior: np.ndarray | None, icfg: ImuConfig,
                        context: MotionContext | None = None) -> MotionEstimate:
    """Motion between views from (N, 2) undistorted pixel positions, with the window's prior
    rotation R_prior (3, 3) (view 1 -> view 0, None: the VO alone, `estimate_motion`).

    Too little parallax holds the pose as without a prior; a window the VO lost (too few
    points, no essential matrix, an implausible one) keeps its status and takes the prior's
    rotation without a translation (`turned_while_lost`). Otherwise the
    rotation is the prior's (PRIOR), or with `icfg.use` FUSED the weighted mean of the VO's
    and the prior's when they agree (`fuse_rotation`); the translation direction is solved
    for it; the rotation alone when no parallax is left once it is taken out (ROTATION).
    `context`: the motion of the windows before (`estimate_motion`).
    """
    vo = estimate_motion(pts0, pts1, K, cfg, context)
    if R_prior is None or vo.status is MotionStatus.STILL:
        return vo
    R, source = np.asarray(R_prior, dtype=np.float64), RotationSource.PRIOR
    if vo.status.lost:
        # the image told nothing (too few features, no essential matrix, an implausible
        # one): the gyro still knows how the camera turned; the position holds
        vo.R, vo.direction, vo.source = R.copy(), np.zeros(3), source
        return vo
    vo_R = vo.R if vo.moved else None
    if icfg.use == PriorUse.ORIENTATION:
        if vo_R is None:
            return vo
        return MotionEstimate(R, vo.direction, vo.status, vo.n_points, vo.inlier_ratio,
                              source, vo_R, solved_with=vo_R)
    if icfg.use == PriorUse.FUSED and vo_R is not None:
        f = fuse_rotation(vo_R, R, icfg.vo_sigma_deg, icfg.gyro_sigma_deg, icfg.fusion_gate)
        if f.agreed:
            R, source = f.R, RotationSource.FUSED
    n = vo.n_points
    if rotation_angle_deg(R) > cfg.max_rotation_deg:
        return _with(hold(MotionStatus.REJECTED, n, vo.inlier_ratio), source, vo_R)
    p0 = np.ascontiguousarray(pts0, dtype=np.float64).reshape(-1, 2)
    p1 = np.ascontiguousarray(pts1, dtype=np.float64).reshape(-1, 2)
    p0, p1 = spread_points(p0, p1, cfg)
    fit = translation_given_rotation(p0, p1, K, R,
                                     cheirality=cfg.selection == "cheirality"
                                     or cfg.allow_reverse)
    if fit is None:  # no direction for the rotation: it turned, the position holds
        lost = _with(hold(MotionStatus.FAILED, n), source, vo_R)
        lost.R = R.copy()
        return lost
    if fit.parallax_px < cfg.min_parallax:
        return MotionEstimate(R, np.zeros(3), MotionStatus.ROTATION, n, fit.inlier_ratio,
                              source, vo_R)
    c = fit.direction
    status = MotionStatus.OK
    if abs(c[0]) > cfg.sideways_ratio * abs(c[2]):
        c, status = np.zeros(3), MotionStatus.SIDEWAYS
    return MotionEstimate(R, c, status, n, fit.inlier_ratio, source, vo_R)


def _with(m: MotionEstimate, source: RotationSource, vo_R: np.ndarray | None
          ) -> MotionEstimate:
    m.source, m.vo_rotation = source, vo_R
    return m


@dataclass
class PriorChecks:
    """What the checks against the VO found: `mapping_cos` the cosine of the VO's and the
    prior's stacked window rotation vectors with the mapping in force, `offset_corr` the
    correlation of their magnitudes at the offset in force, `checks` how many were made."""

    checks: int = 0
    mapping_cos: float | None = None
    offset_corr: float | None = None
    offset_peak_s: float | None = None


@dataclass
class ImuPriorReport:
    """summary.json's `imu` section: what the gyro prior of a run was and did.

    frame: body or image (gyro and IORI); use: prior or fused; mapping (3, 3) signed
    permutation applied to the gyro's camera-axes rotation (identity: GoPro's known
    mapping); offset_s (added to telemetry times to give video times); gyro_lag_s (gyro vs
    CORI/IORI, from the telemetry); bias: the gyro bias estimate at the end (BiasEstimate:
    taken out only where significant; vo_scale the VO's rotation per unit of the gyro's);
    windows: how many windows took their rotation from the prior,
    fused, or the VO alone; dropped: why the prior was given up mid-run (None: it was not).
    """

    frame: str
    use: str
    mapping: np.ndarray
    offset_s: float
    gyro_lag_s: float
    bias: BiasEstimate
    windows: dict[str, int]
    checks: PriorChecks
    dropped: str | None = None

    @property
    def shares(self) -> dict[str, float]:
        n = sum(self.windows.values())
        return {k: (v / n if n else 0.0) for k, v in self.windows.items()}

    def to_dict(self) -> dict[str, Any]:
        c = self.checks
        return {
            "frame": self.frame, "use": self.use,
            "mapping": self.mapping.astype(int).tolist(),
            "mapping_known": _own_mapping(self.mapping),
            "offset_s": round(self.offset_s, 4), "gyro_lag_s": round(self.gyro_lag_s, 4),
            "bias_deg_s": [round(float(b), 4) for b in self.bias.value],
            "bias_sigma_deg_s": [round(float(b), 4) if math.isfinite(b) else None
                                 for b in self.bias.sigma],
            "bias_applied": [bool(b) for b in self.bias.applied],
            "vo_scale": None if self.bias.vo_scale is None else [
                round(float(v), 3) for v in self.bias.vo_scale],
            "windows": dict(self.windows),
            "shares": {k: round(v, 4) for k, v in self.shares.items()},
            "checks": c.checks,
            "mapping_cos": None if c.mapping_cos is None else round(c.mapping_cos, 3),
            "offset_corr": None if c.offset_corr is None else round(c.offset_corr, 3),
            "dropped": self.dropped,
        }


@dataclass
class BiasEstimate:
    """The gyro bias as estimated from the VO (deg/s, (3,) in the prior's axes): `value`,
    its standard deviation `sigma`, `applied` per axis (it stood out of its uncertainty),
    `vo_scale` the VO's rotation per unit of the gyro's (1 + k; None before any window)."""

    value: np.ndarray = field(default_factory=lambda: np.zeros(3))
    sigma: np.ndarray = field(default_factory=lambda: np.full(3, np.inf))
    applied: np.ndarray = field(default_factory=lambda: np.zeros(3, bool))
    vo_scale: np.ndarray | None = None


@dataclass
class _BiasFit:
    """Per axis, exponentially weighted sums for d = k x + c dt (x the gyro's window rotation,
    d VO minus gyro, rad; dt s): the bias is -c."""

    memory_s: float
    s: np.ndarray = field(default_factory=lambda: np.zeros((3, 7)))  # xx xt tt dx dt dd n
    last_t: float | None = None

    def add(self, t: float, x: np.ndarray, d: np.ndarray, dt: float) -> None:
        if self.last_t is not None:
            self.s *= math.exp(-max(t - self.last_t, 0.0) / self.memory_s)
        self.last_t = t
        self.s += np.stack([x * x, x * dt, np.full(3, dt * dt), d * x, d * dt, d * d,
                            np.ones(3)], axis=1)

    def solve(self, ridge_s2: float, significance: float) -> BiasEstimate:
        """The estimate with c shrunk by `ridge_s2` (s^2, added to sum dt^2), its deviation
        from the residuals' scatter, applied where |bias| > significance * sigma."""
        out = BiasEstimate(vo_scale=np.ones(3))
        for a in range(3):
            xx, xt, tt, dx, dtt, dd, n = self.s[a]
            M = np.array([[xx, xt], [xt, tt + ridge_s2]])
            if n < 3 or abs(np.linalg.det(M)) < 1e-30:
                continue
            k, c = np.linalg.solve(M, [dx, dtt])
            rss = max(dd - k * dx - c * dtt, 0.0)
            var_w = rss / max(n - 2.0, 1.0)  # one window's scatter (rad^2)
            var_c = var_w * float(np.linalg.inv(M)[1, 1])
            out.value[a] = math.degrees(-c)
            out.sigma[a] = math.degrees(math.sqrt(var_c))
            out.applied[a] = abs(c) > significance * math.sqrt(var_c)
            assert out.vo_scale is not None
            out.vo_scale[a] = 1.0 + k
        return out


class GyroPriorSession:
    """The gyro prior over one run: each window's prior rotation (`rotation_for`), the VO's
    rotation of each window afterwards (`observe`, in window order), from which the time
    offset, the axis mapping and the bias are checked and updated as the run goes.

    The prior starts with GoPro's known axis mapping and no offset; each time the VO's
    summed rotation doubles (from `check_rotation_deg`) the offset is searched again and the
    mapping checked (`ImuConfig`). A mapping that explains nothing drops the prior: the run
    goes on with the VO alone and a warning.
    """

    def __init__(self, prior: RotationPrior, cfg: ImuConfig):
        self.prior = prior
        self.cfg = cfg
        self.warnings: list[str] = []
        self.windows = {s.value: 0 for s in RotationSource}
        self.checks = PriorChecks()
        self.dropped: str | None = None
        self._t0: list[float] = []
        self._t1: list[float] = []
        self._rv: list[np.ndarray] = []
        self._total = 0.0
        self._next_check = math.radians(cfg.check_rotation_deg)
        self._bias = _BiasFit(cfg.bias_memory_s)
        self.bias = BiasEstimate()

    @property
    def active(self) -> bool:
        return self.dropped is None

    def rotation_for(self, t0: float, t1: float) -> np.ndarray | None:
        """The prior's rotation (3, 3) of the window t0 -> t1 (video s); None when the prior
        was dropped or the gyro does not cover the window."""
        if not self.active or not self.prior.covers(t0, t1):
            return None
        return self.prior.rotation(t0, t1)

    def observe(self, t0: float, t1: float, m: MotionEstimate) -> None:
        """The window t0 -> t1 as estimated: count its source, learn from its VO rotation."""
        self.windows[m.source.value] += 1
        vo_R = m.vo_rotation if m.source != RotationSource.VO else (m.R if m.moved else None)
        if vo_R is None or m.status == MotionStatus.REJECTED or t1 <= t0:
            return
        if not self.prior.covers(t0, t1):
            return
        rv = rot_to_rotvec(vo_R)
        self._t0.append(t0)
        self._t1.append(t1)
        self._rv.append(rv)
        self._total += float(np.linalg.norm(rv))
        if self.cfg.bias and self.active:
            raw = rot_to_rotvec(self.prior.rotation(t0, t1, with_bias=False))
            d = rv - raw
            if math.degrees(float(np.linalg.norm(d))) <= self.cfg.bias_gate_deg:
                self._bias.add(t1, raw, d, t1 - t0)
                sigma_w = math.radians(self.cfg.vo_sigma_deg)
                sigma_b = math.radians(self.cfg.bias_sigma_deg_s)
                ridge = (sigma_w / sigma_b) ** 2 if sigma_b > 0 else 1e12
                self.bias = self._bias.solve(ridge, self.cfg.bias_significance)
                self.prior.bias = np.radians(np.where(self.bias.applied, self.bias.value, 0.0))
        if (self.active and self._total >= self._next_check
                and len(self._rv) >= self.cfg.min_check_windows):
            self._next_check *= 2.0
            self.check()

    def check(self) -> None:
        """Search the time offset and check the mapping on the windows seen so far."""
        cfg, prior = self.cfg, self.prior
        t0, t1 = np.array(self._t0), np.array(self._t1)
        rv_vo = np.array(self._rv)
        self.checks.checks += 1
        if cfg.offset_search_s > 0:
            n = int(round(cfg.offset_search_s / cfg.offset_step_s))
            offsets = np.linspace(-n * cfg.offset_step_s, n * cfg.offset_step_s, 2 * n + 1)
            # With a mapping known (the camera's own, or one an earlier check confirmed) the
            # window rotations are compared as signed vectors through it: their magnitudes
            # alone cannot tell a turn from its mirror image and correlate almost as well half
            # a second away on a walk (max-heromode.mp4: 0.98 at -0.22 s against 0.95 at 0,
            # where the vectors peak at 0 and fall to 0.7 by 0.1 s). The magnitudes, which
            # need no mapping, until one is known.
            known = (_own_mapping(prior.mapping)
                     or (self.checks.mapping_cos or 0.0) >= cfg.min_mapping_cos)
            found = _best_offset(prior, t0, t1, offsets, rv_vo,
                                 prior.mapping if known else None)
            if found is not None:
                best_off, best_corr, r_here = found
                self.checks.offset_peak_s = best_off
                # move only to a peak that explains clearly more: a flat top is noise
                gain = 1.0 - (1.0 - best_corr ** 2) / max(1.0 - r_here ** 2, 1e-12)
                if best_corr >= cfg.min_offset_corr and gain >= cfg.min_offset_gain:
                    prior.offset = best_off
                    r_here = best_corr
                self.checks.offset_corr = r_here
        rv_p = prior.rotvecs(t0, t1)
        cos = _cosine(rv_vo, rv_p @ prior.mapping.T)
        self.checks.mapping_cos = cos
        if cos >= cfg.min_mapping_cos:
            return
        P, _ = fit_axis_mapping(rv_vo, rv_p)
        cos_p = _cosine(rv_vo, rv_p @ P.T)
        if cos_p >= cfg.min_mapping_cos:
            self.warnings.append(
                f"imu: the gyro's axes as mapped do not follow the image (cosine {cos:.2f}); "
                f"using the axis mapping fitted to the VO ({P.astype(int).tolist()}, cosine "
                f"{cos_p:.2f})")
            prior.mapping = P
            self.checks.mapping_cos = cos_p
            return
        self.dropped = (f"the gyro's rotations do not follow the image's (cosine {cos:.2f}, "
                        f"{cos_p:.2f} with the best axis mapping, after {len(rv_vo)} windows)")
        self.warnings.append(f"imu: {self.dropped}; the VO alone from here on")

    def report(self, use: PriorUse) -> ImuPriorReport:
        return ImuPriorReport(
            self.prior.frame.value, use.value, self.prior.mapping.copy(), self.prior.offset,
            self.prior.gyro_lag, self.bias, dict(self.windows), self.checks, self.dropped)


def _best_offset(prior: RotationPrior, t0: np.ndarray, t1: np.ndarray, offsets: np.ndarray,
                 rv_vo: np.ndarray, mapping: np.ndarray | None
                 ) -> tuple[float, float, float] | None:
    """(offset s, its correlation, the correlation at the offset in force) of the offset
    among `offsets` at which the prior's window rotations correlate best with the VO's
    `rv_vo` (K, 3): the components of the VO's and of the prior's mapped through `mapping`
    (3, 3) when it is given, else both rotations' magnitudes. None when either side does not
    vary."""
    def series(rv_prior: np.ndarray) -> np.ndarray:
        return (np.linalg.norm(rv_prior, axis=1) if mapping is None
                else (rv_prior @ mapping.T).ravel())

    vo = np.linalg.norm(rv_vo, axis=1) if mapping is None else rv_vo.ravel()
    if np.std(vo) == 0:
        return None
    best_corr, best_off = -math.inf, prior.offset
    for off in offsets:
        m = series(prior.rotvecs(t0, t1, offset=float(off)))
        if np.std(m) == 0:
            continue
        corr = float(np.corrcoef(m, vo)[0, 1])
        if corr > best_corr:
            best_corr, best_off = corr, float(off)
    if not math.isfinite(best_corr):
        return None
    here = series(prior.rotvecs(t0, t1))
    r_here = float(np.corrcoef(here, vo)[0, 1]) if np.std(here) > 0 else 0.0
    return best_off, best_corr, r_here


def _own_mapping(mapping: np.ndarray) -> bool:
    """Whether an axis mapping (3, 3) is the camera's own (GoPro's, already applied)."""
    return bool(np.array_equal(mapping, np.eye(3)))


def _cosine(a: np.ndarray, b: np.ndarray) -> float:
    """The cosine between stacked vectors a, b (K, 3)."""
    den = math.sqrt(float(np.sum(a * a)) * float(np.sum(b * b)))
    return float(np.sum(a * b)) / den if den > 0 else 0.0


def turned_while_lost(m: MotionEstimate) -> bool:
    """Whether a lost window still carries a rotation (the gyro's) to apply."""
    return m.status.lost and m.source is RotationSource.PRIOR
