"""OpenCV's LMedS essential matrix (`cv2.findEssentialMat(method=cv2.LMEDS)`), the same answer
for less than half the CPU (`motion.estimator = "lmeds"`, the default).

OpenCV spends nearly all of an LMedS estimate in its five-point solver: a polynomial of
degree ten per sample, solved by an iterative root finder, about 0.3 ms a sample and 134
samples an estimate. Here the same samples are drawn (OpenCV's generator and subset rule,
reproduced below) and all of them are solved at once by an action-matrix five-point solver
(Stewenius, Engels and Nister 2006) in NumPy, which ranks them by their median squared Sampson
error. OpenCV's own solver is not exact: about 2 % of its solutions differ from the exact ones
by 1e-6 to 0.3 (unit-norm E), so ranking by exact solutions alone would pick another model now
and then. The samples whose median comes within `CONTENDER_MARGIN` of the least are therefore
solved again by OpenCV itself (`cv2.findEssentialMat` on five points returns all of a sample's
solutions, computed exactly as inside its LMedS), and the winner, its median and its inliers
come from those numbers, in OpenCV's order and with its tie rule. The result is OpenCV's
bit for bit unless OpenCV's error on a sample lowers its median by more than that margin
below the exact solutions' (never on the shared drives: tests/test_opencv_lmeds.py; once in
67 estimates of a synthetic highway with a 30 % hood, README). OpenCV's LMedS runs
itself where this could not give its answer: fewer than ten points, a sample its solver
asserts on (`degenerate_samples`: its error is the answer), a solution that is not finite.

No library exposes a batched five-point solver (OpenCV's USAC solver draws its own samples;
written here, with the generator, for that reason).
"""

from __future__ import annotations

import itertools
import math
import sys
from functools import lru_cache

import cv2
import numpy as np

MODEL_POINTS = 5
CONTENDER_MARGIN = 0.2  # samples within this share of the least median are re-solved by OpenCV
ROTATION_ONLY_PX = 0.05  # a sample a rotation explains this well is left to OpenCV's LMedS
COLLINEAR_PX = 1e-6  # and so is one on a line (its solver asserts on both)
_NEARLY_REAL = 1e-6  # eigenvalues this close to the real axis (relative) are ranked as real
_OPENCV_OUTLIER_SHARE = 0.45  # ptsetreg.cpp's LMeDS sizes its sample count for this
_OPENCV_MAX_ITERS = 1000  # cv2.findEssentialMat's default maxIters

_RNG_COEFF = 4164903690  # cv::RNG's multiply-with-carry multiplier (CV_RNG_COEFF)
_MASK32 = 0xFFFFFFFF
_MASK64 = 0xFFFFFFFFFFFFFFFF


def lmeds_sample_count(confidence: float) -> int:
    """The samples OpenCV's LMedS draws at `confidence` (RANSACUpdateNumIters at 45 %
    outliers, at least 3; 134 at 0.999)."""
    p = min(max(confidence, 0.0), 1.0)
    num = math.log(max(1.0 - p, 2.2250738585072014e-308))
    denom = 1.0 - (1.0 - _OPENCV_OUTLIER_SHARE) ** MODEL_POINTS
    denom = math.log(denom)
    n = (_OPENCV_MAX_ITERS if denom >= 0 or -num >= _OPENCV_MAX_ITERS * -denom
         else round(num / denom))
    return max(n, 3)


@lru_cache(maxsize=512)
def opencv_samples(n_points: int, count: int) -> np.ndarray:
    """(count, 5) int: the point indices of the five-point samples OpenCV's LMedS draws from
    `n_points` points (cv::RNG seeded with all ones, each index drawn again while it repeats
    one already in the sample; the essential matrix accepts every subset). Read-only."""
    state = _MASK64
    out = np.empty((count, MODEL_POINTS), np.int64)
    for s in range(count):
        idx: list[int] = []
        while len(idx) < MODEL_POINTS:
            state = ((state & _MASK32) * _RNG_COEFF + (state >> 32)) & _MASK64
            j = (state & _MASK32) % n_points
            if j not in idx:
                idx.append(j)
        out[s] = idx
    out.setflags(write=False)
    return out


