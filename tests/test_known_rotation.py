"""The translation direction given a known rotation, and the rotation fusion: synthetic
points with known answers (noise, outliers, reversing, rotation in place)."""

import math

import numpy as np
import pytest

from dashvo.motion.known_rotation import (
    fuse_rotation,
    normalised_rays,
    positive_depths,
    rotation_difference_deg,
    squared_sampson_known,
    translation_given_rotation,
    weighted_rotation_mean,
)
from dashvo.trajectory.poses import rotation_angle_deg, rotvec_to_rot

K = np.array([[700.0, 0, 400], [0, 700.0, 240], [0, 0, 1]])


def project(X: np.ndarray) -> np.ndarray:
    x = X @ K.T
    return x[:, :2] / x[:, 2:]


def two_views(R, c, noise=0.0, n=200, seed=0):
    """Pixels of a random scene seen from the origin and from a camera at c whose axes are
    R (camera 1 -> camera 0): X0 = R X1 + c."""
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(-15, 15, n), rng.uniform(-3, 1.5, n), rng.uniform(6, 60, n)]
    X1 = (X - c) @ R
    return (project(X) + rng.normal(0, noise, (n, 2)),
            project(X1) + rng.normal(0, noise, (n, 2)))


def angle_deg(a, b):
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    return math.degrees(math.acos(np.clip(a @ b, -1, 1)))


@pytest.mark.parametrize("c", [[0.0, 0.0, 1.0], [0.3, -0.05, 1.0], [-0.5, 0.1, 0.8]])
def test_exact_points_give_the_exact_direction(c):
    R = rotvec_to_rot(np.radians([0.4, 2.5, -0.3]))
    c = np.array(c) / np.linalg.norm(c)
    fit = translation_given_rotation(*two_views(R, c), K, R)
    assert fit is not None
    assert angle_deg(fit.direction, c) < 1e-4
    assert fit.inlier_ratio > 0.4
    assert fit.median_error < 1e-12


def test_the_constraint_vanishes_at_the_true_motion():
    R = rotvec_to_rot(np.radians([1.0, -2.0, 0.5]))
    c = np.array([0.1, 0.0, 1.0]) / math.hypot(0.1, 1.0)
    p0, p1 = two_views(R, c)
    x0, x1 = normalised_rays(p0, K), normalised_rays(p1, K)
    assert squared_sampson_known(x0, x1, R, c).max() < 1e-20
    assert squared_sampson_known(x0, x1, R, np.array([1.0, 0, 0])).min() > 0
    # (H, 3) directions give (H, N) errors
    assert squared_sampson_known(x0, x1, R, np.stack([c, -c])).shape == (2, len(p0))


def test_noise_and_outliers():
    R = rotvec_to_rot(np.radians([0.2, -3.0, 0.1]))
    c = np.array([0.1, 0.02, 1.0])
    p0, p1 = two_views(R, c, noise=0.5, seed=3)
    rng = np.random.default_rng(7)
    bad = rng.choice(len(p1), 60, replace=False)  # 30 % outliers
    p1[bad] += rng.uniform(-30, 30, (60, 2))
    fit = translation_given_rotation(p0, p1, K, R)
    assert fit is not None
    assert angle_deg(fit.direction, c) < 1.5
    assert fit.inliers[bad].mean() < 0.2  # the outliers are found
    assert fit.inliers[np.setdiff1d(np.arange(len(p0)), bad)].mean() > 0.6


def test_the_known_rotation_beats_a_wrong_one():
    """With the true rotation the direction is right; a rotation 1 deg off in yaw turns the
    direction (the yaw is read as a sideways move): the prior's rotation matters."""
    R = rotvec_to_rot(np.radians([0.0, 2.0, 0.0]))
    c = np.array([0.0, 0.0, 1.0])
    p0, p1 = two_views(R, c, noise=0.3, seed=1)
    good = translation_given_rotation(p0, p1, K, R)
    wrong = translation_given_rotation(p0, p1, K, rotvec_to_rot(np.radians([0.0, 3.0, 0.0])))
    assert good is not None and wrong is not None
    assert angle_deg(good.direction, c) < 1.0
    assert angle_deg(wrong.direction, c) > 3 * angle_deg(good.direction, c)
    assert wrong.median_error > good.median_error


def test_sign_forward_by_default_cheirality_tells_reversing():
    R = rotvec_to_rot(np.radians([0.0, 1.0, 0.0]))
    back = np.array([0.05, 0.0, -1.0])
    p0, p1 = two_views(R, back, noise=0.2, seed=2)
    fwd = translation_given_rotation(p0, p1, K, R)
    rev = translation_given_rotation(p0, p1, K, R, cheirality=True)
    assert fwd is not None and rev is not None
    assert fwd.direction[2] > 0  # the driving heuristic: always forward
    assert angle_deg(rev.direction, back) < 1.0
    x0, x1 = normalised_rays(p0, K), normalised_rays(p1, K)
    unit = back / np.linalg.norm(back)
    assert positive_depths(x0, x1, R, unit) > positive_depths(x0, x1, R, -unit)


def test_rotation_in_place_has_no_parallax():
    R = rotvec_to_rot(np.radians([0.5, 4.0, 0.0]))
    p0, p1 = two_views(R, np.array([0.0, 0.0, 1e-6]), seed=4)
    fit = translation_given_rotation(p0, p1, K, R)
    assert fit is not None
    assert fit.parallax_px < 0.01
    moving = translation_given_rotation(*two_views(R, np.array([0.0, 0.0, 1.0]), seed=4), K, R)
    assert moving is not None and moving.parallax_px > 2


def test_too_few_points():
    R = np.eye(3)
    p0, p1 = two_views(R, np.array([0.0, 0.0, 1.0]), n=2)
    assert translation_given_rotation(p0, p1, K, R) is None


def test_weighted_mean_and_fusion():
    Ra = rotvec_to_rot(np.radians([0.0, 1.0, 0.0]))
    Rb = rotvec_to_rot(np.radians([0.0, 2.0, 0.0]))
    mid = weighted_rotation_mean(Ra, Rb, 0.25)
    assert rotation_difference_deg(mid, rotvec_to_rot(np.radians([0.0, 1.25, 0.0]))) < 1e-9
    # agree within the gate: inverse-variance mean (the prior 4x as certain: 1/5 of the way)
    f = fuse_rotation(Rb, Ra, sigma_vo_deg=0.4, sigma_prior_deg=0.2, gate=3.0)
    assert f.agreed and f.difference_deg == pytest.approx(1.0)
    assert rotation_angle_deg(f.R) == pytest.approx(1.2, abs=1e-9)
    # disagree: the prior
    f = fuse_rotation(Rb, Ra, sigma_vo_deg=0.1, sigma_prior_deg=0.1, gate=3.0)
    assert not f.agreed and rotation_difference_deg(f.R, Ra) < 1e-12
