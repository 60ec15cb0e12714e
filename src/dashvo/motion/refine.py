"""Non-linear refinement of a relative pose on the inliers of a robust essential-matrix fit.

LMedS and RANSAC return the best *minimal-sample* model; refining (R, t) by least squares on
the Sampson distance over all inliers removes most of the remaining rotation error, which
otherwise accumulates as heading drift.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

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

    sol = least_squares(residual, p0, loss="huber", f_scale=1.0, method="trf", max_nfev=50,
                        x_scale="jac")
    p = sol.x
    return rotvec_to_rot(p[:3]), _direction(p[3], p[4])