def normalise(pts: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixel positions (N, 2) in normalised camera coordinates, as findEssentialMat makes them
    ((u - cx) / fx, (v - cy) / fy: the same floating-point operations)."""
    return np.c_[(pts[:, 0] - K[0, 2]) / K[0, 0], (pts[:, 1] - K[1, 2]) / K[1, 1]]


def squared_sampson(E: np.ndarray, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
    """(N,) float32 squared Sampson errors of normalised points x0 (view 0), x1 (view 1)
    (N, 2) under E (3, 3), with the operations in the order of OpenCV's callback, so that
    they equal its numbers bit for bit."""
    e = E.ravel()
    X, Y, U, V = x0[:, 0], x0[:, 1], x1[:, 0], x1[:, 1]
    ex0 = e[0] * X + e[1] * Y + e[2]
    ex1 = e[3] * X + e[4] * Y + e[5]
    ex2 = e[6] * X + e[7] * Y + e[8]
    et0 = e[0] * U + e[3] * V + e[6]
    et1 = e[1] * U + e[4] * V + e[7]
    d = U * ex0 + V * ex1 + ex2
    return (d * d / (ex0 * ex0 + ex1 * ex1 + et0 * et0 + et1 * et1)).astype(np.float32)


def _median(err: np.ndarray) -> np.ndarray:
    """The element OpenCV's LMedS calls the median: the (n // 2)-th smallest, along the last
    axis."""
    n = err.shape[-1]
    return np.partition(err, n // 2, axis=-1)[..., n // 2]


def lmeds_inliers(err: np.ndarray, median: float) -> np.ndarray:
    """OpenCV's LMedS inlier rule on squared errors (N,) float32 and their least median."""
    n = len(err)
    sigma = 2.5 * 1.4826 * (1 + 5.0 / (n - MODEL_POINTS)) * math.sqrt(median)
    sigma = max(sigma, 0.001)
    return err <= np.float32(sigma * sigma)


# The ten constraints on E = x X + y Y + z Z + w W (det E = 0, 2 E E^T E - tr(E E^T) E = 0) are
# cubics in (x, y, z, w): first the ten monomials without w, then the ten with it (w = 1:
# x^2, xy, ..., 1), which are the action matrix's basis.
_MONOMIALS = ([m for m in itertools.combinations_with_replacement(range(4), 3) if 3 not in m]
              + [m for m in itertools.combinations_with_replacement(range(4), 3) if 3 in m])
_COLUMN: dict[tuple[int, ...], int] = {m: i for i, m in enumerate(_MONOMIALS)}
_QUADRATIC: list[tuple[int, ...]] = list(itertools.combinations_with_replacement(range(4), 2))
# products of coefficients, flattened, onto monomials: two linear forms (4, 4) onto the ten
# quadratic ones, a quadratic times a linear form (10, 4) onto the twenty cubic ones
_FOLD2 = np.zeros((16, 10))
for _a, _b in itertools.product(range(4), repeat=2):
    _FOLD2[4 * _a + _b, _QUADRATIC.index(tuple(sorted((_a, _b))))] = 1.0
_FOLD3 = np.zeros((40, 20))
for _q, _m in enumerate(_QUADRATIC):
    for _c in range(4):
        _FOLD3[4 * _q + _c, _COLUMN[tuple(sorted((*_m, _c)))]] = 1.0


def _times_x(m: tuple[int, ...]) -> tuple[int, ...]:
    rest = list(m)
    rest.remove(3)
    return tuple(sorted([*rest, 0]))


# x times each basis monomial: a monomial without w (row of the eliminated system) or another
# basis monomial
_X_TIMES = np.array([_COLUMN[_times_x(m)] for m in _MONOMIALS[10:]])
_FROM_CUBIC = _X_TIMES < 10
_AT_X, _AT_Y, _AT_Z, _AT_1 = (_COLUMN[m] - 10 for m in ((0, 3, 3), (1, 3, 3), (2, 3, 3),
                                                         (3, 3, 3)))


def _real_eigenvectors(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which eigenvalues of each real matrix of A (S, 10, 10) are real (S, 10) bool, and the
    eigenvectors (S, 10, 10) (row k: eigenvector k; meaningless where not real).

    One batched call: cv2.eigenNonSymmetric one matrix at a time takes half the CPU, but
    each of its calls gives up the GIL and waits to have it back, up to a switch interval
    (5 ms) when another thread runs Python, as the pipeline's do. A nearly double real root
    can come out as a pair with a small imaginary part: within `_NEARLY_REAL` it is ranked
    (a wrong candidate costs a re-solve at most; a missing one could lose OpenCV's)."""
    lam, vec = np.linalg.eig(A)
    real = np.abs(lam.imag) <= _NEARLY_REAL * (1 + np.abs(lam.real))
    return real, vec.real.transpose(0, 2, 1)


def five_point_solutions(x0: np.ndarray, x1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All essential matrices of S five-point samples at once.

    x0, x1: (S, 5, 2) normalised points in views 0 and 1. Returns E (S, 10, 3, 3), each of
    unit Frobenius norm with x1^T E x0 = 0 on its sample, and `real` (S, 10) bool: which of a
    sample's ten solutions are real (complex ones hold their real parts). Non-finite where a
    sample is degenerate.
    """
    S = len(x0)
    X, Y, U, V = x0[..., 0], x0[..., 1], x1[..., 0], x1[..., 1]
    Q = np.stack([X * U, Y * U, U, X * V, Y * V, V, X, Y, np.ones_like(X)], axis=-1)
    # an orthonormal basis (S, 4, 9) of the null space: the last columns of Q^T's full QR
    basis = np.linalg.qr(Q.transpose(0, 2, 1), mode="complete")[0][:, :, 5:].transpose(0, 2, 1)
    E = basis.transpose(0, 2, 1).reshape(S, 3, 3, 4)  # E[s, i, j, a]: linear in (x, y, z, w)
    F = E.transpose(0, 1, 3, 2).reshape(S, 12, 3)  # [(i, a), j]
    EEt = (F @ F.transpose(0, 2, 1)).reshape(S, 3, 4, 3, 4).transpose(0, 1, 3, 2, 4)
    EEt = (EEt.reshape(S * 9, 16) @ _FOLD2).reshape(S, 3, 3, 10)  # [i, k, quadratic]
    trace = EEt[:, 0, 0] + EEt[:, 1, 1] + EEt[:, 2, 2]
    EEtE = (EEt.transpose(0, 1, 3, 2).reshape(S, 30, 3) @ E.reshape(S, 3, 12))
    # 2 E E^T E - tr(E E^T) E as [i, quadratic, (l, linear)], then one copy to
    # [(i, l), (quadratic, linear)] (long inner loops: a quarter of the time of 5-d strides)
    cubic = 2 * EEtE.reshape(S, 3, 10, 12) - trace[:, None, :, None] * E.reshape(S, 3, 1, 12)
    coeffs = np.empty((S, 10, 40))  # the ten constraints' (quadratic, linear) products
    coeffs[:, :9] = cubic.reshape(S * 3, 10, 3, 4).transpose(0, 2, 1, 3).reshape(S, 9, 40)
    r0, r1, r2 = E[:, 0], E[:, 1], E[:, 2]  # rows of E (S, 3, 4); det E = r0 . (r1 x r2)
    cross = np.stack([r1[:, (i + 1) % 3, :, None] * r2[:, (i + 2) % 3, None, :]
                      - r1[:, (i + 2) % 3, :, None] * r2[:, (i + 1) % 3, None, :]
                      for i in range(3)], axis=1)  # (S, 3, 4, 4)
    cross = (cross.reshape(S * 3, 16) @ _FOLD2).reshape(S, 3, 10)
    coeffs[:, 9] = np.einsum("siq,sic->sqc", cross, r0).reshape(S, 40)
    rows = (coeffs.reshape(S * 10, 40) @ _FOLD3).reshape(S, 10, 20)
    with np.errstate(all="ignore"):
        try:
            G = np.linalg.solve(rows[:, :, :10], rows[:, :, 10:])  # cubic_r = -G[r] . basis
        except np.linalg.LinAlgError:
            nan = np.full((S, 10, 3, 3), np.nan)
            return nan, np.zeros((S, 10), bool)
        action = np.zeros((S, 10, 10))
        action[:, _FROM_CUBIC, :] = -G[:, _X_TIMES[_FROM_CUBIC], :]
        action[:, ~_FROM_CUBIC, _X_TIMES[~_FROM_CUBIC] - 10] = 1.0
        if not np.isfinite(action).all():
            nan = np.full((S, 10, 3, 3), np.nan)
            return nan, np.zeros((S, 10), bool)
        real, vec = _real_eigenvectors(action)
        xyz = vec[:, :, [_AT_X, _AT_Y, _AT_Z]] / vec[:, :, _AT_1, None]  # (S, 10, 3)
        Es = np.einsum("skc,scn->skn", xyz, basis[:, :3]) + basis[:, None, 3]
        Es /= np.linalg.norm(Es, axis=-1, keepdims=True)
    return Es.reshape(S, 10, 3, 3), real


def degenerate_samples(p0: np.ndarray, p1: np.ndarray, K: np.ndarray, samples: np.ndarray
                       ) -> np.ndarray:
    """(S,) bool: which of the five-point `samples` (S, 5) of pixel positions p0, p1 (N, 2)
    OpenCV's solver may assert on (solvePoly's leading coefficient zero), so that OpenCV
    must run its LMedS itself to give its answer, the error included. Measured on random
    samples: it asserts where a rotation alone explains all five points to within 1e-4 px
    (a still camera, or points at infinity; 0.3 % of samples at 1e-4, none at 1e-3) and
    where the five points lie exactly on a line in either view; this flags rotations within
    `ROTATION_ONLY_PX` and lines within `COLLINEAR_PX`."""
    b0 = _bearings(p0, K)
    b1 = _bearings(p1, K)
    # A rotation keeps the angles between bearings: a pair whose cosine changes by more than
    # 4 times the angle ROTATION_ONLY_PX subtends (2 would do) rules a sample out before the
    # rotation fit.
    i, j = np.triu_indices(MODEL_POINTS, 1)
    a, b = samples[:, i], samples[:, j]
    change = np.abs(np.einsum("sk,sk->s", b0[a.ravel()], b0[b.ravel()])
                    - np.einsum("sk,sk->s", b1[a.ravel()], b1[b.ravel()]))
    tol = 4 * ROTATION_ONLY_PX / min(K[0, 0], K[1, 1])
    maybe = np.flatnonzero(~(change.reshape(len(samples), -1).max(axis=1) > tol))
    rotation_only = np.zeros(len(samples), bool)
    if len(maybe):
        rotation_only[maybe] = _rotation_explains(b0[samples[maybe]], b1[samples[maybe]],
                                                  p1[samples[maybe]], K)
    return rotation_only | _collinear(p0[samples]) | _collinear(p1[samples])


def _bearings(p: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Unit viewing rays (N, 3) of pixel positions p (N, 2)."""
    b = np.c_[p, np.ones(len(p))] @ np.linalg.inv(K).T
    return b / np.linalg.norm(b, axis=1, keepdims=True)


def _rotation_explains(b0: np.ndarray, b1: np.ndarray, p1: np.ndarray, K: np.ndarray
                       ) -> np.ndarray:
    """(S,) bool: whether the rotation that best takes rays b0 onto b1 (S, 5, 3) (Kabsch)
    lands them within ROTATION_ONLY_PX of p1 (S, 5, 2) px."""
    U, _, Vt = np.linalg.svd(b1.transpose(0, 2, 1) @ b0)
    d = np.sign(np.linalg.det(U @ Vt))
    R = U @ (Vt * np.stack([np.ones_like(d), np.ones_like(d), d], axis=1)[:, :, None])
    h = b0 @ R.transpose(0, 2, 1) @ K.T
    with np.errstate(all="ignore"):
        off = np.linalg.norm(h[..., :2] / h[..., 2:] - p1, axis=2).max(axis=1)
    return ~(off > ROTATION_ONLY_PX)  # NaN (a point behind the camera) included


def _collinear(p: np.ndarray) -> np.ndarray:
    """(S,) bool: whether the five points of each sample p (S, 5, 2) px lie within about
    `COLLINEAR_PX` of one line (the least eigenvalue of their scatter, in closed form; its
    rounding, a few 1e-16 of the scatter, counts as on the line)."""
    c = p - p.mean(axis=1, keepdims=True)
    sxx = (c[..., 0] ** 2).sum(axis=1)
    syy = (c[..., 1] ** 2).sum(axis=1)
    sxy = (c[..., 0] * c[..., 1]).sum(axis=1)
    least = 0.5 * (sxx + syy) - np.sqrt(0.25 * (sxx - syy) ** 2 + sxy ** 2)
    return least <= COLLINEAR_PX ** 2 + 1e-14 * (sxx + syy)


def opencv_own_lmeds(p0: np.ndarray, p1: np.ndarray, K: np.ndarray, confidence: float
                     ) -> tuple[np.ndarray, np.ndarray] | None:
    """`cv2.findEssentialMat(method=cv2.LMEDS)` itself, as find_essential_opencv_lmeds
    returns it (E (3, 3), inliers (N,) bool, or None)."""
    E, mask = cv2.findEssentialMat(p0, p1, K, method=cv2.LMEDS, prob=confidence)
    if E is None or E.shape[0] < 3:
        return None
    inl = np.ones(len(p0), bool) if mask is None else mask.ravel().astype(bool)
    return E[:3], inl


def _opencv_solutions(p0: np.ndarray, p1: np.ndarray, K: np.ndarray) -> list[np.ndarray]:
    """OpenCV's five-point solutions (3, 3) of one sample (its LMedS on exactly five points
    returns its solver's output as is)."""
    E, _ = cv2.findEssentialMat(p0, p1, K, method=cv2.LMEDS)
    if E is None:
        return []
    return [E[3 * k:3 * k + 3] for k in range(E.shape[0] // 3)]


def find_essential_opencv_lmeds(p0: np.ndarray, p1: np.ndarray, K: np.ndarray,
                                confidence: float = 0.999
                                ) -> tuple[np.ndarray, np.ndarray] | None:
    """(E (3, 3), inlier mask (N,) bool) of pixel positions p0, p1 (N, 2) float64 in views 0
    and 1 of camera K, as `cv2.findEssentialMat(p0, p1, K, method=cv2.LMEDS,
    prob=confidence)` gives them; None where it gives none. Raises cv2.error where it does
    (its solver on degenerate samples)."""
    n = len(p0)
    # below 2 * 5 points the median is one of the sample's own (zero but for rounding)
    if n < 2 * MODEL_POINTS or not (np.isfinite(p0).all() and np.isfinite(p1).all()):
        return opencv_own_lmeds(p0, p1, K, confidence)
    samples = opencv_samples(n, lmeds_sample_count(confidence))
    if degenerate_samples(p0, p1, K, samples).any():
        return opencv_own_lmeds(p0, p1, K, confidence)
    x0, x1 = normalise(p0, K), normalise(p1, K)
    Es, real = five_point_solutions(x0[samples], x1[samples])
    if not np.isfinite(Es[real]).all():
        return opencv_own_lmeds(p0, p1, K, confidence)
    approx = _sample_medians(Es, real, x0, x1)
    exact: dict[int, list[tuple[float, np.ndarray]]] = {}
    best = math.inf
    bound = float(approx.min())
    while True:  # until no sample not yet solved by OpenCV could come within the margin
        new = [int(s) for s in np.flatnonzero(approx <= bound * (1 + CONTENDER_MARGIN))
               if int(s) not in exact]
        if not new:
            break
        for s in new:
            idx = samples[s]
            exact[s] = [(float(_median(squared_sampson(E, x0, x1))), E)
                        for E in _opencv_solutions(p0[idx], p1[idx], K)]
        best = min((m for sols in exact.values() for m, _ in sols), default=math.inf)
        bound = max(bound, best)
    least, winner = sys.float_info.max, None  # OpenCV starts from DBL_MAX
    for s in sorted(exact):  # in OpenCV's order, with its strict "less than"
        for m, E in exact[s]:
            if m < least:
                least, winner = m, E
    if winner is None:
        return opencv_own_lmeds(p0, p1, K, confidence)
    return winner.copy(), lmeds_inliers(squared_sampson(winner, x0, x1), least)


def _sample_medians(Es: np.ndarray, real: np.ndarray, x0: np.ndarray, x1: np.ndarray
                    ) -> np.ndarray:
    """(S,) each sample's least median squared Sampson error over its real solutions Es
    (S, 10, 3, 3) at all points x0, x1 (N, 2); inf for a sample without one. For ranking
    only: float32, in one matrix product (a quarter of the time of float64 in steps)."""
    S, n = len(Es), len(x0)
    e = Es[real].reshape(-1, 9).astype(np.float32)  # (M, 9): E row by row
    M = len(e)
    X, Y, U, V = (c.astype(np.float32) for c in (x0[:, 0], x0[:, 1], x1[:, 0], x1[:, 1]))
    one = np.ones(n, np.float32)
    # rows: x1^T E x0, then (E x0)_0, (E x0)_1, (E^T x1)_0, (E^T x1)_1
    H = np.stack([X * U, Y * U, U, X * V, Y * V, V, X, Y, one, X, Y, one, U, V, one])
    W = np.zeros((M, 5, 15), np.float32)
    W[:, 0, :9] = e
    W[:, 1, 9:12] = e[:, 0:3]
    W[:, 2, 9:12] = e[:, 3:6]
    W[:, 3, 12:15] = e[:, [0, 3, 6]]
    W[:, 4, 12:15] = e[:, [1, 4, 7]]
    R = (W.reshape(5 * M, 15) @ H).reshape(M, 5, n)
    num = R[:, 0]
    den = np.einsum("mkn,mkn->mn", R[:, 1:], R[:, 1:])
    out = np.full(S, np.inf)
    np.minimum.at(out, np.nonzero(real)[0], _median(num * num / den))
    return out
