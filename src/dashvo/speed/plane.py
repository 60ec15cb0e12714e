"""Metric length of a motion window from road points under the plane-induced homography.

Pure geometry (METHOD.md, "Metric scale from the road plane"). Camera 1 -> camera 2:
`X2 = R X1 + lam t`, `R` (3, 3) and unit `t` (3,) from the essential matrix, `lam` the length
sought. The road is `n . X = h` in camera 1 (`n` unit, pointing down, `h` the camera height);
a road pixel with normalised coordinates `x1 = K^-1 (u, v, 1)` lies at `X1 = x1 h / (n . x1)`.
Its match `x2` then gives two equations linear in `lam`.

Normals are parametrised by pitch `theta` (camera tilted down: positive) and roll `phi`:
`n = (sin phi, cos phi cos theta, cos phi sin theta)`.

Arrays: `x1`, `x2` (N, 3) normalised homogeneous image points (last column 1); residuals and
thresholds in pixels (`f`: focal length in pixels turns normalised units into pixels).

A road point that was lost before the window's end gives its last position, reached a share
`frac` (N,) of the way through the window (1: tracked to the end). Within a window the camera
is taken to move at constant velocity along a straight line and to turn at a constant rate:
at share `s` its rotation is `R^s` and its translation `s R^s R^T T` (`point_motions`, made
once per window and passed as `motions`), so such a point's two equations stay linear in the
window's `lam` (or `T`). Without `motions` every point spans the window and the arithmetic is
that of the whole-window form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, TypeVar

import numpy as np

from dashvo.trajectory.poses import rot_to_rotvec, rotvec_to_rot

# Tukey's biweight: residuals beyond this many thresholds carry no weight in the refinement.
_TUKEY_C = 2.0
_CANDIDATES = 64  # per-point lengths tried as the MSAC hypothesis, at most


def ground_normal(pitch: float, roll: float = 0.0) -> np.ndarray:
    """Unit road normal (3,) in the camera frame for a camera pitched down by `pitch` and
    rolled by `roll` (radians)."""
    return np.array([math.sin(roll), math.cos(roll) * math.cos(pitch),
                     math.cos(roll) * math.sin(pitch)])


def normal_angles(n: np.ndarray) -> tuple[float, float]:
    """(pitch, roll) radians of a road normal (3,) (inverse of `ground_normal`)."""
    n = np.asarray(n, dtype=np.float64) / np.linalg.norm(n)
    return math.atan2(n[2], n[1]), math.asin(max(-1.0, min(1.0, n[0])))


def normal_perpendicular_to(n: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """`n` (3,) turned the least to be perpendicular to `direction` (3,): the road normal of a
    vehicle that drives along its road. Unchanged if `direction` is zero."""
    d = np.asarray(direction, dtype=np.float64)
    norm = np.linalg.norm(d)
    if norm < 1e-12:
        return np.asarray(n, dtype=np.float64)
    d = d / norm
    p = n - (n @ d) * d
    return p / np.linalg.norm(p)


def plane_points(x1: np.ndarray, n: np.ndarray, h: float) -> np.ndarray:
    """(N, 3) road points `X1` behind the normalised pixels `x1` (N, 3); NaN rows for pixels
    whose ray does not meet the road (at or above the horizon)."""
    d = x1 @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        X = x1 * (h / d)[:, None]
    X[d <= 1e-6] = np.nan
    return X


class PointMotions(NamedTuple):
    """Per point, the motion from a window's first camera to where the point was last seen:
    rotations `R^s` (N, 3, 3) and maps (N, 3, 3) taking the window's translation `T` (`X2 =
    R X1 + T`) to the point's, `s R^s R^T T` (see `point_motions`)."""

    rotations: np.ndarray
    maps: np.ndarray

    def subset(self, keep: np.ndarray | slice) -> PointMotions:
        """The motions of the points `keep` selects (a mask, indices or a slice)."""
        return PointMotions(self.rotations[keep], self.maps[keep])


def point_motions(R: np.ndarray, frac: np.ndarray) -> PointMotions:
    """The motions of points followed a share `frac` (N,) in (0, 1] of a window whose
    rotation is `R` (3, 3): `R^s`, and `s R^s R^T` for the translation (the camera's centre
    moves the share `s` of its way along a straight line)."""
    frac = np.asarray(frac, dtype=np.float64)
    rv = rot_to_rotvec(R)
    Rs = np.empty((len(frac), 3, 3))
    for s in np.unique(frac):  # a window's shares are few: whole frames of it
        Rs[frac == s] = R if s == 1.0 else rotvec_to_rot(s * rv)
    return PointMotions(Rs, frac[:, None, None] * (Rs @ R.T))


def _rotate(X: np.ndarray, R: np.ndarray, motions: PointMotions | None) -> np.ndarray:
    """`R X` (N, 3) for every point, or each point's own rotation of `motions`."""
    return X @ R.T if motions is None else np.einsum("nij,nj->ni", motions.rotations, X)


def _translate(T: np.ndarray, motions: PointMotions | None) -> np.ndarray:
    """The window's translation `T` (3,) as each point sees it: `T`, or `M T` (N, 3)."""
    return T if motions is None else motions.maps @ T


def moved_road_points(x1: np.ndarray, n: np.ndarray, h: float, R: np.ndarray, T: np.ndarray,
                      motions: PointMotions | None = None) -> np.ndarray:
    """(N, 3) road points behind `x1` (N, 3) in the camera where each was last seen: `R X1 +
    T`, or each point's share of that motion (`point_motions`)."""
    return _rotate(plane_points(x1, n, h), R, motions) + _translate(np.asarray(T, float), motions)


def parallax_px(x1: np.ndarray, x2: np.ndarray, R: np.ndarray, f: float,
                motions: PointMotions | None = None) -> np.ndarray:
    """(N,) pixel distance between `x2` (N, 3) and where the rotation alone takes `x1` (N, 3)
    (a point at infinity): the motion a point shows of the window's translation."""
    q = _rotate(np.asarray(x1, dtype=np.float64), R, motions)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.linalg.norm(x2[:, :2] - q[:, :2] / q[:, 2:3], axis=1) * f


def ground_axes(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(forward (3,), lateral (3,)) unit axes on the road in the camera frame: the optical axis
    laid flat on the road, and the road's rightward direction."""
    n = np.asarray(n, dtype=np.float64)
    z = np.array([0.0, 0.0, 1.0])
    forward = z - (z @ n) * n
    forward /= np.linalg.norm(forward)
    return forward, np.cross(n, forward)


_Distance = TypeVar("_Distance", float, np.ndarray)


def path_offset(b: _Distance, curvature: float) -> _Distance:
    """How far (unit of `b`) a path of `curvature` (1 / unit of `b`, positive to the right)
    runs to the side at `b` ahead of where it points now: `curvature * b^2 / 2`."""
    return 0.5 * curvature * b * b


def corridor_mask(x1: np.ndarray, n: np.ndarray, h: float, half_width: float,
                  max_distance: float, min_distance: float = 0.0,
                  curvature: float = 0.0) -> np.ndarray:
    """(N,) bool: pixels whose road point lies in the corridor ahead: within `half_width`
    camera heights of its centre line, and between `min_distance` and `max_distance` camera
    heights ahead of the point below the camera (distances in camera heights: the corridor
    does not depend on the unit of `h`). The centre line is the camera's line of sight laid on
    the road, bent by `curvature` (1 / unit of `h`, positive to the right) as the path of a
    turn bends (`path_offset`)."""
    forward, lateral = ground_axes(n)
    X = plane_points(x1, n, h) - h * np.asarray(n, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        a, b = X @ lateral, X @ forward
        a = a - path_offset(b, curvature)
        return (np.abs(a) < half_width * h) & (b < max_distance * h) & (b > min_distance * h)


def corridor_polygon(K: np.ndarray, n: np.ndarray, half_width: float, max_distance: float,
                     min_distance: float = 0.5, curvature: float = 0.0) -> np.ndarray:
    """(M, 2) pixel vertices of the corridor of `corridor_mask` (h = 1): far left, far right,
    near right, near left when straight (M = 4); bent by `curvature`, the right edge from far
    to near, then the left edge from near to far (M = 18). Near corners usually fall below the
    image."""
    forward, lateral = ground_axes(n)
    foot = np.asarray(n, dtype=np.float64)
    if curvature == 0.0:
        ab = [(-half_width, max_distance), (half_width, max_distance),
              (half_width, min_distance), (-half_width, min_distance)]
    else:
        b = np.linspace(max_distance, min_distance, 9)
        centre = path_offset(b, curvature)
        ab = [(c + half_width, d) for c, d in zip(centre, b)] \
            + [(c - half_width, d) for c, d in zip(centre[::-1], b[::-1])]
    corners = [foot + d * forward + a * lateral for a, d in ab]
    P = np.array(corners) @ K.T
    return P[:, :2] / P[:, 2:3]


def point_lengths(x1: np.ndarray, x2: np.ndarray, R: np.ndarray, t: np.ndarray,
                  n: np.ndarray, h: float) -> np.ndarray:
    """(N,) least-squares `lam` of each correspondence on its own (NaN above the horizon)."""
    return _per_point_lengths(*_length_equations(plane_points(x1, n, h) @ R.T, x2, t))


def _per_point_lengths(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) least-squares solution of each point's two equations `a lam = b` (N, 2)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return (a * b).sum(axis=1) / (a * a).sum(axis=1)


def reprojection_residuals(x1: np.ndarray, x2: np.ndarray, R: np.ndarray, t: np.ndarray,
                           n: np.ndarray, h: float, lam: float | np.ndarray,
                           f: float) -> np.ndarray:
    """Pixel distance (N,) between `x2` and where the road point of `x1` moves for length
    `lam`; `lam` (K,) gives (K, N). NaN for points that are not on the road's side."""
    return _residuals(plane_points(x1, n, h) @ R.T, x2, t, lam, f)


def _residuals(P: np.ndarray, x2: np.ndarray, t: np.ndarray, lam: float | np.ndarray,
               f: float) -> np.ndarray:
    """`reprojection_residuals` for the rotated road points `P = R X1` (N, 3); `t` (3,), or
    one per point (N, 3)."""
    lam_arr = np.asarray(lam, dtype=np.float64)
    T = (lam_arr.reshape(-1, 1) * t[None, :] if t.ndim == 1
         else lam_arr.reshape(-1, 1, 1) * t[None])
    r = _projection_distances(P, x2, T, f, np.nan)
    return r[0] if lam_arr.ndim == 0 else r


def _projection_distances(P: np.ndarray, x2: np.ndarray, T: np.ndarray, f: float,
                          behind: float) -> np.ndarray:
    """(K, N) pixel distances between `x2` (N, 3) and the projections of the points `P` (N, 3)
    moved by each translation `T` (K, 3), or by one per point (K, N, 3); `behind` where a
    moved point is not in front of the camera. Coordinate by coordinate, without (K, N, 3)
    temporaries: 4 times faster on the MSAC hypotheses than the stacked form, and the same
    numbers bit for bit."""
    Tx, Ty, Tz = (T[:, 0:1], T[:, 1:2], T[:, 2:3]) if T.ndim == 2 else \
        (T[..., 0], T[..., 1], T[..., 2])
    with np.errstate(divide="ignore", invalid="ignore"):
        qz = P[None, :, 2] + Tz
        dx = x2[None, :, 0] - (P[None, :, 0] + Tx) / qz
        dy = x2[None, :, 1] - (P[None, :, 1] + Ty) / qz
        dx *= dx
        dy *= dy
        dx += dy
        np.sqrt(dx, out=dx)
        dx *= f
    return np.where(qz > 0, dx, behind)


@dataclass(frozen=True)
class PlaneLength:
    """One window's length from its road points: `length` (unit of `h`), its standard error
    `sigma`, the points that agree with it (`inliers` of `points`), and their RMS residual
    (px); `lower` whether it is a lower surface's (`LowerSurface`) rather than the best
    MSAC length. `length` is NaN when there was nothing to measure."""

    length: float
    sigma: float
    inliers: int
    points: int
    rms_px: float
    mask: np.ndarray  # (N,) bool, the inliers
    lower: bool = False

    @property
    def ok(self) -> bool:
        return bool(np.isfinite(self.length))


def no_length(points: int) -> PlaneLength:
    return PlaneLength(math.nan, math.inf, 0, points, math.nan, np.zeros(points, bool))


def robust_length(x1: np.ndarray, x2: np.ndarray, R: np.ndarray, t: np.ndarray,
                  n: np.ndarray, h: float, f: float, threshold_px: float | np.ndarray = 1.0,
                  max_length: float = math.inf, min_inliers: int = 3,
                  allow_reverse: bool = False,
                  motions: PointMotions | None = None,
                  hypotheses: np.ndarray | None = None,
                  lower: LowerSurface | None = None) -> PlaneLength:
    """The window's length over all road candidates: MSAC over the per-point lengths (each
    a hypothesis; cost = sum of squared pixel residuals capped at the threshold; with
    `hypotheses` (N,) bool only those points choose the length, the others join its fit), then
    Tukey-weighted least squares on the reprojection error. Points that are not on the road
    (kerbs, cars, a cyclist riding ahead, the own hood) disagree and drop out; near points,
    whose image motion is largest per metre, weigh the most. A hypothesis needs at least
    `min_inliers` points within the threshold. `threshold_px` may be one per point (N,): the
    tracking error allowed grows with how far a point moved; residuals count in units of it.
    `motions`: each point's share of the window's motion (see the module's docstring).
    `lower`: where points the best length leaves out agree on a shorter one, a lower
    surface, the shorter one wins (see `LowerSurface`)."""
    N = len(x1)
    if N < min_inliers:
        return no_length(N)
    thr = np.broadcast_to(np.asarray(threshold_px, dtype=np.float64), (N,))
    P = _rotate(plane_points(x1, n, h), R, motions)
    t = _translate(t, motions)  # each point's translation per unit of the window's length
    tz = np.broadcast_to(t[..., 2], (N,))
    a, b = _length_equations(P, x2, t)
    lo = -max_length if allow_reverse else 0.0
    found = _msac_length(P, x2, t, a, b, f, thr, lo, max_length, min_inliers, hypotheses,
                         lower)
    if found is None:
        return no_length(N)
    best, start = found
    lam = _refined_length(P, x2, t, a, b, f, thr, start, min_inliers)
    took_lower = False
    if lower is not None and start != best:
        took_lower = lam is not None and bool(lower.holds(lam, best))
        if not took_lower:  # the least squares left the lower surface's ratios: not one
            lam = _refined_length(P, x2, t, a, b, f, thr, best, min_inliers)
    if lam is None or not (lo < lam < max_length):
        return no_length(N)
    res_px = _residuals(P, x2, t, lam, f)
    res = res_px / thr
    inl = np.isfinite(res) & (res < 1.0)
    k = int(inl.sum())
    if k < min_inliers:
        return no_length(N)
    z2 = P[inl, 2] + lam * tz[inl]
    # information in units of the thresholds: (px / threshold)^2 per (unit of h)^2
    info = float((((a[inl] / z2[:, None]) ** 2).sum(axis=1) / thr[inl] ** 2).sum()) * f * f
    rms = float(np.sqrt(np.mean(res_px[inl] ** 2)))
    # residual variance with at least a quarter threshold of noise: a perfect fit of three
    # points must not claim a perfect length
    var = max(float(np.mean(res[inl] ** 2)), 0.0625) * k / max(k - 1, 1)
    return PlaneLength(lam, math.sqrt(var / info), k, N, rms, inl, took_lower)


def _refined_length(P: np.ndarray, x2: np.ndarray, t: np.ndarray, a: np.ndarray,
                    b: np.ndarray, f: float, thr: np.ndarray, lam: float,
                    min_inliers: int) -> float | None:
    """`robust_length`'s Tukey-weighted least squares on the pixel error from `lam`; None
    where fewer than `min_inliers` points stay in reach or the fit breaks down."""
    tz = np.broadcast_to(t[..., 2], (len(P),))
    for _ in range(6):
        res = _residuals(P, x2, t, lam, f) / thr
        use = np.isfinite(res) & (res < _TUKEY_C)
        if use.sum() < min_inliers:
            return None
        w = (1.0 - (res[use] / _TUKEY_C) ** 2) ** 2 / thr[use] ** 2
        # pixel residual of point j ~ f (a_j lam - b_j) / Z2_j: divide the rows by Z2
        z2 = P[use, 2] + lam * tz[use]
        aw = a[use] / z2[:, None]
        bw = b[use] / z2[:, None]
        new = float((w[:, None] * aw * bw).sum() / (w[:, None] * aw * aw).sum())
        if not math.isfinite(new):
            return None
        done = abs(new - lam) < 1e-6 * max(abs(lam), 1e-9)
        lam = new
        if done:
            break
    return lam


def _msac_length(P: np.ndarray, x2: np.ndarray, t: np.ndarray, a: np.ndarray, b: np.ndarray,
                 f: float, thr: np.ndarray, lo: float, hi: float, min_inliers: int,
                 hypotheses: np.ndarray | None,
                 lower: LowerSurface | None = None) -> tuple[float, float] | None:
    """`robust_length`'s first guess: the per-point length in (`lo`, `hi`) with the least
    capped cost over the points `hypotheses` (all when None), if `min_inliers` of them agree
    with it, and the length to start from: that one, or with `lower` the shorter length of
    a lower surface where its points say there is one."""
    lam_i = _per_point_lengths(a, b)
    tried = np.isfinite(lam_i) & (lam_i > lo) & (lam_i < hi)
    if hypotheses is not None:
        tried &= hypotheses
    cands = lam_i[tried]
    if len(cands) == 0:
        return None
    if len(cands) > _CANDIDATES:
        cands = np.quantile(cands, np.linspace(0.0, 1.0, _CANDIDATES))
    scored = lam_i  # the scoring points' own lengths
    if hypotheses is not None:  # only they score: their residuals alone
        P, x2, thr = P[hypotheses], x2[hypotheses], thr[hypotheses]
        t = t if t.ndim == 1 else t[hypotheses]
        scored = lam_i[hypotheses]
    r = _residuals(P, x2, t, cands, f) / thr
    r = np.where(np.isfinite(r), r, np.inf)
    best = int(np.argmin((np.minimum(r, 1.0) ** 2).sum(axis=1)))
    if int((r[best] < 1.0).sum()) < min_inliers:
        return None
    start = best if lower is None else lower.choose(cands, r < 1.0, scored, best, min_inliers)
    return float(cands[best]), float(cands[start])


@dataclass(frozen=True)
class LowerSurface:
    """Nothing the camera sees lies below the road. Points on a surface above it, read
    through the road's plane, give a longer length than the road's own points (by h / (h -
    their height)); where they outnumber the road's (the leaves beside a narrow path, which
    are textured where the path is smooth), the best length is theirs. So where
    `min_inliers` of the points that the best length leaves out agree on a shorter length,
    between `min_ratio` and `max_ratio` of it, the least squares start from the shorter one,
    and it is taken if they stay within those ratios (`holds`): it needs the points any
    length needs, not a share of the best one's. `max_ratio`: the two must be
    different surfaces, not one length's spread; `min_ratio`: points that read much shorter
    move with the camera (its own shadow, a car ahead at nearly its speed), not below it."""

    min_ratio: float = 0.5
    max_ratio: float = 0.9

    def choose(self, cands: np.ndarray, agree: np.ndarray, own: np.ndarray, best: int,
               min_inliers: int) -> int:
        """The index among `cands` (K,) to take, given which points agree with each
        (`agree` (K, N) bool), the points' own lengths (`own` (N,)) and the best one's index:
        the candidate in the ratios with the most points that the best one leaves out and
        whose own lengths are in the ratios too, if there are `min_inliers` of them. (A
        point that moved little agrees with any short length; it must also say one.)"""
        if not cands[best] > 0:
            return best
        extra = (agree & ~agree[best] & self.holds(own, cands[best])).sum(axis=1)
        extra[~self.holds(cands, cands[best])] = 0
        k = int(np.argmax(extra))
        return k if extra[k] >= min_inliers else best

    def holds(self, length: float | np.ndarray, best: float) -> np.ndarray:
        """Whether `length` (a number or an array) is in the ratios of a lower surface below
        `best`."""
        return np.asarray((length >= self.min_ratio * best) & (length <= self.max_ratio * best))


def normal_information(x1: np.ndarray, x2: np.ndarray, R: np.ndarray, T: np.ndarray,
                       n: np.ndarray, h: float, f: float, basis: np.ndarray,
                       free: np.ndarray | None = None, step: float = 1e-4,
                       motions: PointMotions | None = None
                       ) -> tuple[np.ndarray, np.ndarray, float]:
    """What one window's road points say about the normal, with the motion left free.

    `T` (3,): the window's translation (`X2 = R X1 + T`, unit of `h`). `basis` (3, 2): two unit
    directions perpendicular to `n` along which the normal may tilt (radians). `free` (3, k):
    the directions in which `T` is left free (default: all three; its own direction alone
    frees only the length). Linearises the pixel residuals in (tilt_1, tilt_2, T moves) and
    eliminates the moves (Schur complement). Returns (delta (2,), information (2, 2) in
    1/rad^2, residual variance px^2): `n + basis @ delta` explains the points best, with
    covariance `var * inv(information)`. `motions`: as in `robust_length`."""
    T = np.asarray(T, dtype=np.float64)
    free = np.eye(3) if free is None else np.asarray(free, dtype=np.float64).reshape(3, -1)
    base = _stacked_residuals(x1, x2, R, T, n, h, f, motions)
    cols = []
    for k in range(2):
        nk = n + step * basis[:, k]
        cols.append((_stacked_residuals(x1, x2, R, T, nk / np.linalg.norm(nk), h, f, motions)
                     - base) / step)
    dT = step * max(float(np.linalg.norm(T)), 1e-3)
    for k in range(free.shape[1]):
        cols.append((_stacked_residuals(x1, x2, R, T + dT * free[:, k], n, h, f, motions)
                     - base) / dT)
    J = np.stack(cols, axis=1)
    ok = np.all(np.isfinite(J), axis=1) & np.isfinite(base)
    J, base = J[ok], base[ok]
    m = J.shape[1]
    if len(base) < m + 2:
        return np.zeros(2), np.zeros((2, 2)), math.inf
    H = J.T @ J
    g = J.T @ base
    Hmm = H[2:, 2:]
    try:
        K = np.linalg.solve(Hmm, H[2:, :2])
        kg = np.linalg.solve(Hmm, g[2:])
    except np.linalg.LinAlgError:
        return np.zeros(2), np.zeros((2, 2)), math.inf
    Haa = H[:2, :2] - H[:2, 2:] @ K
    ga = g[:2] - H[:2, 2:] @ kg
    try:
        delta = -np.linalg.solve(Haa, ga)
    except np.linalg.LinAlgError:
        return np.zeros(2), np.zeros((2, 2)), math.inf
    var = float(base @ base) / max(len(base) - m, 1)
    return delta, Haa, var


def tilted_pitch(delta: np.ndarray, information: np.ndarray, var: float,
                 sigma: float) -> float:
    """The pitch tilt (rad) of one window's road normal given what its road points say
    (`normal_information`: `delta` (2,), `information` (2, 2), `var`) and a prior of zero
    tilt with standard deviation `sigma` (rad); the roll stays as it is. The points' best
    pitch with the roll held, shrunk towards the prior by the two precisions."""
    if not (np.isfinite(var) and var > 0 and sigma > 0 and np.all(np.isfinite(delta))
            and np.all(np.isfinite(information)) and information[0, 0] > 0):
        return 0.0
    data = information[0, 0] / var
    pitch = float(delta[0] + information[0, 1] / information[0, 0] * delta[1])
    return data * pitch / (data + 1.0 / (sigma * sigma))


def tangent_basis(n: np.ndarray) -> np.ndarray:
    """(3, 2) unit directions perpendicular to the normal `n`: the first tilts it in the
    camera's y-z plane (pitch), the second towards x (roll)."""
    n = np.asarray(n, dtype=np.float64)
    e_pitch = np.cross(np.array([1.0, 0.0, 0.0]), n)
    e_pitch /= np.linalg.norm(e_pitch)
    e_roll = np.cross(n, e_pitch)
    return np.stack([e_pitch, e_roll], axis=1)


def _length_equations(P: np.ndarray, x2: np.ndarray, t: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) coefficients a, b of `a lam = b` for rotated road points `P = R X1` (N, 3);
    `t` (3,), or one per point (N, 3)."""
    a = np.stack([x2[:, 0] * t[..., 2] - t[..., 0], x2[:, 1] * t[..., 2] - t[..., 1]], axis=1)
    b = np.stack([P[:, 0] - x2[:, 0] * P[:, 2], P[:, 1] - x2[:, 1] * P[:, 2]], axis=1)
    return a, b


def _stacked_residuals(x1: np.ndarray, x2: np.ndarray, R: np.ndarray, T: np.ndarray,
                       n: np.ndarray, h: float, f: float,
                       motions: PointMotions | None = None) -> np.ndarray:
    """(2N,) signed pixel residuals (x then y) of the correspondences for translation T;
    `motions`: as in `robust_length`."""
    Q = moved_road_points(x1, n, h, R, T, motions)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = (x2[:, :2] - Q[:, :2] / Q[:, 2:3]) * f
    return d.T.ravel()


@dataclass(frozen=True)
class PlaneTranslation:
    """A window's whole translation `T` (3,) (unit of `h`, camera 1 -> camera 2 as `X2 = R X1
    + T`) from its road points alone, with the points that agree with it."""

    T: np.ndarray
    inliers: int
    points: int
    rms_px: float
    mask: np.ndarray
    cov: np.ndarray  # (3, 3) covariance of T

    @property
    def ok(self) -> bool:
        return bool(np.all(np.isfinite(self.T)))

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.T))

    @property
    def sigma(self) -> float:
        """Standard error of the length."""
        u = self.T / max(self.length, 1e-12)
        return float(np.sqrt(max(u @ self.cov @ u, 0.0)))


def travel_on_road(T: np.ndarray, R: np.ndarray, n: np.ndarray, max_tilt_deg: float,
                   allow_reverse: bool = False) -> bool:
    """Whether a translation `T` (3,) (`X2 = R X1 + T`) moves the camera as a vehicle or walker
    can: along the road of normal `n` (3,) (camera 1), within `max_tilt_deg` of its plane (the
    camera keeps its height above the road), and forward unless `allow_reverse`."""
    c = -R.T @ np.asarray(T, dtype=np.float64)  # the camera's motion in camera 1
    norm = float(np.linalg.norm(c))
    if not (norm > 0 and math.isfinite(norm)):
        return False
    c /= norm
    forward, _ = ground_axes(n)
    if not allow_reverse and float(c @ forward) <= 0:
        return False
    return abs(float(c @ n)) <= math.sin(math.radians(min(max_tilt_deg, 90.0)))


def robust_translation(x1: np.ndarray, x2: np.ndarray, R: np.ndarray, n: np.ndarray,
                       h: float, f: float, threshold_px: float | np.ndarray = 1.0,
                       min_inliers: int = 5, iterations: int = 64,
                       seed: int = 0, motions: PointMotions | None = None
                       ) -> PlaneTranslation:
    """The translation of a window whose rotation `R` is known, from road points alone: each
    road point lies at `X1 = x1 h / (n . x1)`, and `x2 x (R X1 + T) = 0` is linear in `T`.
    MSAC over pairs of points, then Tukey-weighted least squares on the reprojection error.
    For windows whose direction of travel the essential matrix could not tell (a sideways
    answer, too little baseline). Thresholds and `motions` as in `robust_length`."""
    N = len(x1)
    fail = PlaneTranslation(np.full(3, np.nan), 0, N, math.nan, np.zeros(N, bool),
                            np.full((3, 3), np.inf))
    if N < max(min_inliers, 2):
        return fail
    thr = np.broadcast_to(np.asarray(threshold_px, dtype=np.float64), (N,))
    P = _rotate(plane_points(x1, n, h), R, motions)
    A, b = _translation_equations(P, x2)
    if motions is not None:  # each point's rows act on its own share of T: A_i M_i
        A = (A.reshape(N, 2, 3) @ motions.maps).reshape(2 * N, 3)
    rng = np.random.default_rng(seed)

    def depth(T: np.ndarray) -> np.ndarray:
        """(N,) depth of each moved point in the camera where it was last seen."""
        return P[:, 2] + _translate(T, motions)[..., 2]

    def residuals(T: np.ndarray) -> np.ndarray:
        Q = P + _translate(T, motions)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.linalg.norm(x2[:, :2] - Q[:, :2] / Q[:, 2:3], axis=1) * f
        return np.where(Q[:, 2] > 0, r, np.inf)

    # every hypothesis at once: the 4 x 3 system of a pair of points, by its normal equations
    first = rng.integers(0, N, iterations)
    second = rng.integers(0, N - 1, iterations)
    pairs = np.stack([first, second + (second >= first)], axis=1)  # two different points
    rows = np.stack([2 * pairs[:, 0], 2 * pairs[:, 0] + 1, 2 * pairs[:, 1],
                     2 * pairs[:, 1] + 1], axis=1)
    Ah, bh = A[rows], b[rows]  # (K, 4, 3), (K, 4)
    AtA = np.einsum("kri,krj->kij", Ah, Ah)
    Atb = np.einsum("kri,kr->ki", Ah, bh)
    good = np.abs(np.linalg.det(AtA)) > 1e-12
    if not good.any():
        return fail
    Ts = np.linalg.solve(AtA[good], Atb[good][..., None])[..., 0]  # (K', 3)
    moves = Ts if motions is None else np.einsum("nij,kj->kni", motions.maps, Ts)
    r = _projection_distances(P, x2, moves, f, np.inf)
    cost = (np.minimum(r / thr, 1.0) ** 2).sum(axis=1)
    best = Ts[int(np.argmin(cost))]
    T = best
    for _ in range(6):
        r = residuals(T) / thr
        use = np.isfinite(r) & (r < _TUKEY_C)
        if use.sum() < min_inliers:
            return fail
        w = (1.0 - (r[use] / _TUKEY_C) ** 2) ** 2
        z = depth(T)[use] * thr[use]
        rows = np.stack([2 * np.flatnonzero(use), 2 * np.flatnonzero(use) + 1], axis=1).ravel()
        wr = np.repeat(np.sqrt(w) / z, 2)  # rows in units of each point's threshold
        T, *_ = np.linalg.lstsq(A[rows] * wr[:, None], b[rows] * wr, rcond=None)
    r_px = residuals(T)
    r = r_px / thr
    inl = np.isfinite(r) & (r < 1.0)
    k = int(inl.sum())
    if k < min_inliers:
        return fail
    rows = np.stack([2 * np.flatnonzero(inl), 2 * np.flatnonzero(inl) + 1], axis=1).ravel()
    # thresholds per unit of T
    J = A[rows] * (f / np.repeat(depth(T)[inl] * thr[inl], 2))[:, None]
    rms = float(np.sqrt(np.mean(r_px[inl] ** 2)))
    var = max(float(np.mean(r[inl] ** 2)), 0.0625) * k / max(k - 2, 1)
    try:
        cov = var * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return fail
    return PlaneTranslation(T, k, N, rms, inl, cov)


def _translation_equations(P: np.ndarray, x2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(2N, 3) A and (2N,) b of `A T = b` for rotated road points `P = R X1` (N, 3): the x
    and y rows of `x2 x (P + T) = 0`."""
    N = len(P)
    A = np.zeros((2 * N, 3))
    b = np.zeros(2 * N)
    # (P + T)_x - u (P + T)_z = 0 and (P + T)_y - v (P + T)_z = 0
    A[0::2, 0] = 1.0
    A[0::2, 2] = -x2[:, 0]
    A[1::2, 1] = 1.0
    A[1::2, 2] = -x2[:, 1]
    b[0::2] = x2[:, 0] * P[:, 2] - P[:, 0]
    b[1::2] = x2[:, 1] * P[:, 2] - P[:, 1]
    return A, b
