"""Relative motion from projected point sets with a known answer."""

import math

import numpy as np
import pytest
from conftest import load_bench

from dashvo.config import MotionConfig
from dashvo.motion.essential import estimate_motion, spread_mask
from dashvo.trajectory.poses import rotation_angle_deg, rotvec_to_rot

K = np.array([[700.0, 0, 400], [0, 700.0, 240], [0, 0, 1]])


def project(X: np.ndarray) -> np.ndarray:
    x = X @ K.T
    return x[:, :2] / x[:, 2:]


def scene(n=200, seed=0):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-15, 15, n), rng.uniform(-3, 1.5, n), rng.uniform(6, 60, n)]


def two_views(R_rel, c, noise=0.0, seed=0):
    """Points seen from the origin and from a camera at c with orientation R_rel (cam->world)."""
    X = scene(seed=seed)
    X1 = (X - c) @ R_rel  # world -> camera 1: R_rel^T (X - c)
    rng = np.random.default_rng(seed + 1)
    return (project(X) + rng.normal(0, noise, (len(X), 2)),
            project(X1) + rng.normal(0, noise, (len(X), 2)))


@pytest.mark.parametrize("estimator", ["lmeds", "usac-lmeds", "ransac", "magsac"])
@pytest.mark.parametrize("selection", ["heuristic", "cheirality"])
def test_recovers_known_rotation_and_direction(estimator, selection):
    R = rotvec_to_rot(np.radians([0.5, 3.0, -0.3]))
    c = np.array([0.2, 0.05, 1.5])
    p0, p1 = two_views(R, c, noise=0.3)
    m = estimate_motion(p0, p1, K, MotionConfig(estimator=estimator, selection=selection))
    assert m.status == "ok"
    assert rotation_angle_deg(m.R.T @ R) < 0.1
    direction = c / np.linalg.norm(c)
    assert math.degrees(math.acos(np.clip(m.direction @ direction, -1, 1))) < 1.0
    assert m.inlier_ratio > 0.8


def test_outliers_do_not_break_lmeds():
    R = rotvec_to_rot(np.radians([0.0, -2.0, 0.0]))
    c = np.array([0.0, 0.0, 1.0])
    p0, p1 = two_views(R, c, noise=0.2)
    rng = np.random.default_rng(5)
    bad = rng.choice(len(p1), 40, replace=False)
    p1[bad] += rng.uniform(-40, 40, (40, 2))
    m = estimate_motion(p0, p1, K, MotionConfig())
    assert rotation_angle_deg(m.R.T @ R) < 0.15
    assert m.direction[2] > 0.99


def test_heuristic_prefers_forward_when_reversing():
    R = np.eye(3)
    c = np.array([0.0, 0.0, -1.0])  # the camera backs up
    p0, p1 = two_views(R, c)
    fwd = estimate_motion(p0, p1, K, MotionConfig())
    assert fwd.direction[2] > 0.99  # the paper's heuristic: translation taken as forward
    rev = estimate_motion(p0, p1, K, MotionConfig(allow_reverse=True))
    assert rev.direction[2] < -0.99  # cheirality tells reversing apart


def test_sideways_translation_is_zeroed_by_threshold():
    c = np.array([1.0, 0.0, 0.2])
    p0, p1 = two_views(np.eye(3), c)
    m = estimate_motion(p0, p1, K, MotionConfig(sideways_ratio=2.0))
    assert m.status == "sideways" and np.allclose(m.direction, 0)
    m = estimate_motion(p0, p1, K, MotionConfig(sideways_ratio=10.0))
    assert m.status == "ok" and m.direction[0] > 0.9


def test_still_camera_and_too_few_points_hold_the_pose():
    p0, _ = two_views(np.eye(3), np.array([0, 0, 1.0]))
    m = estimate_motion(p0, p0 + 0.01, K, MotionConfig())
    assert m.status == "still" and not m.moved
    m = estimate_motion(p0[:5], p0[:5] + 3, K, MotionConfig(min_features=12))
    assert m.status == "few" and np.allclose(m.R, np.eye(3))


