"""Non-linear refinement of a relative pose on the inliers of a robust essential-matrix fit.

LMedS and RANSAC return the best *minimal-sample* model; refining (R, t) by least squares on
the Sampson distance over all inliers removes most of the remaining rotation error, which
otherwise accumulates as heading drift.

The solver is a small Levenberg-Marquardt with Huber weights written here: scipy.optimize's
`least_squares` reaches the same minimum, but costs a few milliseconds an estimate in Python
overhead (5 parameters, a hundred residuals) and its import 10 MB of a run's memory.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dashvo.trajectory.poses import rot_to_rotvec, rotvec_to_rot


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _direction(a: float, b: float) -> np.ndarray:
    return np.array([np.cos(a) * np.sin(b), np.sin(a), np.cos(a) * np.cos(b)])


def sampson_residuals(E: np.ndarray, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
    """Sampson distances (N,) of normalised homogeneous points x0, x1 (N, 3) under E."""
    Ex0 = x0 @ E.T
    Etx1 = x1 @ E
    num = np.einsum("ij,ij->i", x1, Ex0)
    den = Ex0[:, 0] ** 2 + Ex0[:, 1] ** 2 + Etx1[:, 0] ** 2 + Etx1[:, 1] ** 2
    return num / np.sqrt(den + 1e-15)


def refine_pose(R: np.ndarray, t: np.ndarray, pts0: np.ndarray, pts1: np.ndarray,
                K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Refine R (3, 3), t (3,) (OpenCV convention X1 = R X0 + t, |t| = 1) on pixel pairs (N, 2).

    Minimises the Sampson distance with a Huber loss; returns the refined (R, t).
    """
    Kinv = np.linalg.inv(K)
    x0 = np.c_[pts0, np.ones(len(pts0))] @ Kinv.T
    x1 = np.c_[pts1, np.ones(len(pts1))] @ Kinv.T
    t = np.ravel(t) / np.linalg.norm(t)
    a0, b0 = np.arcsin(np.clip(t[1], -1, 1)), np.arctan2(t[0], t[2])
    p0 = np.r_[rot_to_rotvec(R), a0, b0]
    f = K[0, 0]

    def residual(p: np.ndarray) -> np.ndarray:
        E = _skew(_direction(p[3], p[4])) @ rotvec_to_rot(p[:3])
        return sampson_residuals(E, x0, x1) * f  # in pixels, for the loss scale

    p = _huber_lm(residual, p0)
    return rotvec_to_rot(p[:3]), _direction(p[3], p[4])


def _huber_cost(r: np.ndarray) -> float:
    """Sum of Huber losses (scale 1) of residuals r: r^2 inside 1, 2 |r| - 1 outside."""
    a = np.abs(r)
    return float(np.where(a <= 1.0, a * a, 2.0 * a - 1.0).sum())


def _huber_lm(residual: Callable[[np.ndarray], np.ndarray], p: np.ndarray,
              max_iterations: int = 50, tol: float = 1e-10) -> np.ndarray:
    """Parameters minimising the Huber cost of `residual(p)` (N,) from `p` (M,):
    Levenberg-Marquardt on the Huber weights of the current residuals (iteratively
    reweighted least squares), forward-difference Jacobian."""
    p = np.asarray(p, dtype=np.float64).copy()
    r = residual(p)
    cost = _huber_cost(r)
    damping = 1e-3
    for _ in range(max_iterations):
        h = 1.49e-8 * np.maximum(1.0, np.abs(p))
        J = np.empty((len(r), len(p)))
        for j in range(len(p)):
            q = p.copy()
            q[j] += h[j]
            J[:, j] = (residual(q) - r) / h[j]
        a = np.abs(r)
        sw = np.sqrt(np.where(a <= 1.0, 1.0, 1.0 / np.maximum(a, 1e-12)))
        Jw = J * sw[:, None]
        H = Jw.T @ Jw
        g = Jw.T @ (r * sw)
        while True:
            try:
                step = -np.linalg.solve(H + damping * np.diag(np.diag(H) + 1e-12), g)
            except np.linalg.LinAlgError:
                return p
            q = p + step
            r_new = residual(q)
            new_cost = _huber_cost(r_new) if np.all(np.isfinite(r_new)) else np.inf
            if new_cost <= cost:
                break
            damping *= 10.0
            if damping > 1e8:
                return p
        gain = cost - new_cost
        p, r, cost = q, r_new, new_cost
        damping = max(damping / 10.0, 1e-9)
        if np.linalg.norm(step) < tol * (np.linalg.norm(p) + tol) or gain <= 1e-12 * cost:
            break
    return p
