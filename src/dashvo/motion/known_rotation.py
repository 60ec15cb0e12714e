"""The translation direction of a window whose rotation is known (a gyro prior), and the
fusion of a known rotation with the essential matrix's. Pure geometry.

Conventions as `dashvo.motion.essential`: R (3, 3) takes view 1's axes to view 0's (the
camera's own rotation), c (3,) the unit direction of view 1's centre in view 0's frame, so
a point is X0 = R X1 + lambda c. On normalised rays x0, x1 the epipolar constraint becomes
linear in c:

    c . (x0 x (R x1)) = 0,

one row a_i = x0_i x (R x1_i) per correspondence. Two rows give c = a_i x a_j; the robust
estimate is the least median of squared Sampson errors over such pairs (OpenCV's LMedS
inlier rule, `dashvo.motion.lmeds`), then an iteratively reweighted least squares over the
inliers (the smallest eigenvector of sum w_i a_i a_i^T, w_i the Sampson weight).

    >>> fit = translation_given_rotation(p0, p1, K, R)
    >>> fit.direction, fit.inliers.mean(), fit.parallax_px
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dashvo.motion.lmeds import lmeds_inliers
from dashvo.trajectory.poses import rot_to_rotvec, rotation_angle_deg, rotvec_to_rot

_SEED = 0  # the pairs are drawn the same way every run
_DEGENERATE = 1e-9  # |a_i x a_j| of unit rows below this: the pair gives no direction


@dataclass(frozen=True)
class TranslationFit:
    """The direction of travel given the rotation: `direction` (3,) unit, view 1's centre in
    view 0's frame; `inliers` (N,) bool; `parallax_px` the median displacement (px) left once
    the rotation is taken out (near 0: a rotation in place, the direction is not defined);
    `median_error` the median squared Sampson error (normalised units) of the fit."""

    direction: np.ndarray
    inliers: np.ndarray
    parallax_px: float
    median_error: float

    @property
    def inlier_ratio(self) -> float:
        return float(self.inliers.mean()) if len(self.inliers) else 0.0


def normalised_rays(pts: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixel positions (N, 2) -> rays (N, 3) K^-1 [u, v, 1] (z = 1)."""
    p = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    return np.c_[p, np.ones(len(p))] @ np.linalg.inv(K).T


