"""The road-plane length of a window and the normal estimate, on synthetic points with known
answers."""

import math

import cv2
import numpy as np
import pytest

from dashvo.camera.model import CameraModel
from dashvo.speed.config import SpeedConfig
from dashvo.speed.plane import (
    LowerSurface,
    corridor_mask,
    ground_normal,
    normal_angles,
    normal_information,
    normal_perpendicular_to,
    point_lengths,
    point_motions,
    robust_length,
    robust_translation,
    tangent_basis,
    tilted_pitch,
)
from dashvo.speed.road_scale import RoadPlaneScale
from dashvo.speed.window import RoadCorrespondences, WindowFlag, WindowPrior, WindowScale
from dashvo.trajectory.poses import rotvec_to_rot

F = 700.0  # px


def _scene(rng, n, h, R, t, lam, count=80, noise_px=0.0, ahead=(4.0, 30.0)):
    """Road points ahead of camera 1 and their images in both cameras (normalised)."""
    # lateral -4..4 m, `ahead` m ahead, on the plane n.X = h
    X = np.c_[rng.uniform(-4, 4, count), np.zeros(count), rng.uniform(*ahead, count)]
    # solve for y on the plane: n0 x + n1 y + n2 z = h
    X[:, 1] = (h - n[0] * X[:, 0] - n[2] * X[:, 2]) / n[1]
    x1 = X / X[:, 2:3]
    X2 = X @ R.T + lam * t
    x2 = X2 / X2[:, 2:3]
    if noise_px:
        x1[:, :2] += rng.normal(0, noise_px / F, (count, 2))
        x2[:, :2] += rng.normal(0, noise_px / F, (count, 2))
    return x1, x2


def _motion():
    R = rotvec_to_rot(np.radians([0.3, -1.5, 0.2]))
    c = np.array([0.02, -0.01, 1.0])  # camera centre's move in camera 1
    c /= np.linalg.norm(c)
    return R, -R @ c


def test_angles_round_trip_and_perpendicular_normal():
    n = ground_normal(math.radians(2.0), math.radians(-1.0))
    assert np.linalg.norm(n) == pytest.approx(1.0)
    pitch, roll = normal_angles(n)
    assert math.degrees(pitch) == pytest.approx(2.0) and math.degrees(roll) == pytest.approx(-1.0)
    d = np.array([0.0, -math.sin(0.03), math.cos(0.03)])  # moving up by 0.03 rad
    p = normal_perpendicular_to(ground_normal(0.0), d)
    assert p @ d == pytest.approx(0.0, abs=1e-12)
    assert normal_angles(p)[0] == pytest.approx(0.03)


def test_exact_points_give_the_exact_length():
    rng = np.random.default_rng(1)
    n, h, lam = ground_normal(math.radians(1.5), math.radians(0.5)), 1.65, 2.4
    R, t = _motion()
    x1, x2 = _scene(rng, n, h, R, t, lam)
    np.testing.assert_allclose(point_lengths(x1, x2, R, t, n, h), lam, rtol=1e-9)
    est = robust_length(x1, x2, R, t, n, h, F)
    assert est.length == pytest.approx(lam, rel=1e-6)
    assert est.inliers == 80 and est.sigma < 0.01 * lam


def test_points_off_the_road_do_not_move_the_length():
    """A third of the points on a kerb 15 cm up (4-10 m ahead) or on a car ahead moving with
    us: the length follows the road points; a plain median of per-point lengths would not."""
    rng = np.random.default_rng(2)
    n, h, lam = ground_normal(math.radians(1.0)), 1.65, 1.2
    R, t = _motion()
    x1, x2 = _scene(rng, n, h, R, t, lam, count=60, noise_px=0.3)
    kerb1, kerb2 = _scene(rng, n, h - 0.15, R, t, lam, count=25, noise_px=0.3, ahead=(4, 10))
    car1, car2 = _scene(rng, n, h, R, t, 0.05 * lam, count=5, noise_px=0.3)  # moves with us
    X1 = np.vstack([x1, kerb1, car1])
    X2 = np.vstack([x2, kerb2, car2])
    est = robust_length(X1, X2, R, t, n, h, F)
    assert est.length == pytest.approx(lam, rel=0.01)
    assert est.mask[:60].mean() > 0.8 and est.mask[60:].mean() < 0.3
    per_point = point_lengths(X1, X2, R, t, n, h)
    assert abs(np.median(per_point) / lam - 1) > abs(est.length / lam - 1)


