"""A GPS-fused trajectory: the VO's relative motions and GPS positions in one robust
least-squares problem (a small pose graph). Pure: arrays in, arrays out.

The model. The run is cut into segments between nodes about `node_spacing_s` apart. Node i
has a position X_i (east, north, up, m); segment i has a heading correction psi_i and a log
scale lambda_i, and one tilt (alpha, beta) is shared by the run. The VO step d_i of a segment
(its ground coordinates (x, z, -y), any unit) maps to metres as
`A_i d_i = exp(lambda_i) Rz(psi_i) Rx(alpha) Ry(beta) d_i`. Residuals, each over its sigma:

- the VO step: X_{i+1} - X_i - A_i d_i (sigma: `vo_step_noise` of the step + a floor);
- a random walk on psi and lambda from segment to segment (the VO's heading and scale drift);
- for a metric VO, a weak prior lambda ~ 0 (its own scale); a weak prior on the tilt;
- each GPS point at its time: the fused position there minus the GPS, over its sigma
  (from its DOP, or `gps_sigma_m`), with Cauchy weights (iteratively reweighted) so an
  outlier pulls little.

Gauss-Newton with Levenberg-Marquardt damping on the sparse normal equations, from the robust
similarity of `dashvo.fusion.similarity`. Through a GPS gap nothing but the VO steps and the
random walks act: the VO carries the path with the scale and heading of the fused stretch
on either side. Before fusing, the GPS must describe this run: it must overlap it, move,
match the VO's shape by a similarity, not fit far better shifted in time, and (metric VO)
agree with its scale; otherwise the result says why and holds no fused path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from dashvo.errors import InputError
from dashvo.fusion.similarity import (
    GroundSimilarity,
    OffsetScan,
    robust_similarity,
    scan_time_offset,
)

# VO world (first camera: x right, y down, z forward) -> VO ground (x, z, -y), a rotation
VO_TO_GROUND = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
INLIER_Q = 3.5**2  # squared horizontal GPS error (in sigmas per axis) of an inlier


class FusionStatus(str, Enum):
    """What became of the fusion."""

    FUSED = "fused"
    MISMATCH = "mismatch"  # the GPS does not describe this run (another drive, time offset)
    TOO_LITTLE_GPS = "too-little-gps"  # too few GPS points in the run, or a GPS standing still


@dataclass
class FusionOptions:
    """Noise model and checks of `fuse_gps`. Sigmas are 1-sigma; walks per square root of s."""

    node_spacing_s: float = 0.25
    max_nodes: int = 3000  # the spacing grows on long runs: memory and time stay bounded
    vo_step_noise: float = 0.05  # share of the step length
    vo_step_floor_m: float = 0.02
    heading_walk_deg: float = 1.0  # VO heading drift, deg per sqrt(s)
    scale_walk: float = 0.03  # VO log-scale drift per sqrt(s)
    # A metric VO's own scale (log, 1-sigma over the run): 0.15 where its camera or its
    # height is a guess (a field of view, a height preset); `known_scale_sigma` where both
    # are known (a camera file or a sequence's calibration, a height given in metres): the
    # road-plane scale's path lengths on the shared KITTI drives are -2.6 to +4.4 % off, and
    # a measured height adds a few percent of its own. `for_scale` picks one.
    metric_scale_sigma: float = 0.15
    known_scale_sigma: float = 0.05
    tilt_sigma_deg: float = 10.0  # the first camera's tilt against gravity
    lost_step_sigma_m: float = 50.0  # a segment where the VO lost track
    gps_sigma_m: float = 2.5  # per horizontal axis when the GPS gives no DOP
    dop_sigma_m: float = 1.5  # per horizontal axis per unit of DOP, when it does
    vertical_factor: float = 2.0  # GPS height sigma over the horizontal one
    robust_width: float = 3.0  # Cauchy width in sigmas
    fit_noise: bool = True  # GPS sigmas scaled to the similarity's residuals (>= fit_min_points)
    fit_min_points: int = 10
    # checks that the GPS belongs to the run
    max_offset_s: float = 10.0  # time offsets scanned
    offset_ratio: float = 2.0  # median distance at 0 over the best offset's: a shifted GPS
    min_offset_s: float = 0.6
    max_median_sigmas: float = 3.0  # the similarity's median distance, in GPS sigmas
    min_inlier_share: float = 0.5
    metric_scale_range: tuple[float, float] = (0.67, 1.5)  # GPS / metric VO length

    def for_scale(self, known: bool) -> FusionOptions:
        """These options with the scale prior of a metric VO whose camera and height are
        `known` (`known_scale_sigma`), or not (`metric_scale_sigma` as it is)."""
        return replace(self, metric_scale_sigma=self.known_scale_sigma) if known else self


@dataclass
class GpsFusion:
    """The outcome of `fuse_gps`. Per frame (N,): times s, `positions` east-north-up m,
    `rotations` (N, 3, 3) camera-to-ENU, `scale` m per VO unit, `heading_correction_deg`
    (the psi applied, turning the VO onto ENU), `speed` m/s or None. Per GPS point in the
    run (M,): `gps_times`, `gps_residual_m` (horizontal), `gps_inlier`. Arrays are None
    unless `status` is FUSED; `reason` says why not."""

    status: FusionStatus
    reason: str = ""
    times: np.ndarray | None = None
    positions: np.ndarray | None = None
    rotations: np.ndarray | None = None
    scale: np.ndarray | None = None
    heading_correction_deg: np.ndarray | None = None
    tilt_deg: tuple[float, float] = (0.0, 0.0)
    speed: np.ndarray | None = None
    gps_times: np.ndarray | None = None
    gps_residual_m: np.ndarray | None = None
    gps_inlier: np.ndarray | None = None
    noise_factor: float = 1.0  # the fitted GPS sigmas over the given ones
    similarity: GroundSimilarity | None = None
    offset_scan: OffsetScan | None = None
    gps_gaps_s: list[tuple[float, float]] = field(default_factory=list)
    nodes: int = 0
    iterations: int = 0

    @property
    def fused(self) -> bool:
        return self.status is FusionStatus.FUSED


def gps_sigmas(n: int, dop: np.ndarray | None, opts: FusionOptions) -> np.ndarray:
    """(n,) per-axis horizontal GPS sigmas, m: `dop_sigma_m` x DOP (at least 1) where the
    stream gives a DOP, else `gps_sigma_m`."""
    out = np.full(n, opts.gps_sigma_m)
    if dop is not None:
        d = np.asarray(dop, float)
        ok = np.isfinite(d) & (d > 0)
        out[ok] = opts.dop_sigma_m * np.maximum(d[ok], 1.0)
    return out


def fuse_gps(times: np.ndarray, positions: np.ndarray, rotations: np.ndarray,
             gps_times: np.ndarray, gps_enu: np.ndarray, gps_sigma_m: np.ndarray, *,
             metric: bool, speed: np.ndarray | None = None, lost: np.ndarray | None = None,
             options: FusionOptions | None = None) -> GpsFusion:
    """Fuse a VO run with GPS positions.

    times (N,) s increasing; positions (N, 3) VO world (first camera's frame, metres when
    `metric`, else any unit); rotations (N, 3, 3) camera-to-world; gps_times (M,) s on the
    same clock; gps_enu (M, 3) east, north, up m (up NaN where unknown); gps_sigma_m (M,)
    per-axis horizontal sigmas (`gps_sigmas`); speed (N,) the VO's speed in its unit per s,
    or None; lost (N,) bool, the frames where the VO lost track (its pose held): there the
    GPS carries the path. Returns a GpsFusion (status FUSED, MISMATCH or TOO_LITTLE_GPS).
    """
    o = options or FusionOptions()
    t = np.asarray(times, float)
    p = np.asarray(positions, float)
    R = np.asarray(rotations, float)
    gt, ge, gs = (np.asarray(a, float) for a in (gps_times, gps_enu, gps_sigma_m))
    if p.shape != (len(t), 3) or R.shape != (len(t), 3, 3):
        raise InputError(f"positions (N, 3) and rotations (N, 3, 3) for N={len(t)} times, "
                         f"got {p.shape} and {R.shape}")
    if ge.shape != (len(gt), 3) or gs.shape != (len(gt),):
        raise InputError(f"GPS positions (M, 3) and sigmas (M,) for M={len(gt)}, got "
                         f"{ge.shape} and {gs.shape}")
    if len(t) < 2 or np.any(np.diff(t) <= 0):
        raise InputError("the VO times must be at least two and increasing")
    v = p @ VO_TO_GROUND.T
    inside = (gt >= t[0]) & (gt <= t[-1]) & np.all(np.isfinite(ge[:, :2]), axis=1)
    n_in = int(inside.sum())
    if n_in < 3:
        return GpsFusion(FusionStatus.TOO_LITTLE_GPS,
                         f"{n_in} GPS point(s) within the run's {t[0]:.1f}..{t[-1]:.1f} s "
                         f"(GPS {gt.min() if len(gt) else math.nan:.1f}.."
                         f"{gt.max() if len(gt) else math.nan:.1f} s): check the time offset")
    lost_frames = np.zeros(len(t), bool) if lost is None else np.asarray(lost, bool)
    if lost_frames.shape != t.shape:
        raise InputError(f"lost must be (N,) for N={len(t)} times, got {lost_frames.shape}")
    gt, ge, gs = gt[inside], ge[inside], gs[inside]
    vg = _interp_rows(gt, t, v)
    # the VO's shape holds between tracking losses only: the checks look at the stretch
    # with the most GPS points
    piece = np.cumsum(lost_frames)
    k = np.clip(np.searchsorted(t, gt, side="right") - 1, 0, len(t) - 1)
    g_piece = piece[k]
    g_ok = ~(lost_frames[k] | lost_frames[np.minimum(k + 1, len(t) - 1)])
    if not g_ok.any():
        return GpsFusion(FusionStatus.TOO_LITTLE_GPS, "the VO lost track wherever there is GPS")
    main = int(np.bincount(g_piece[g_ok]).argmax())
    sel = g_ok & (g_piece == main)
    f_sel = (piece == main) & ~lost_frames
    sim = robust_similarity(vg[sel, :2], ge[sel, :2], gs[sel], scale=1.0 if metric else None)
    if sim is None:
        return GpsFusion(FusionStatus.TOO_LITTLE_GPS, "the GPS hardly moves over the run: "
                         "no path to fuse with", gps_times=gt[sel])
    tf = t[f_sel]
    scan = scan_time_offset(tf, v[f_sel, :2], gt[sel], ge[sel, :2], gs[sel],
                            min(o.max_offset_s, 0.5 * (tf[-1] - tf[0])),
                            scale=1.0 if metric else None)
    base = GpsFusion(FusionStatus.MISMATCH, similarity=sim, offset_scan=scan,
                     gps_times=gt[sel], gps_residual_m=sim.residuals_m, gps_inlier=sim.inliers)
    reason = _mismatch(sim, scan, float(np.median(gs)), metric, o)
    if reason:
        base.reason = reason
        return base
    sol = _Graph(t, v, gt, ge, gs, metric, sim, o, lost_frames, g_piece).solve()
    share = float(sol.inlier.mean())
    if share < o.min_inlier_share:
        base.reason = (f"only {share:.0%} of the GPS points agree with the fused path "
                       f"(median {np.median(sol.residual_m):.1f} m)")
        return base
    return _result(sol, t, v, R, gt, speed, sim, scan, o)


def _mismatch(sim: GroundSimilarity, scan: OffsetScan, sigma: float, metric: bool,
              o: FusionOptions) -> str:
    """Why the GPS does not belong to this run, or ''."""
    if scan.usable:
        at0, best, best_m = scan.at(0.0), scan.best_s, scan.best_m
        if abs(best) >= o.min_offset_s and not at0 <= o.offset_ratio * best_m + 0.1:
            return (f"the GPS fits the VO path far better shifted by {best:+.1f} s ({best_m:.2f}"
                    f" m RMS against {at0:.2f} m unshifted): check the GPS time offset")
    med = sim.median_m
    if med > o.max_median_sigmas * sigma:
        return (f"the GPS path does not match the VO's shape: median {med:.1f} m from it "
                f"after a similarity fit (GPS sigma {sigma:.1f} m): another drive?")
    share = float(sim.inliers.mean())
    if share < o.min_inlier_share:
        return f"only {share:.0%} of the GPS points match the VO's shape"
    lo, hi = o.metric_scale_range
    if metric and not lo <= sim.s <= hi:
        return (f"the GPS path is {sim.s:.2f} times the VO's metric length (expected "
                f"{lo:.2f}..{hi:.2f}): another drive or a wrong camera height?")
    return ""


def _interp_rows(tq: np.ndarray, t: np.ndarray, a: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(tq, t, a[:, c]) for c in range(a.shape[1])])


def _rz(psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(S, 3, 3) rotations about up by psi, and their derivatives."""
    c, s = np.cos(psi), np.sin(psi)
    z, one = np.zeros_like(psi), np.ones_like(psi)
    Rz = np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1),
                   np.stack([z, z, one], -1)], -2)
    dRz = np.stack([np.stack([-s, -c, z], -1), np.stack([c, -s, z], -1),
                    np.stack([z, z, z], -1)], -2)
    return Rz, dRz