def constraint_rows(x0: np.ndarray, x1: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rows a_i = x0_i x (R x1_i) (N, 3): c . a_i = 0 for the true direction c."""
    return np.cross(x0, x1 @ np.asarray(R, dtype=np.float64).T)


def squared_sampson_known(x0: np.ndarray, x1: np.ndarray, R: np.ndarray,
                          c: np.ndarray) -> np.ndarray:
    """Squared Sampson errors (H, N) of rays x0, x1 (N, 3) under the motions (R, c_h) for
    directions c (H, 3) or (3,) (then (N,)). E = [t]x R^T with t = -R^T c (OpenCV's form)."""
    C = np.atleast_2d(np.asarray(c, dtype=np.float64))
    Rt = np.asarray(R, dtype=np.float64).T  # OpenCV's R: view 0 -> view 1
    a = constraint_rows(x0, x1, R)
    num = C @ a.T  # (H, N): -x1^T E x0
    Ex0 = -np.cross(C[:, None, :], x0[None, :, :]) @ Rt.T  # E x0 = -R^T (c x x0)
    t = -C @ Rt.T  # (H, 3)
    Etx1 = np.cross(x1[None, :, :], t[:, None, :]) @ Rt  # E^T x1 = R (x1 x t)
    den = Ex0[..., 0] ** 2 + Ex0[..., 1] ** 2 + Etx1[..., 0] ** 2 + Etx1[..., 1] ** 2
    err = num * num / np.maximum(den, 1e-30)
    return err[0] if np.ndim(c) == 1 else err


def _pairs(n: int, hypotheses: int, rng: np.random.Generator) -> np.ndarray:
    """(H, 2) index pairs i != j: every pair when there are few points, else random ones."""
    if n * (n - 1) // 2 <= hypotheses:
        i, j = np.triu_indices(n, 1)
        return np.c_[i, j]
    i = rng.integers(0, n, hypotheses)
    j = (i + rng.integers(1, n, hypotheses)) % n
    return np.c_[i, j]


def _refine(a: np.ndarray, x0: np.ndarray, x1: np.ndarray, R: np.ndarray, c: np.ndarray,
            iterations: int = 3) -> np.ndarray:
    """Reweighted least squares of c . a_i = 0 (a (M, 3)) by the Sampson weights at c."""
    for _ in range(iterations):
        err = squared_sampson_known(x0, x1, R, c)
        num = (a @ c) ** 2
        w = np.where(num > 0, err / np.maximum(num, 1e-30), 1.0)  # 1 / Sampson denominator
        w = w / (w.max() if w.max() > 0 else 1.0)
        _, vecs = np.linalg.eigh((a * w[:, None]).T @ a)
        new = vecs[:, 0]
        c = new if new @ c >= 0 else -new
    return c


def positive_depths(x0: np.ndarray, x1: np.ndarray, R: np.ndarray, c: np.ndarray) -> int:
    """How many correspondences triangulate in front of both cameras for the motion (R, c):
    lambda0 x0 = c + lambda1 R x1 in the least-squares sense, both lambdas > 0."""
    r1 = x1 @ np.asarray(R, dtype=np.float64).T
    a00 = np.einsum("ij,ij->i", x0, x0)
    a01 = -np.einsum("ij,ij->i", x0, r1)
    a11 = np.einsum("ij,ij->i", r1, r1)
    b0 = x0 @ c
    b1 = -(r1 @ c)
    det = a00 * a11 - a01 * a01
    ok = np.abs(det) > 1e-15
    safe = np.where(ok, det, 1.0)
    l0 = (b0 * a11 - a01 * b1) / safe
    l1 = (a00 * b1 - a01 * b0) / safe
    return int(np.sum(ok & (l0 > 0) & (l1 > 0)))


def derotated_parallax_px(p0: np.ndarray, x1: np.ndarray, R: np.ndarray,
                          K: np.ndarray) -> float:
    """Median distance (px) between view 0's points p0 (N, 2) and view 1's rays x1 (N, 3)
    rotated into view 0 (R x1) and projected: the motion translation alone causes."""
    r = x1 @ np.asarray(R, dtype=np.float64).T @ K.T
    front = r[:, 2] > 1e-9
    if not front.any():
        return 0.0
    q = r[front, :2] / r[front, 2:]
    return float(np.median(np.linalg.norm(q - p0[front], axis=1)))


def translation_given_rotation(pts0: np.ndarray, pts1: np.ndarray, K: np.ndarray,
                               R: np.ndarray, *, hypotheses: int = 300,
                               cheirality: bool = False) -> TranslationFit | None:
    """The direction of travel between two views whose rotation R (3, 3) is known, from
    pixel positions (N, 2) of the same features (undistorted) in camera K (3, 3).

    Least median of squares over two-point samples, then reweighted least squares on the
    inliers. The sign: forward (+z in view 0) unless `cheirality`, then the sign that puts
    more points in front of both cameras. None with fewer than 3 points or no usable pair.
    """
    p0 = np.asarray(pts0, dtype=np.float64).reshape(-1, 2)
    p1 = np.asarray(pts1, dtype=np.float64).reshape(-1, 2)
    n = len(p0)
    if n < 3:
        return None
    x0, x1 = normalised_rays(p0, K), normalised_rays(p1, K)
    a = constraint_rows(x0, x1, R)
    size = np.linalg.norm(a, axis=1)
    unit = a / np.where(size > 0, size, 1.0)[:, None]  # a pair's direction: scale-free
    pairs = _pairs(n, hypotheses, np.random.default_rng(_SEED))
    C = np.cross(unit[pairs[:, 0]], unit[pairs[:, 1]])
    norm = np.linalg.norm(C, axis=1)
    good = norm > _DEGENERATE
    if not good.any():
        return None
    C = C[good] / norm[good, None]
    err = squared_sampson_known(x0, x1, R, C)
    med = np.median(err, axis=1)
    best = int(np.argmin(med))
    inl = lmeds_inliers(err[best].astype(np.float32), model_points=2)
    if inl.sum() < 2:
        inl = np.ones(n, bool)
    c = _refine(a[inl], x0[inl], x1[inl], R, C[best])
    if cheirality:
        if positive_depths(x0[inl], x1[inl], R, -c) > positive_depths(x0[inl], x1[inl], R, c):
            c = -c
    elif c[2] < 0:
        c = -c
    final = squared_sampson_known(x0, x1, R, c)
    return TranslationFit(c, inl, derotated_parallax_px(p0, x1, R, K),
                          float(np.median(final)))


def rotation_difference_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle (deg) of R_a^T R_b."""
    return rotation_angle_deg(np.asarray(R_a).T @ np.asarray(R_b))


def weighted_rotation_mean(R_a: np.ndarray, R_b: np.ndarray, weight_b: float) -> np.ndarray:
    """The rotation a fraction `weight_b` (0..1) of the way from R_a to R_b on the geodesic
    (the weighted mean of two rotations on SO(3))."""
    rv = rot_to_rotvec(np.asarray(R_a).T @ np.asarray(R_b))
    return np.asarray(R_a) @ rotvec_to_rot(float(weight_b) * rv)


@dataclass(frozen=True)
class RotationFusion:
    """The fusion of a window's essential-matrix rotation with the prior: `R` (3, 3) the
    rotation to use; `agreed` whether they agreed within the gate (then `R` is their
    weighted mean, else the prior); `difference_deg` the angle between them."""

    R: np.ndarray
    agreed: bool
    difference_deg: float


def fuse_rotation(R_vo: np.ndarray, R_prior: np.ndarray, sigma_vo_deg: float,
                  sigma_prior_deg: float, gate: float = 3.0) -> RotationFusion:
    """Fuse the VO's rotation with the prior's (both (3, 3), same convention): when they
    differ by at most `gate` combined standard deviations, the inverse-variance weighted
    mean on SO(3); otherwise the prior (the VO's estimate is taken for an outlier).
    sigma_*_deg: each rotation's standard deviation (deg) over the window."""
    d = rotation_difference_deg(R_vo, R_prior)
    var_vo, var_prior = sigma_vo_deg ** 2, sigma_prior_deg ** 2
    if d > gate * math.sqrt(var_vo + var_prior):
        return RotationFusion(np.asarray(R_prior, dtype=np.float64), False, d)
    w_vo = var_prior / (var_vo + var_prior) if var_vo + var_prior > 0 else 0.5
    return RotationFusion(weighted_rotation_mean(R_prior, R_vo, w_vo), True, d)
