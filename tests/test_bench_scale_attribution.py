"""bench/scale_attribution.py hands the scale stage the reference's motion in the stage's own
convention: a wrong transpose or sign would be measured as a plane error."""

from __future__ import annotations

import math

import numpy as np
from conftest import load_bench

attr = load_bench("scale_attribution")


def rot(axis: int, deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    i, j = [k for k in range(3) if k != axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def test_reference_motion_is_what_measure_takes():
    R1 = rot(1, 20.0) @ rot(0, -2.0)  # camera 1 turned and pitched in the world
    R2 = R1 @ rot(1, 3.0) @ rot(2, 0.5)  # camera 2: 3 deg more yaw, a little roll
    p1 = np.array([4.0, 0.2, -1.0])
    p2 = p1 + R1 @ np.array([0.1, -0.02, 1.0])
    poses = np.tile(np.eye(4), (2, 1, 1))
    poses[0, :3] = np.c_[R1, p1]
    poses[1, :3] = np.c_[R2, p2]
    ref = attr.Reference(poses, np.array([0.0, 0.1]))
    R_rel, c, length = ref.motion(0.0, 0.1)
    assert np.allclose(R_rel, rot(1, 3.0) @ rot(2, 0.5))
    assert math.isclose(length, math.sqrt(0.1**2 + 0.02**2 + 1.0), rel_tol=1e-12)
    assert np.allclose(c, np.array([0.1, -0.02, 1.0]) / length)
    # RoadPlaneScale.measure: X2 = R X1 + T with R = R_rel^T and T = -R c length
    R = R_rel.T
    T = -R @ c * length
    Xw = np.array([[1.0, 1.5, 12.0], [-3.0, 1.6, 30.0]])
    X1 = (Xw - p1) @ R1  # world to camera 1: R1^T (Xw - p1), row by row
    X2 = (Xw - p2) @ R2
    assert np.allclose(X2, X1 @ R.T + T)


def test_direction_angles():
    assert attr._angles_deg(np.array([0.0, 0.0, 1.0])) == (0.0, 0.0)
    pitch, yaw = attr._angles_deg(np.array([0.0, -math.sin(0.01), math.cos(0.01)]))
    assert math.isclose(pitch, math.degrees(0.01)) and abs(yaw) < 1e-12
    pitch, yaw = attr._angles_deg(np.array([1.0, 0.0, 1.0]) / math.sqrt(2))
    assert math.isclose(yaw, 45.0) and pitch == 0.0


def test_road_direction_finds_the_travel_from_road_points_alone():
    rng = np.random.default_rng(3)
    h, f = 1.65, 718.0
    n = attr.ground_normal(math.radians(1.2), math.radians(-0.8))
    # road points 5-25 m ahead, 4 m either side, on the plane n . X = h of camera 1
    pts = np.c_[rng.uniform(-4, 4, 80), np.zeros(80), rng.uniform(5, 25, 80)]
    pts[:, 1] = (h - n[0] * pts[:, 0] - n[2] * pts[:, 2]) / n[1]
    c = np.array([0.02, -math.sin(math.radians(0.6)), 1.0])
    c /= np.linalg.norm(c)
    R = rot(1, -1.5)  # X2 = R X1 + T, a turn
    T = -R @ c * 0.9
    X2 = pts @ R.T + T
    x1 = pts / pts[:, 2:3]
    x2 = X2 / X2[:, 2:3]
    x2[:, :2] += rng.normal(0, 0.3 / f, (80, 2))  # 0.3 px of tracking noise
    # started from a direction 0.5 deg too high and a flat normal
    c0 = np.array([0.02, -math.sin(math.radians(1.1)), 1.0])
    c0 /= np.linalg.norm(c0)
    got = attr.road_direction(x1, x2, R, -R @ c0 * 0.9 / h, attr.ground_normal(0.0), f)
    err = math.degrees(math.acos(min(1.0, float(got @ c))))
    assert err < 0.1
    start = math.degrees(math.acos(min(1.0, float(c0 @ c))))
    assert start > 0.45