def _path_between_bushes(rng, lam, road=40, bushes=70, bush_height=0.55, noise_px=0.3):
    """A footpath's points (1 m either side of the centre line) and points on leaves beside
    it (1.2-3 m out, `bush_height` m up), 3-12 m ahead of a camera 1.65 m above the path:
    normalised images in both cameras (N, 3), the motion and the plane."""
    n, h = ground_normal(math.radians(1.0)), 1.65
    R, t = _motion()
    lateral = np.r_[rng.uniform(-1.0, 1.0, road),
                    rng.choice([-1.0, 1.0], bushes) * rng.uniform(1.2, 3.0, bushes)]
    X = np.c_[lateral, np.zeros(road + bushes), rng.uniform(3.0, 12.0, road + bushes)]
    height = np.r_[np.zeros(road), np.full(bushes, bush_height)]
    X[:, 1] = (h - height - n[0] * X[:, 0] - n[2] * X[:, 2]) / n[1]
    X2 = X @ R.T + lam * t
    x1, x2 = X / X[:, 2:3], X2 / X2[:, 2:3]
    x1[:, :2] += rng.normal(0, noise_px / F, (len(X), 2))
    x2[:, :2] += rng.normal(0, noise_px / F, (len(X), 2))
    return x1, x2, R, t, n, h


def test_a_path_between_taller_bushes_reads_the_path():
    """Leaves 0.55 m up beside a footpath, more of them than the path's points: read through
    the road's plane they say a length 1.5 times too long, and have the best MSAC score; the
    path's points, left out by it, say the true one, and win with `LowerSurface`."""
    rng = np.random.default_rng(3)
    lam = 0.3
    x1, x2, R, t, n, h = _path_between_bushes(rng, lam)
    plain = robust_length(x1, x2, R, t, n, h, F)
    assert plain.length == pytest.approx(lam * h / (h - 0.55), rel=0.03)
    est = robust_length(x1, x2, R, t, n, h, F, lower=LowerSurface())
    assert est.length == pytest.approx(lam, rel=0.01)
    assert est.mask[:40].mean() > 0.8 and est.mask[40:].mean() < 0.2
    assert est.lower and not plain.lower


def test_a_lower_surface_needs_its_own_points():
    """Fewer path points than a length needs (4 against 70 leaves), or one surface's spread
    of lengths: the best length stays; 8 path points are enough."""
    rng = np.random.default_rng(4)
    lam = 0.3
    x1, x2, R, t, n, h = _path_between_bushes(rng, lam, road=4)
    est = robust_length(x1, x2, R, t, n, h, F, min_inliers=5, lower=LowerSurface())
    assert est.length == pytest.approx(lam * h / (h - 0.55), rel=0.03)
    x1, x2, R, t, n, h = _path_between_bushes(rng, lam, road=8)
    est = robust_length(x1, x2, R, t, n, h, F, min_inliers=5, lower=LowerSurface())
    assert est.length == pytest.approx(lam, rel=0.05)  # 8 points at 0.3 px: the path, not 1.5x
    x1, x2 = _scene(rng, n, h, R, t, lam, count=80, noise_px=1.0)
    one = robust_length(x1, x2, R, t, n, h, F)
    assert robust_length(x1, x2, R, t, n, h, F, lower=LowerSurface()).length == one.length


def test_points_that_move_with_the_camera_are_no_lower_surface():
    """A car ahead driving at 90 % of our speed reads a tenth of the length: below
    `LowerSurface.min_ratio`, it is not taken for the road (it would be without the bound)."""
    rng = np.random.default_rng(5)
    n, h, lam = ground_normal(math.radians(1.0)), 1.65, 0.3
    R, t = _motion()
    r1, r2 = _scene(rng, n, h, R, t, lam, count=60, noise_px=0.3)
    c1, c2 = _scene(rng, n, h, R, t, 0.1 * lam, count=50, noise_px=0.3)
    x1, x2 = np.vstack([r1, c1]), np.vstack([r2, c2])
    assert robust_length(x1, x2, R, t, n, h, F).length == pytest.approx(lam, rel=0.02)
    est = robust_length(x1, x2, R, t, n, h, F, lower=LowerSurface())
    assert est.length == pytest.approx(lam, rel=0.02)
    unbounded = robust_length(x1, x2, R, t, n, h, F, lower=LowerSurface(min_ratio=0.0))
    assert unbounded.length < 0.2 * lam