def test_implausible_rotation_is_rejected():
    R = rotvec_to_rot(np.radians([0.0, 40.0, 0.0]))
    p0, p1 = two_views(R, np.array([0, 0, 1.0]))
    keep = (p1[:, 0] > -2000) & (p1[:, 0] < 2800)
    m = estimate_motion(p0[keep], p1[keep], K, MotionConfig(max_rotation_deg=30))
    assert m.status == "rejected"


def test_spread_mask_thins_dense_clusters_only():
    xs, ys = np.meshgrid(np.arange(0, 800, 40.0), np.arange(0, 240, 40.0))
    even = np.c_[xs.ravel(), ys.ravel()]
    assert spread_mask(even, 1).all()  # no denser than an even spread: all kept
    rng = np.random.default_rng(0)
    cluster = rng.uniform([500, 100], [540, 160], (60, 2))
    pts = np.r_[even, cluster]
    keep = spread_mask(pts, 2)
    assert keep[: len(even)].mean() > 0.9
    assert keep[len(even):].sum() <= 12  # a 40x60 px patch spans a few buckets of ~30 px
    assert spread_mask(np.zeros((0, 2)), 2).shape == (0,)
    assert spread_mask(np.full((5, 2), 3.0), 2).sum() == 2  # coincident points: one bucket


def test_dense_cluster_on_a_moving_object_does_not_tip_the_rotation():
    """A turning car (1 deg yaw, 0.35 m forward) with a dense patch of features on something
    that keeps its place ahead of the camera (a cyclist at 8 m; bench/motion.py's scenes,
    8 of them): on every feature the robust fit can take the cluster for the scene and trade
    yaw for a sideways translation (the failure on kitti/raw_0005); bucketed, the static
    scene decides."""
    scenes = load_bench("motion").cluster_errors
    errors = {spread: scenes(MotionConfig(spread=spread), scenes=8, seeds=1)
              for spread in ("all", "bucket")}
    assert max(errors["all"]) > 0.5  # the paper's choice (every feature) is tipped
    assert max(errors["bucket"]) < 0.15


def test_a_solver_assertion_is_a_failed_estimate(monkeypatch):
    """OpenCV's five-point solver can assert (solvePoly) on a degenerate LMedS sample; seen
    on a KITTI drive with a still hood over 40 % of the frame. The pose holds; the run goes
    on."""
    import cv2

    import dashvo.motion.essential as essential

    def asserting(*args, **kwargs):
        raise cv2.error("solvePoly: std::abs(coeffs[n].re) + std::abs(coeffs[n].im) > DBL_EPSILON")

    p0, p1 = two_views(np.eye(3), np.array([0, 0, 1.0]))
    monkeypatch.setattr(essential.cv2, "findEssentialMat", asserting)
    m = estimate_motion(p0, p1, K, MotionConfig())
    assert m.status == "failed" and not m.moved and np.allclose(m.R, np.eye(3))


def test_usac_lmeds_keeps_opencvs_inlier_rule():
    """dashvo.motion.lmeds chooses inliers as OpenCV's LMedS does: on OpenCV's own model the
    rule gives OpenCV's mask; with 30 % gross outliers the fast LMedS keeps the scene."""
    import cv2

    from dashvo.motion.lmeds import find_essential_lmeds, lmeds_inliers, squared_sampson

    R_rel = rotvec_to_rot(np.radians([0.5, 4.0, -0.3]))
    p0, p1 = two_views(R_rel, np.array([0.2, 0.0, 1.0]), noise=0.5)
    rng = np.random.default_rng(5)
    bad = rng.choice(len(p0), 60, replace=False)
    p1[bad] += rng.uniform(-40, 40, (60, 2))
    E, mask = cv2.findEssentialMat(p0, p1, K, method=cv2.LMEDS, prob=0.999)
    Kinv = np.linalg.inv(K)
    x0, x1 = p0 @ Kinv[:2, :2].T + Kinv[:2, 2], p1 @ Kinv[:2, :2].T + Kinv[:2, 2]
    ours = lmeds_inliers(squared_sampson(E[:3], x0, x1))
    assert np.mean(ours == mask.ravel().astype(bool)) > 0.99
    E2, inl = find_essential_lmeds(p0, p1, K)
    good = np.ones(len(p0), bool)
    good[bad] = False
    # a displaced point can land near its epipolar line: a few of them pass, as in OpenCV's
    assert E2 is not None and inl[bad].mean() < 0.15 and inl[good].mean() > 0.9
    assert abs(inl[bad].mean() - mask.ravel()[bad].mean()) < 0.1


