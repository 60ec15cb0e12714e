"""The pose refinement on the Sampson distance: its own Huber Levenberg-Marquardt."""

import numpy as np
import pytest
from scipy.optimize import least_squares

from dashvo.motion.refine import _direction, _huber_cost, _skew, refine_pose, sampson_residuals
from dashvo.trajectory.poses import rot_to_rotvec, rotation_angle_deg, rotvec_to_rot

K = np.array([[700.0, 0.0, 400.0], [0.0, 700.0, 225.0], [0.0, 0.0, 1.0]])


def _two_views(seed: int, outliers: float = 0.15):
    """Pixel pairs (N, 2) of a scene seen before and after a move X1 = R X0 + t, with
    0.3 px noise and a share of wrong matches."""
    rng = np.random.default_rng(seed)
    n = 150
    X = np.c_[rng.uniform(-8, 8, n), rng.uniform(-2, 2, n), rng.uniform(5, 40, n)]
    R = rotvec_to_rot([0.01, 0.03, -0.005])
    c = np.array([0.1, -0.02, 1.0])
    t = -R @ (c / np.linalg.norm(c))
    x0 = (X @ K.T)[:, :2] / X[:, 2:3]
    X1 = X @ R.T + t
    x1 = (X1 @ K.T)[:, :2] / X1[:, 2:3]
    x0 += rng.normal(0, 0.3, x0.shape)
    x1 += rng.normal(0, 0.3, x1.shape)
    bad = rng.random(n) < outliers
    x1[bad] += rng.uniform(-15, 15, (bad.sum(), 2))
    return x0, x1, R, t


def _start(R: np.ndarray, t: np.ndarray):
    """A pose half a degree and a few degrees of direction away from the truth."""
    R0 = rotvec_to_rot([0.004, -0.006, 0.003]) @ R
    t0 = t + np.array([0.05, 0.03, 0.0])
    return R0, t0 / np.linalg.norm(t0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_refinement_recovers_the_pose_from_inliers(seed):
    """On the inliers of a robust fit (as the motion stage calls it), with pixel noise."""
    x0, x1, R, t = _two_views(seed, outliers=0.0)
    R0, t0 = _start(R, t)
    Rr, tr = refine_pose(R0, t0, x0, x1, K)
    assert rotation_angle_deg(Rr.T @ R) < 0.05
    assert np.degrees(np.arccos(np.clip(tr @ t, -1, 1))) < 1.0
    assert rotation_angle_deg(Rr.T @ R) < rotation_angle_deg(R0.T @ R) / 5


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_refinement_reaches_the_minimum_scipy_found(seed):
    """scipy's least_squares as the refinement called it before (trust region, Huber loss,
    50 evaluations, Jacobian scaling) ends at the same pose from the same start, wrong
    matches included, and the own solver's cost is not higher."""
    x0, x1, R, t = _two_views(seed)
    R0, t0 = _start(R, t)
    Rr, tr = refine_pose(R0, t0, x0, x1, K)
    Kinv = np.linalg.inv(K)
    h0 = np.c_[x0, np.ones(len(x0))] @ Kinv.T
    h1 = np.c_[x1, np.ones(len(x1))] @ Kinv.T

    def residual(p):
        E = _skew(_direction(p[3], p[4])) @ rotvec_to_rot(p[:3])
        return sampson_residuals(E, h0, h1) * K[0, 0]

    p0 = np.r_[rot_to_rotvec(R0), np.arcsin(t0[1]), np.arctan2(t0[0], t0[2])]
    sol = least_squares(residual, p0, loss="huber", f_scale=1.0, method="trf", max_nfev=50,
                        x_scale="jac")
    Rs, ts = rotvec_to_rot(sol.x[:3]), _direction(sol.x[3], sol.x[4])
    # scipy stops at a relative cost change of 1e-8: poses agree to about 1e-5 degrees
    assert rotation_angle_deg(Rr.T @ Rs) < 1e-4
    assert np.degrees(np.arccos(np.clip(tr @ ts, -1, 1))) < 1e-3
    pr = np.r_[rot_to_rotvec(Rr), np.arcsin(tr[1]), np.arctan2(tr[0], tr[2])]
    assert _huber_cost(residual(pr)) <= _huber_cost(residual(sol.x)) * (1 + 1e-9)


def test_huber_cost_is_quadratic_inside_and_linear_outside():
    assert _huber_cost(np.array([0.5, -0.5])) == pytest.approx(0.5)
    assert _huber_cost(np.array([3.0])) == pytest.approx(5.0)