def test_point_motions_split_the_window_evenly():
    R, t = _motion()
    Rs, M = point_motions(R, np.array([1.0, 0.5, 0.25]))  # rotations, translation maps
    np.testing.assert_allclose(Rs[0], R, atol=1e-15)
    np.testing.assert_allclose(M[0], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(Rs[1] @ Rs[1], R, atol=1e-12)
    np.testing.assert_allclose(Rs[2] @ Rs[2] @ Rs[2] @ Rs[2], R, atol=1e-12)
    # the camera's centre, -R^T T, has moved a quarter of its way at a quarter of the window
    c = -R.T @ t
    np.testing.assert_allclose(-Rs[2].T @ (M[2] @ t), 0.25 * c, atol=1e-12)


def test_points_lost_within_the_window_measure_it_over_their_share():
    """Road points followed for a third, two thirds or all of a window (near ones leave the
    frame early at speed): with their shares the length, the translation and the normal come
    out exact; taken as spanning the whole window they read it short."""
    rng = np.random.default_rng(6)
    n, h, lam = ground_normal(math.radians(1.2), math.radians(-0.4)), 1.5, 2.0
    R, t = _motion()
    count = 90
    X = np.c_[rng.uniform(-4, 4, count), np.zeros(count), rng.uniform(4.0, 30.0, count)]
    X[:, 1] = (h - n[0] * X[:, 0] - n[2] * X[:, 2]) / n[1]
    frac = rng.choice([1 / 3, 2 / 3, 1.0], count)
    motions = point_motions(R, frac)
    Rs, M = motions
    X2 = np.einsum("nij,nj->ni", Rs, X) + lam * (M @ t)
    x1, x2 = X / X[:, 2:3], X2 / X2[:, 2:3]
    est = robust_length(x1, x2, R, t, n, h, F, motions=motions)
    assert est.length == pytest.approx(lam, rel=1e-6) and est.inliers == count
    whole = robust_length(x1, x2, R, t, n, h, F)
    assert not whole.ok or whole.length < 0.9 * lam or whole.inliers < 0.5 * count
    tr = robust_translation(x1, x2, R, n, h, F, motions=motions)
    np.testing.assert_allclose(tr.T, lam * t, rtol=1e-6, atol=1e-9)
    delta, info, _ = normal_information(x1, x2, R, lam * t, n, h, F, tangent_basis(n),
                                        free=t, motions=motions)
    assert np.abs(delta).max() < 1e-6 and np.all(np.linalg.eigvalsh(info) > 0)


def test_too_few_or_motionless_points_give_no_length():
    rng = np.random.default_rng(3)
    n, h = ground_normal(0.02), 1.0
    R, t = _motion()
    x1, x2 = _scene(rng, n, h, R, t, 0.5, count=2)
    assert not robust_length(x1, x2, R, t, n, h, F).ok
    # all points move with the camera (a car ahead fills the road): no positive length fits
    x1, x2 = _scene(rng, n, h, R, t, -0.4, count=30)
    assert not robust_length(x1, x2, R, t, n, h, F).ok


def test_normal_information_finds_the_tilt():
    """The points were made with a normal 0.8 deg steeper and 0.5 deg rolled: the information
    step from the nominal normal recovers both, the length left free."""
    rng = np.random.default_rng(4)
    true = ground_normal(math.radians(1.8), math.radians(0.5))
    nominal = ground_normal(math.radians(1.0), 0.0)
    h, lam = 1.5, 1.0
    R, t = _motion()
    x1, x2 = _scene(rng, true, h, R, t, lam, count=120, noise_px=0.1)
    basis = tangent_basis(nominal)
    n = nominal
    for _ in range(3):  # Gauss-Newton steps
        basis = tangent_basis(n)
        length = robust_length(x1, x2, R, t, n, h, F, threshold_px=3.0).length
        delta, info, var = normal_information(x1, x2, R, length * t, n, h, F, basis, free=t)
        n = n + basis @ delta
        n /= np.linalg.norm(n)
    pitch, roll = normal_angles(n)
    assert math.degrees(pitch) == pytest.approx(1.8, abs=0.05)
    assert math.degrees(roll) == pytest.approx(0.5, abs=0.1)
    assert robust_length(x1, x2, R, t, n, h, F).length == pytest.approx(lam, rel=0.005)
    assert np.all(np.linalg.eigvalsh(info) > 0)


def test_corridor_is_in_camera_heights():
    n = ground_normal(0.0)
    pts = np.array([[0.0, 0.1, 1.0], [0.5, 0.1, 1.0], [0.0, 0.001, 1.0], [0.0, -0.1, 1.0]])
    # depths h/0.1 = 10 h and h/0.001 = 1000 h; lateral 5 h for the second
    np.testing.assert_array_equal(corridor_mask(pts, n, 1.0, 2.0, 30.0),
                                  [True, False, False, False])
    np.testing.assert_array_equal(corridor_mask(pts, n, 1.7, 2.0, 30.0),
                                  corridor_mask(pts, n, 1.0, 2.0, 30.0))


def test_tilted_pitch_weighs_the_points_against_the_prior():
    info = np.diag([4e6, 1e6])  # 1/rad^2, pitch and roll
    delta = np.array([0.004, 0.0])
    s = math.radians(0.25)
    # points as sure of their pitch as the prior (precision info / var = 1 / s^2): halfway
    assert tilted_pitch(delta, info, info[0, 0] * s**2, s) == pytest.approx(0.002)
    got = tilted_pitch(delta, info, 0.5, s)  # surer points: most of the way to theirs
    assert 0.002 < got < 0.004
    # points that say nothing, or a prior of no tilt, leave the normal as it is
    assert tilted_pitch(delta, np.zeros((2, 2)), 0.5, s) == 0.0
    assert tilted_pitch(delta, info, math.inf, s) == 0.0
    assert tilted_pitch(delta, info, 0.5, 0.0) == 0.0
    # a loose prior takes the points' pitch with the roll held where it is
    coupled = np.array([[4e6, 1e6], [1e6, 1e6]])
    loose = tilted_pitch(np.array([0.004, 0.002]), coupled, 1e-6, 1.0)
    assert loose == pytest.approx(0.004 + 0.25 * 0.002, rel=1e-6)


def _window(road_tilt_deg: float, travel_pitch_deg: float = 1.0, road_pitch_deg: float = 1.6):
    """One window's length (true 1.2 m) from 150 road points on a road pitched
    `road_pitch_deg` while the direction of travel says `travel_pitch_deg`."""
    cam = CameraModel(np.array([[F, 0, 620.0], [0, F, 190.0], [0, 0, 1]]), 1240, 376)
    cfg = SpeedConfig(enabled=True)
    cfg.plane.min_texture_along = 0.0  # synthetic points have no image texture
    cfg.plane.road_tilt_deg = road_tilt_deg
    scale = RoadPlaneScale(cam, cfg, camera_height=1.65)
    rng = np.random.default_rng(5)
    n_road = ground_normal(math.radians(road_pitch_deg))
    n_travel = ground_normal(math.radians(travel_pitch_deg))
    c = np.cross(np.array([1.0, 0.0, 0.0]), n_travel)  # forward, along the travel's road
    R = rotvec_to_rot(np.radians([0.05, 0.4, 0.0]))
    x1, x2 = _scene(rng, n_road, 1.65, R, -R @ c, 1.2, count=150, noise_px=0.2,
                    ahead=(5.0, 25.0))
    px1, px2 = (x1 @ cam.K.T)[:, :2], (x2 @ cam.K.T)[:, :2]
    empty = np.zeros((0, 2), np.float32)
    road = RoadCorrespondences(empty, empty, np.zeros((0, 3), np.float32),
                               np.zeros((150, 3), np.float32), np.ones(0))
    w = scale.measure(R.T, c, True, False, road, px1, px2, WindowPrior(n_travel, np.eye(3)),
                      0.0, 0.1)
    return w


def test_a_window_pitches_its_normal_to_the_road_it_sees():
    """The road ahead pitched 0.6 deg away from the direction of travel (a changing slope, or
    the essential matrix's direction off): the normal of the direction of travel alone reads
    the length several % off; the window's own points pitch it most of the way back."""
    fixed, tilted = _window(0.0), _window(0.25)
    assert abs(fixed.length / 1.2 - 1) > 0.04
    assert abs(tilted.length / 1.2 - 1) < 0.4 * abs(fixed.length / 1.2 - 1)
    assert fixed.pitch_deg == pytest.approx(1.0, abs=1e-6)
    assert 1.0 < tilted.pitch_deg < 1.6
    # a road along the direction of travel keeps its normal and its length
    same = _window(0.25, road_pitch_deg=1.0)
    assert same.length == pytest.approx(1.2, rel=0.01)
    assert same.pitch_deg == pytest.approx(1.0, abs=0.05)


def test_only_a_motion_along_the_road_counts_as_travel():
    """travel_on_road: forward along the road's plane yes; backwards only when reversing is
    allowed; into the road or up from it (the camera's height changing) no."""
    from dashvo.speed.plane import travel_on_road

    n = ground_normal(math.radians(1.0))
    forward = np.cross(np.array([1.0, 0.0, 0.0]), n)
    R = rotvec_to_rot(np.radians([0.1, 0.8, 0.0]))
    T = -R @ (0.9 * forward)
    assert travel_on_road(T, R, n, 5.0)
    assert not travel_on_road(-T, R, n, 5.0)
    assert travel_on_road(-T, R, n, 5.0, allow_reverse=True)
    up = forward * math.cos(math.radians(8.0)) - n * math.sin(math.radians(8.0))
    assert not travel_on_road(-R @ up, R, n, 5.0)
    assert travel_on_road(-R @ up, R, n, 10.0)
    assert not travel_on_road(np.full(3, np.nan), R, n, 5.0)


def test_points_riding_over_the_road_do_not_replace_the_direction():
    """A window with 25 road points and 60 points on a shadow that moves ahead of the camera
    (the shadow of a cyclist overtaking): the shadow's points agree on a translation
    backwards; the road's length along the essential matrix's direction stands."""
    cam = CameraModel(np.array([[F, 0, 620.0], [0, F, 190.0], [0, 0, 1]]), 1240, 376)
    cfg = SpeedConfig(enabled=True)
    cfg.plane.min_texture_along = 0.0
    scale = RoadPlaneScale(cam, cfg, camera_height=1.65)
    rng = np.random.default_rng(11)
    n = ground_normal(math.radians(1.0))
    c = np.cross(np.array([1.0, 0.0, 0.0]), n)
    R = rotvec_to_rot(np.radians([0.05, 0.3, 0.0]))
    t = -R @ c
    r1, r2 = _scene(rng, n, 1.65, R, t, 1.2, count=25, noise_px=0.2, ahead=(5.0, 20.0))
    # on the road too, but 0.5 of the camera's move ahead of it: seen moving away
    s1, s2 = _scene(rng, n, 1.65, R, -R @ (-0.6 * c) / 1.2, 1.2, count=60, noise_px=0.2,
                    ahead=(6.0, 9.0))
    x1, x2 = np.vstack([r1, s1]), np.vstack([r2, s2])
    px1, px2 = (x1 @ cam.K.T)[:, :2], (x2 @ cam.K.T)[:, :2]
    empty = np.zeros((0, 2), np.float32)
    road = RoadCorrespondences(empty, empty, np.zeros((0, 3), np.float32),
                               np.zeros((85, 3), np.float32), np.ones(0))
    w = scale.measure(R.T, c, True, False, road, px1, px2, WindowPrior(n, np.eye(3)), 0.0, 0.1)
    assert w.length == pytest.approx(1.2, rel=0.02)


def test_the_corridor_bends_with_the_path():
    """A road point 12 h ahead and 2.5 h to the right: outside the straight corridor, inside
    one bending right with a curvature of 1/(30 h) (the path is 2.4 h to the right there); the
    polygon's far corners move right with it."""
    from dashvo.speed.plane import corridor_polygon, plane_points

    n = ground_normal(math.radians(1.0))
    forward, lateral = np.cross(np.array([1.0, 0.0, 0.0]), n), np.array([1.0, 0.0, 0.0])
    X = 12.0 * forward + 2.5 * lateral + n  # on the road n.X = 1
    x = (X / X[2])[None]
    np.testing.assert_allclose(plane_points(x, n, 1.0)[0], X, atol=1e-9)
    assert not corridor_mask(x, n, 1.0, 1.8, 25.0)[0]
    assert corridor_mask(x, n, 1.0, 1.8, 25.0, curvature=1 / 30)[0]
    assert not corridor_mask(x, n, 1.0, 1.8, 25.0, curvature=-1 / 30)[0]
    K = np.array([[F, 0, 620.0], [0, F, 190.0], [0, 0, 1]])
    straight = corridor_polygon(K, n, 1.8, 25.0)
    bent = corridor_polygon(K, n, 1.8, 25.0, curvature=1 / 30)
    assert straight.shape == (4, 2) and bent.shape == (18, 2)
    # far right, near right, near left, far left: the far end moves right, the near end stays
    assert bent[0, 0] > straight[1, 0] and bent[-1, 0] > straight[0, 0]
    np.testing.assert_allclose(bent[8], straight[2], rtol=0.01)  # far below the image
    np.testing.assert_allclose(bent[9], straight[3], rtol=0.01)


@pytest.mark.parametrize("corridor", ["path", "straight"])
def test_the_path_curvature_comes_from_the_turns_driven(corridor):
    """Two windows of 0.5 h that each turn 1 deg right about the road normal: the corridor's
    curvature for the next window is 2 deg per camera height (none when kept straight), and
    the turns older than travel_seconds drop out."""
    from dashvo.speed.window import WindowFlag, WindowScale

    cam = CameraModel(np.array([[F, 0, 620.0], [0, F, 190.0], [0, 0, 1]]), 1240, 376)
    cfg = SpeedConfig(enabled=True)
    cfg.plane.corridor = corridor
    scale = RoadPlaneScale(cam, cfg)  # unit-free: lengths in camera heights
    n = ground_normal(math.radians(1.0))
    c = np.cross(np.array([1.0, 0.0, 0.0]), n)
    R = rotvec_to_rot(math.radians(1.0) * n).T  # X2 = R X1 + T
    for k in range(2):
        w = WindowScale(0.1 * k, 0.1 * (k + 1), 0.5, 0.01, 50, 50, WindowFlag.OK,
                        motion=(R, -R @ (0.5 * c), n), direction=c)
        scale.accept(w, WindowPrior(n, np.eye(3)))
    expected = math.radians(2.0) / 1.0 if corridor == "path" else 0.0
    assert scale.prior(np.eye(3)).curvature == pytest.approx(expected, rel=1e-9)
    late = WindowScale(5.0, 5.1, math.nan, math.inf, 0, 0, WindowFlag.NO_ROAD)
    scale.accept(late, WindowPrior(n, np.eye(3)))
    assert scale.prior(np.eye(3)).curvature == 0.0


def test_the_corridor_setting_is_checked():
    from dashvo.errors import ConfigError

    cfg = SpeedConfig(enabled=True)
    cfg.plane.corridor = "curved"
    with pytest.raises(ConfigError, match="speed.plane.corridor"):
        cfg.validate()


def test_projection_distances_are_the_stacked_forms_bit_for_bit():
    """The coordinate-by-coordinate distances give the numbers of the (K, N, 3) form they
    replace, including points moved behind the camera and rows of NaN (off the road)."""
    from dashvo.speed.plane import _projection_distances

    rng = np.random.default_rng(3)
    P = rng.normal(size=(90, 3))
    P[:, 2] = np.abs(P[:, 2]) + 0.5
    P[5] = np.nan
    x2 = np.c_[rng.normal(size=(90, 2)) * 0.3, np.ones(90)]
    T = rng.normal(size=(64, 3)) * 0.4
    T[:8, 2] = -100.0  # every point behind the camera
    for behind in (np.nan, np.inf):
        Q = P[None] + T[:, None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            ref = np.linalg.norm(x2[None, :, :2] - Q[..., :2] / Q[..., 2:3], axis=2) * 463.0
        ref = np.where(Q[..., 2] > 0, ref, behind)
        got = _projection_distances(P, x2, T, 463.0, behind)
        assert np.array_equal(got, ref, equal_nan=True)
        assert np.array_equal(got[:, 5], np.full(64, behind), equal_nan=True)  # off the road
        assert np.array_equal(got[:8], np.full((8, 90), behind), equal_nan=True)


def _held_window(scale, t0, t1, xy, taken):
    """A window whose only road points (K, 2) px have not moved since `taken` (s)."""
    n = ground_normal(math.radians(1.0))
    c = np.cross(np.array([1.0, 0.0, 0.0]), n)
    pts = np.asarray(xy, np.float32)
    road = RoadCorrespondences(pts, pts.copy(), np.ones((len(pts), 3), np.float32),
                               np.zeros((0, 3), np.float32), np.ones(len(pts)),
                               pts.copy(), np.full(len(pts), taken))
    empty = np.zeros((0, 2))
    prior = WindowPrior(n, np.eye(3))
    return scale.measure(np.eye(3), c, True, False, road, empty, empty, prior, t0, t1), prior


def test_points_held_still_on_the_near_road_are_left_out_without_a_length():
    """A hood's points, the window's only road points: they did not move for over a second
    while the camera moved, so they give no length (no fit), but they are seen to stand
    still all the same and their cells are left out of the road after three windows. Points
    as still but far ahead (where road moves little at a crawl) or taken before the camera
    last stood still are not voted."""
    cam = CameraModel(np.array([[F, 0, 620.0], [0, F, 190.0], [0, 0, 1]]), 1240, 376)
    cfg = SpeedConfig(enabled=True)
    cfg.plane.min_texture_along = 0.0
    gx, gy = np.meshgrid(np.arange(420, 820, 40.0), np.arange(330, 370, 16.0))
    hood = np.c_[gx.ravel(), gy.ravel()]  # 40 points 4-5 h ahead
    far = hood - [0.0, 120.0]  # 12-35 h ahead
    scale = RoadPlaneScale(cam, cfg, camera_height=1.65)
    for k in range(3):
        w, prior = _held_window(scale, 1.0 + 0.1 * k, 1.1 + 0.1 * k, np.vstack([hood, far]),
                                taken=0.0)
        assert w.flag is WindowFlag.NO_FIT and len(w.held_xy) == len(hood)
        scale.accept(w, prior)
    assert not scale.still.outside(hood).any()
    assert scale.still.outside(far).all()
    # a point followed for less than STILL_HELD_S is not yet held
    short, _ = _held_window(scale, 1.0, 1.1, hood, taken=0.2)
    assert len(short.held_xy) == 0
    # the camera stood still at 0.5-0.6 s: the points taken before then are not voted
    scale = RoadPlaneScale(cam, cfg, camera_height=1.65)
    scale.accept(WindowScale(0.5, 0.6, 0.0, math.inf, 0, 0, WindowFlag.STILL), prior)
    for k in range(3):
        w, prior = _held_window(scale, 1.0 + 0.1 * k, 1.1 + 0.1 * k, hood, taken=0.0)
        scale.accept(w, prior)
    assert scale.still.outside(hood).all()


def test_points_lost_and_taken_again_at_one_pixel_are_held_still():
    """A timestamp's points: taken on the window's first frame and lost within it, so never
    followed for a second, but taken at the same pixels again and again since 0 s (the
    window's `retaken`): they are held still like points followed for a second, and their
    cells are left out of the road after three windows. The same points without a streak,
    or that moved by more than a pixel before they were lost, are not held."""
    cam = CameraModel(np.array([[F, 0, 620.0], [0, F, 190.0], [0, 0, 1]]), 1240, 376)
    cfg = SpeedConfig(enabled=True)
    cfg.plane.min_texture_along = 0.0
    gx, gy = np.meshgrid(np.arange(420, 820, 40.0), np.arange(330, 370, 16.0))
    stamp = np.c_[gx.ravel(), gy.ravel()].astype(np.float32)
    n = ground_normal(math.radians(1.0))
    c = np.cross(np.array([1.0, 0.0, 0.0]), n)
    prior = WindowPrior(n, np.eye(3))
    empty = np.zeros((0, 2))

    def window(scale, t0, retaken, moved=0.0):
        end = stamp + np.float32(moved)
        road = RoadCorrespondences(stamp, end, np.ones((len(stamp), 3), np.float32),
                                   np.zeros((0, 3), np.float32), np.full(len(stamp), 0.5),
                                   stamp.copy(), np.full(len(stamp), t0),
                                   np.full(len(stamp), retaken))
        return scale.measure(np.eye(3), c, True, False, road, empty, empty, prior, t0,
                             t0 + 0.1)

    scale = RoadPlaneScale(cam, cfg, camera_height=1.65)
    for k in range(3):
        w = window(scale, 1.0 + 0.1 * k, retaken=0.0)
        assert len(w.held_xy) == len(stamp) and np.all(w.held_since == 0.0)
        scale.accept(w, prior)
    assert not scale.still.outside(stamp).any()
    fresh = RoadPlaneScale(cam, cfg, camera_height=1.65)
    assert len(window(fresh, 1.0, retaken=math.nan).held_xy) == 0
    assert len(window(fresh, 1.0, retaken=0.0, moved=1.5).held_xy) == 0


def test_retry_turns_on_once_half_the_recent_windows_have_no_length():
    """`lk_retry = "auto"`: nine windows with a length and a standing camera leave it off;
    five of the last ten moving windows without a length turn it on for the rest of the run;
    "off" never does."""
    cam = CameraModel(np.array([[F, 0, 620.0], [0, F, 190.0], [0, 0, 1]]), 1240, 376)
    prior = WindowPrior(ground_normal(math.radians(1.0)), np.eye(3))

    def window(k, flag):
        return WindowScale(0.1 * k, 0.1 * k + 0.1, 1.0 if flag is WindowFlag.OK else math.nan,
                           0.05, 20, 10, flag)

    for mode, turned_on in (("auto", True), ("off", False)):
        cfg = SpeedConfig(enabled=True)
        cfg.plane.lk_retry = mode
        scale = RoadPlaneScale(cam, cfg, camera_height=1.65)
        flags = [WindowFlag.OK] * 9 + [WindowFlag.STILL] * 5
        for k, flag in enumerate(flags):
            scale.accept(window(k, flag), prior)
        assert scale.flow is not None and not scale.flow.retry
        for k in range(4):
            scale.accept(window(20 + 2 * k, WindowFlag.NO_FIT), prior)
            scale.accept(window(21 + 2 * k, WindowFlag.OK), prior)
        assert not scale.flow.retry  # four of the last ten
        scale.accept(window(30, WindowFlag.NO_ROAD), prior)
        assert scale.flow.retry is turned_on
        scale.accept(window(31, WindowFlag.OK), prior)
        assert scale.flow.retry is turned_on


def test_a_manual_mask_leaves_out_the_vo_features_outside_it(tmp_path):
    """`speed.mask_path`: the VO's features outside the mask (white = road) are not road
    points either: with the lower right quarter masked out, a window of VO features reads the
    right length from fewer of them."""
    cam = CameraModel(np.array([[F, 0, 620.0], [0, F, 190.0], [0, 0, 1]]), 1240, 376)
    rng = np.random.default_rng(9)
    n = ground_normal(math.radians(1.0))
    c = np.cross(np.array([1.0, 0.0, 0.0]), n)
    R = rotvec_to_rot(np.radians([0.05, 0.3, 0.0]))
    x1, x2 = _scene(rng, n, 1.65, R, -R @ c, 1.2, count=80, noise_px=0.2, ahead=(5.0, 20.0))
    px1, px2 = (x1 @ cam.K.T)[:, :2], (x2 @ cam.K.T)[:, :2]
    mask = np.full((376, 1240), 255, np.uint8)
    mask[250:, 620:] = 0
    path = tmp_path / "mask.png"
    cv2.imwrite(str(path), mask)
    empty = np.zeros((0, 2), np.float32)
    road = RoadCorrespondences(empty, empty, np.zeros((0, 3), np.float32),
                               np.zeros((80, 3), np.float32), np.ones(0))
    out = []
    for mask_path in (None, str(path)):
        cfg = SpeedConfig(enabled=True, mask_path=mask_path)
        cfg.plane.min_texture_along = 0.0
        scale = RoadPlaneScale(cam, cfg, camera_height=1.65)
        out.append(scale.measure(R.T, c, True, False, road, px1, px2,
                                 WindowPrior(n, np.eye(3)), 0.0, 0.1))
    masked = int(np.sum((px1[:, 1] >= 250) & (px1[:, 0] >= 620)))
    assert masked >= 10 and out[1].points <= out[0].points - 5
    assert out[1].length == pytest.approx(1.2, rel=0.02)
