"""dashvo.motion.opencv_lmeds: OpenCV's LMedS essential matrix, bit for bit, in less time."""

import cv2
import numpy as np
import pytest

import dashvo
import dashvo.motion.essential as essential
from dashvo.motion.opencv_lmeds import (
    degenerate_samples,
    find_essential_opencv_lmeds,
    five_point_solutions,
    normalise,
    opencv_samples,
)
from dashvo.options import RunOptions
from dashvo.trajectory.poses import rotvec_to_rot

K = np.array([[718.0, 0, 607.0], [0, 718.0, 185.0], [0, 0, 1]])


def _views(n, seed, outliers=0.3, noise=0.5, rotation_deg=(0.5, 2.0, 0.2),
           centre=(0.05, 0.0, 1.0)):
    """Pixel positions (n, 2) of a street-like scene from two cameras, some matches wrong."""
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(-15, 15, n), rng.uniform(-3, 1.6, n), rng.uniform(5, 60, n)]
    R = rotvec_to_rot(np.radians(rotation_deg))
    X1 = (X - np.array(centre)) @ R
    p0 = X @ K.T
    p1 = X1 @ K.T
    p0 = p0[:, :2] / p0[:, 2:] + rng.normal(0, noise, (n, 2))
    p1 = p1[:, :2] / p1[:, 2:] + rng.normal(0, noise, (n, 2))
    bad = rng.random(n) < outliers
    p1[bad] += rng.uniform(-60, 60, (bad.sum(), 2))
    return p0, p1


def _opencv(p0, p1, confidence=0.999):
    E, mask = cv2.findEssentialMat(p0, p1, K, method=cv2.LMEDS, prob=confidence)
    return E, mask.ravel().astype(bool)


@pytest.mark.parametrize("n", [6, 9, 40, 150, 320])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_same_essential_matrix_and_inliers_as_opencv(n, seed):
    p0, p1 = _views(n, seed)
    E, inliers = find_essential_opencv_lmeds(p0, p1, K)
    E_cv, inliers_cv = _opencv(p0, p1)
    assert np.array_equal(E, E_cv[:3]) and np.array_equal(inliers, inliers_cv)


@pytest.mark.parametrize("confidence", [0.9, 0.99, 0.9999])
def test_the_same_answer_at_other_confidences(confidence):
    """Another confidence: another number of OpenCV's samples (its count at 45 % outliers)."""
    p0, p1 = _views(120, 5, outliers=0.45)
    E, inliers = find_essential_opencv_lmeds(p0, p1, K, confidence)
    E_cv, inliers_cv = _opencv(p0, p1, confidence)
    assert np.array_equal(E, E_cv[:3]) and np.array_equal(inliers, inliers_cv)


def test_five_point_solutions_are_essential_and_hold_the_true_motion():
    """On exact correspondences one of a sample's solutions is the true E (up to sign), and
    every real one meets the five epipolar constraints and the essential matrix's own. (The
    solutions only rank the samples, within a 20 % margin of the least median, so 1e-5 of
    unit-norm E is far more than enough; LAPACK's eigenvectors give 2e-6 at worst here.)"""
    R = rotvec_to_rot(np.radians([1.0, -3.0, 0.5]))
    c = np.array([0.2, -0.05, 1.0])
    t = -R.T @ c  # X1 = R^T (X - c) = R^T X + t
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    E_true = tx @ R.T
    E_true /= np.linalg.norm(E_true)
    S = 40
    p0, p1 = _views(5 * S, 3, outliers=0.0, noise=0.0, rotation_deg=(1.0, -3.0, 0.5),
                    centre=c)
    x0, x1 = normalise(p0, K).reshape(S, 5, 2), normalise(p1, K).reshape(S, 5, 2)
    Es, real = five_point_solutions(x0, x1)
    assert real.any(axis=1).all()
    for s in range(S):
        sols = Es[s][real[s]]
        assert min(min(np.abs(E - E_true).max(), np.abs(E + E_true).max()) for E in sols) < 1e-5
        h0 = np.c_[x0[s], np.ones(5)]
        h1 = np.c_[x1[s], np.ones(5)]
        for E in sols:
            assert np.abs(np.einsum("ni,ij,nj->n", h1, E, h0)).max() < 1e-12
            assert abs(np.linalg.det(E)) < 1e-9
            assert np.abs(2 * E @ E.T @ E - np.trace(E @ E.T) * E).max() < 1e-7


def test_samples_are_distinct_indices_and_the_same_every_call():
    a = opencv_samples(57, 134)
    assert a.shape == (134, 5) and a.min() >= 0 and a.max() < 57
    assert all(len(set(row)) == 5 for row in a)
    assert np.array_equal(a, opencv_samples(57, 134)) and not a.flags.writeable
    assert not np.array_equal(opencv_samples(58, 134), a)


def _outcome(f):
    try:
        E, inliers = f()
    except cv2.error:
        return "raised"
    return E[:3].tobytes() + inliers.tobytes()


@pytest.mark.parametrize("case", ["still hood", "on a line", "rotation only"])
def test_degenerate_input_behaves_as_opencv_does(case):
    """Where OpenCV's solver asserts on a sample (all five points explained by a rotation,
    or on one line) the estimate is left to OpenCV: the same error, or the same answer."""
    rng = np.random.default_rng(4)
    p0, p1 = _views(90, 7, outliers=0.1)
    if case == "still hood":  # most points never move, at whole pixels, as a hood's corners
        still = rng.random(90) < 0.8
        p0[still] = np.round(p0[still])
        p1[still] = p0[still]
    elif case == "on a line":  # a row of corners at one image row in view 0
        p0[:60, 1] = 300.0
    else:  # the camera turned on the spot: every point moves by the rotation alone
        R = rotvec_to_rot(np.radians([0.3, 1.5, 0.0]))
        h = np.c_[p0, np.ones(90)] @ np.linalg.inv(K).T @ R.T @ K.T
        p1 = h[:, :2] / h[:, 2:]
    samples = opencv_samples(90, 134)
    assert degenerate_samples(p0, p1, K, samples).any()
    mine = _outcome(lambda: find_essential_opencv_lmeds(p0, p1, K))
    theirs = _outcome(lambda: _opencv(p0, p1))
    assert mine == theirs


def test_ordinary_samples_are_not_degenerate():
    p0, p1 = _views(200, 8)
    samples = opencv_samples(200, 134)
    assert not degenerate_samples(p0, p1, K, samples).any()


@pytest.mark.parametrize("drive, options", [
    ("kitti/snippet_a", RunOptions(camera_height=1.65)),
    ("dashcam/solidWhiteRight.mp4", RunOptions(camera_height=1.2)),
])
def test_every_estimate_of_a_real_drive_is_opencvs(data_dir, monkeypatch, drive, options):
    """Each essential matrix of a real run against cv2.findEssentialMat on the same points:
    equal bit for bit (the dashcam clip has an estimate where OpenCV's own solver is off by
    enough on the sample with the least median that another sample wins)."""
    seen = []

    def both(p0, p1, K, confidence):
        mine = find_essential_opencv_lmeds(p0, p1, K, confidence)
        E, mask = cv2.findEssentialMat(p0, p1, K, method=cv2.LMEDS, prob=confidence)
        seen.append(mine is not None and np.array_equal(mine[0], E[:3])
                    and np.array_equal(mine[1], mask.ravel().astype(bool)))
        return mine

    monkeypatch.setattr(essential, "find_essential_opencv_lmeds", both)
    dashvo.run(data_dir / drive, options=options)
    assert len(seen) >= 20 and all(seen)