def _tilt(alpha: float, beta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rx(alpha) Ry(beta) and its derivatives in alpha and beta."""
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    Rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    dRx = np.array([[0, 0, 0], [0, -sa, -ca], [0, ca, -sa]])
    Ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    dRy = np.array([[-sb, 0, cb], [0, 0, 0], [-cb, 0, -sb]])
    return Rx @ Ry, dRx @ Ry, Rx @ dRy


def _solve_spd(A: sp.csc_matrix, b: np.ndarray) -> np.ndarray:
    """A x = b for a sparse symmetric positive definite A (damped normal equations): LU in
    SuperLU's symmetric mode without pivoting, 6x faster than the general one here."""
    lu = splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
              options={"SymmetricMode": True})
    return lu.solve(b)


@dataclass
class _Solution:
    X: np.ndarray  # (K, 3)
    psi: np.ndarray  # (S,)
    lam: np.ndarray  # (S,)
    tilt: tuple[float, float]
    node_t: np.ndarray  # (K,)
    node_v: np.ndarray  # (K, 3)
    residual_m: np.ndarray  # (M,) horizontal
    inlier: np.ndarray  # (M,)
    noise_factor: float
    iterations: int


class _Graph:
    """The least-squares problem of `fuse_gps` (see the module docstring)."""

    def __init__(self, t: np.ndarray, v: np.ndarray, gt: np.ndarray, ge: np.ndarray,
                 gs: np.ndarray, metric: bool, sim: GroundSimilarity, o: FusionOptions,
                 lost: np.ndarray, g_piece: np.ndarray):
        self.o, self.metric = o, metric
        spacing = max(o.node_spacing_s, (t[-1] - t[0]) / max(o.max_nodes - 1, 1))
        idx = [0]
        for k in range(1, len(t) - 1):
            if t[k] - t[idx[-1]] >= spacing:
                idx.append(k)
        idx.append(len(t) - 1)
        nodes = np.array(idx)
        self.tn, self.vn = t[nodes], v[nodes]
        self.K = len(nodes)
        self.S = self.K - 1
        self.d = np.diff(self.vn, axis=0)
        # GPS points on their segments
        seg = np.clip(np.searchsorted(self.tn, gt, side="right") - 1, 0, self.S - 1)
        w = (gt - self.tn[seg]) / (self.tn[seg + 1] - self.tn[seg])
        vg = _interp_rows(gt, t, v)
        self.g_seg, self.g_w, self.g_y = seg, w, ge
        self.g_u = vg - (1 - w)[:, None] * self.vn[seg] - w[:, None] * self.vn[seg + 1]
        self.g_sigma = gs
        self.g_has_up = np.isfinite(ge[:, 2])
        step_m = sim.s * np.linalg.norm(self.d, axis=1)
        self.odo_sigma = o.vo_step_noise * step_m + o.vo_step_floor_m
        # a segment with a lost frame knows nothing of the motion: the GPS carries it
        seg_lost = np.add.reduceat(lost.astype(int), nodes[:-1]) > 0
        self.odo_sigma[seg_lost] = o.lost_step_sigma_m
        tm = 0.5 * (self.tn[1:] + self.tn[:-1])
        dt = np.maximum(np.diff(tm), 1e-3)
        self.psi_sigma = math.radians(o.heading_walk_deg) * np.sqrt(dt)
        self.lam_sigma = o.scale_walk * np.sqrt(dt)
        seg_dt = np.diff(self.tn)
        self.prior_sigma = o.metric_scale_sigma * np.sqrt((self.tn[-1] - self.tn[0]) / seg_dt)
        # the start: the similarity, and the GPS height around the VO's
        xy = sim.apply(self.vn[:, :2])
        # each stretch between tracking losses moved onto its GPS points (the VO held its
        # pose while lost, so the stretches after a loss start behind)
        res = ge[:, :2] - sim.apply(vg[:, :2])
        n_piece = int(np.cumsum(lost)[-1]) + 1
        off = np.full((n_piece, 2), np.nan)
        for k in np.unique(g_piece):
            off[k] = np.median(res[g_piece == k], axis=0)
        main = int(np.bincount(g_piece).argmax())
        off[main] = 0.0
        for k in range(n_piece):  # stretches without GPS keep the offset before them
            if np.isnan(off[k, 0]):
                off[k] = off[k - 1] if k > 0 else 0.0
        node_piece = np.cumsum(lost)[nodes]
        xy = xy + off[node_piece]
        g_res = np.linalg.norm(res - off[g_piece], axis=1)
        up_off = ge[self.g_has_up, 2] - sim.s * vg[self.g_has_up, 2]
        z = sim.s * self.vn[:, 2] + (float(np.median(up_off)) if len(up_off) else 0.0)
        self.p0 = np.concatenate([np.column_stack([xy, z]).ravel(),
                                  np.full(self.S, sim.theta), np.full(self.S, math.log(sim.s)),
                                  [0.0, 0.0]])
        # the GPS noise from the similarity's inliers (4 parameters, their share removed):
        # a rigid model, so the VO's drift counts as noise rather than the GPS's noise
        # being fitted away by the flexible one
        self.noise = 1.0
        if o.fit_noise and sim.inliers.sum() >= o.fit_min_points:
            per_axis = sim.inlier_rms_m / math.sqrt(2.0)
            self.noise = float(np.clip(per_axis / float(np.median(gs)), 0.2, 5.0))
        # Cauchy weights from the start's residuals: a first unweighted solve would follow
        # an outlier and settle beside it
        q0 = (g_res / (gs * self.noise)) ** 2
        self.weights = 1.0 / (1.0 + q0 / o.robust_width**2)

    # parameter layout: X (3K), psi (S), lambda (S), alpha, beta
    def _unpack(self, p: np.ndarray):
        K, S = self.K, self.S
        return (p[:3 * K].reshape(K, 3), p[3 * K:3 * K + S], p[3 * K + S:3 * K + 2 * S],
                float(p[-2]), float(p[-1]))

    def _gps_c(self) -> np.ndarray:
        """(M, 3) the GPS rows' weights: sqrt(IRLS weight) / sigma per axis."""
        sig = self.g_sigma * self.noise
        c = np.sqrt(self.weights)[:, None] / np.column_stack(
            [sig, sig, self.o.vertical_factor * sig])
        c[~self.g_has_up, 2] = 0.0
        return c

    def residuals(self, p: np.ndarray, jac: bool = True):
        """The residual vector and its sparse Jacobian."""
        X, psi, lam, al, be = self._unpack(p)
        K, S = self.K, self.S
        Rz, dRz = _rz(psi)
        T, dTa, dTb = _tilt(al, be)
        sc = np.exp(lam)
        # measurement blocks: odometry (S) then GPS (M): e = c * (a X_i + b X_i+1 + A_i u - y)
        M = len(self.g_seg)
        seg = np.concatenate([np.arange(S), self.g_seg])
        a = np.concatenate([-np.ones(S), 1 - self.g_w])
        b = np.concatenate([np.ones(S), self.g_w])
        u = np.concatenate([-self.d, self.g_u])
        y = np.concatenate([np.zeros((S, 3)), np.nan_to_num(self.g_y)])
        c = np.concatenate([np.repeat((1 / self.odo_sigma)[:, None], 3, 1), self._gps_c()])
        Tu = u @ T.T
        RTu = np.einsum("kij,kj->ki", Rz[seg], Tu)
        Au = sc[seg, None] * RTu
        e = c * (a[:, None] * X[seg] + b[:, None] * X[seg + 1] + Au - y)
        walk_psi = np.diff(psi) / self.psi_sigma
        walk_lam = np.diff(lam) / self.lam_sigma
        prior = lam / self.prior_sigma if self.metric else np.zeros(0)
        tilt_s = math.radians(self.o.tilt_sigma_deg)
        r = np.concatenate([e.ravel(), walk_psi, walk_lam, prior, [al / tilt_s, be / tilt_s]])
        if not jac:
            return r, None
        nb = S + M
        rows_e = np.arange(3 * nb).reshape(nb, 3)
        ip, il, ia = 3 * K + seg, 3 * K + S + seg, 3 * K + 2 * S
        dpsi = c * sc[seg, None] * np.einsum("kij,kj->ki", dRz[seg], Tu)
        da = c * sc[seg, None] * np.einsum("kij,kj->ki", Rz[seg], u @ dTa.T)
        db = c * sc[seg, None] * np.einsum("kij,kj->ki", Rz[seg], u @ dTb.T)
        xi = 3 * seg[:, None] + np.arange(3)
        R_, C_, V_ = [], [], []

        def add(rr, cc, vv):
            R_.append(np.ravel(rr))
            C_.append(np.ravel(cc))
            V_.append(np.ravel(vv))

        add(rows_e, xi, c * a[:, None])
        add(rows_e, xi + 3, c * b[:, None])
        add(rows_e, np.repeat(ip[:, None], 3, 1), dpsi)
        add(rows_e, np.repeat(il[:, None], 3, 1), c * Au)
        add(rows_e, np.full((nb, 3), ia), da)
        add(rows_e, np.full((nb, 3), ia + 1), db)
        r0 = 3 * nb
        k = np.arange(S - 1)
        for base, sig in ((3 * K, self.psi_sigma), (3 * K + S, self.lam_sigma)):
            add(r0 + k, base + k, -1 / sig)
            add(r0 + k, base + k + 1, 1 / sig)
            r0 += S - 1
        if self.metric:
            add(r0 + np.arange(S), 3 * K + S + np.arange(S), 1 / self.prior_sigma)
            r0 += S
        add([r0, r0 + 1], [ia, ia + 1], [1 / tilt_s, 1 / tilt_s])
        J = sp.csr_matrix((np.concatenate(V_), (np.concatenate(R_), np.concatenate(C_))),
                          shape=(len(r), len(p)))
        return r, J

    def _gps_error(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M,) horizontal distances m and squared normalised horizontal errors."""
        X, psi, lam, al, be = self._unpack(p)
        T, _, _ = _tilt(al, be)
        seg, w = self.g_seg, self.g_w
        Rz, _ = _rz(psi[seg])
        Au = np.exp(lam[seg])[:, None] * np.einsum("kij,kj->ki", Rz, self.g_u @ T.T)
        pred = (1 - w)[:, None] * X[seg] + w[:, None] * X[seg + 1] + Au
        d = np.linalg.norm(pred[:, :2] - self.g_y[:, :2], axis=1)
        return d, (d / (self.g_sigma * self.noise)) ** 2

    def _lm(self, p: np.ndarray, max_iter: int = 30) -> tuple[np.ndarray, int]:
        r, J = self.residuals(p)
        cost = float(r @ r)
        mu = 1e-4
        it = 0
        while it < max_iter:
            it += 1
            H = (J.T @ J).tocsc()
            g = J.T @ r
            diag = H.diagonal() + 1e-12
            improved = False
            for _ in range(10):
                step = _solve_spd(H + sp.diags(mu * diag, format="csc"), -g)
                pn = p + step
                rn, _ = self.residuals(pn, jac=False)
                cn = float(rn @ rn)
                if cn < cost:
                    improved = True
                    break
                mu *= 10
            if not improved:
                break
            done = cost - cn < 1e-10 * cost + 1e-12
            p, cost = pn, cn
            mu = max(mu / 10, 1e-10)
            if done:
                break
            r, J = self.residuals(p)
        return p, it

    def solve(self) -> _Solution:
        p = self.p0
        its = 0
        c2 = self.o.robust_width**2
        for _ in range(6):  # Cauchy weights until they settle
            p, it = self._lm(p)
            its += it
            _, q = self._gps_error(p)
            old = self.weights
            self.weights = 1.0 / (1.0 + q / c2)
            if np.max(np.abs(self.weights - old)) < 1e-3:
                break
        d, q = self._gps_error(p)
        X, psi, lam, al, be = self._unpack(p)
        return _Solution(X, psi, lam, (al, be), self.tn, self.vn, d, q <= INLIER_Q,
                         self.noise, its)


def _result(sol: _Solution, t: np.ndarray, v: np.ndarray, R: np.ndarray, gt: np.ndarray,
            speed: np.ndarray | None, sim: GroundSimilarity, scan: OffsetScan,
            o: FusionOptions) -> GpsFusion:
    """Per-frame fused positions, rotations, scale and speed from the nodes."""
    tn, vn, X = sol.node_t, sol.node_v, sol.X
    S = len(tn) - 1
    seg = np.clip(np.searchsorted(tn, t, side="right") - 1, 0, S - 1)
    w = (t - tn[seg]) / (tn[seg + 1] - tn[seg])
    u = v - (1 - w)[:, None] * vn[seg] - w[:, None] * vn[seg + 1]
    T, _, _ = _tilt(*sol.tilt)
    tm = 0.5 * (tn[1:] + tn[:-1])
    psi_t = np.interp(t, tm, sol.psi)
    lam_t = np.interp(t, tm, sol.lam)
    Rz_seg, _ = _rz(sol.psi[seg])
    pos = ((1 - w)[:, None] * X[seg] + w[:, None] * X[seg + 1]
           + np.exp(sol.lam[seg])[:, None] * np.einsum("kij,kj->ki", Rz_seg, u @ T.T))
    Rz_t, _ = _rz(psi_t)
    rot = np.einsum("kij,jl,lm,kmn->kin", Rz_t, T, VO_TO_GROUND, R)
    scale = np.exp(lam_t)
    if speed is not None and len(speed) == len(t):
        fused_speed = np.asarray(speed, float) * scale
    else:
        fused_speed = _speed_from_positions(t, pos)
    return GpsFusion(FusionStatus.FUSED, "", t, pos, rot, scale, np.degrees(psi_t),
                     (math.degrees(sol.tilt[0]), math.degrees(sol.tilt[1])), fused_speed, gt,
                     sol.residual_m, sol.inlier, sol.noise_factor, sim, scan,
                     gps_gaps(gt, t[0], t[-1]), len(tn), sol.iterations)


def _speed_from_positions(t: np.ndarray, pos: np.ndarray, half_s: float = 0.25) -> np.ndarray:
    """(N,) m/s: the distance over a window of +-half_s s around each frame."""
    lo = np.searchsorted(t, t - half_s)
    hi = np.clip(np.searchsorted(t, t + half_s, side="right") - 1, 0, len(t) - 1)
    dt = t[hi] - t[lo]
    dist = np.linalg.norm(pos[hi] - pos[lo], axis=1)
    return np.where(dt > 0, dist / np.where(dt > 0, dt, 1.0), np.nan)


def gps_gaps(gps_t: np.ndarray, t0: float, t1: float, min_gap_s: float = 1.5,
             factor: float = 3.0) -> list[tuple[float, float]]:
    """Stretches of [t0, t1] s without GPS: between points more than max(`min_gap_s`,
    `factor` x the median spacing) apart, and before the first / after the last point."""
    g = np.sort(np.asarray(gps_t, float))
    if len(g) == 0:
        return [(t0, t1)]
    step = float(np.median(np.diff(g))) if len(g) > 1 else 1.0
    lim = max(min_gap_s, factor * step)
    edges = np.concatenate([[t0], g, [t1]])
    return [(float(a), float(b)) for a, b in zip(edges[:-1], edges[1:]) if b - a > lim]


def enu_to_vo_world(fusion: GpsFusion) -> tuple[np.ndarray, np.ndarray]:
    """The fused path in the VO's own convention, the first camera's frame (metric):
    (N, 3) positions and (N, 3, 3) rotations, the first pose the identity."""
    assert fusion.positions is not None and fusion.rotations is not None
    B = fusion.rotations[0].T
    return (fusion.positions - fusion.positions[0]) @ B.T, np.einsum(
        "ij,kjl->kil", B, fusion.rotations)