def test_usac_lmeds_draws_as_many_samples_as_opencvs_lmeds():
    """motion.lmeds_hypotheses = 0 draws OpenCV's LMedS count (ptsetreg.cpp's rule: 134 at
    0.999, 89 at 0.99): the same model as asking for that many, another with more."""
    from dashvo.motion.lmeds import find_essential_lmeds
    from dashvo.motion.opencv_lmeds import lmeds_sample_count

    assert lmeds_sample_count(0.999) == 134 and lmeds_sample_count(0.99) == 89
    R = rotvec_to_rot(np.radians([0.2, 1.0, 0.1]))
    p0, p1 = two_views(R, np.array([0.1, 0.0, 1.0]), noise=0.8, seed=6)
    default, _ = find_essential_lmeds(p0, p1, K)
    same, _ = find_essential_lmeds(p0, p1, K, 134)
    more, _ = find_essential_lmeds(p0, p1, K, 300)
    assert default is not None and same is not None and more is not None
    assert np.array_equal(default, same) and not np.array_equal(default, more)
    m = estimate_motion(p0, p1, K, MotionConfig(estimator="usac-lmeds", refine=False))
    m134 = estimate_motion(p0, p1, K, MotionConfig(estimator="usac-lmeds", refine=False,
                                                   lmeds_hypotheses=134))
    assert np.array_equal(m.R, m134.R)


@pytest.mark.parametrize("estimator", ["lmeds", "usac-lmeds"])
def test_seed_draws_other_samples_and_keeps_inliers_on_their_points(estimator):
    """motion.seed: other samples (OpenCV's LMedS sees the points in another order), the
    same motion within the noise, and the inlier mask still belongs to the points as given
    (the wrong matches are the outliers whatever the order)."""
    R = rotvec_to_rot(np.radians([0.3, 2.0, 0.0]))
    c = np.array([0.1, 0.0, 1.0])
    p0, p1 = two_views(R, c, noise=0.4, seed=3)
    rng = np.random.default_rng(8)
    bad = rng.choice(len(p1), 40, replace=False)
    p1[bad] += rng.uniform(-40, 40, (40, 2))
    runs = [estimate_motion(p0, p1, K, MotionConfig(estimator=estimator, seed=s, refine=False))
            for s in (0, 0, 1, 2)]
    assert np.array_equal(runs[0].R, runs[1].R)  # one seed, one answer
    assert not all(np.array_equal(runs[0].R, m.R) for m in runs[2:])  # other samples
    for m in runs:
        assert rotation_angle_deg(m.R.T @ R) < 0.3
        assert math.degrees(math.acos(np.clip(m.direction @ c / np.linalg.norm(c), -1, 1))) < 3


def test_lmeds_inliers_follow_the_points_through_a_shuffled_order():
    from dashvo.motion.essential import _essential

    R = rotvec_to_rot(np.radians([0.0, 1.5, 0.0]))
    p0, p1 = two_views(R, np.array([0.0, 0.0, 1.0]), noise=0.3, seed=4)
    bad = np.arange(0, len(p1), 5)
    p1[bad] += np.random.default_rng(2).uniform(-40, 40, (len(bad), 2))
    masks = []
    for seed in (0, 3, 7):
        found = _essential(p0, p1, K, MotionConfig(seed=seed))
        assert found is not None
        inl = found[1]
        # a displaced point can land near its epipolar line: a few of them pass
        assert inl[bad].mean() < 0.15 and np.delete(inl, bad).mean() > 0.9
        masks.append(inl)
    assert np.mean(masks[0] == masks[1]) > 0.95 and np.mean(masks[0] == masks[2]) > 0.95
