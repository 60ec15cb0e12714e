"""Pose helpers and Umeyama alignment."""

import numpy as np
import pytest

from dashvo.trajectory.align import umeyama
from dashvo.trajectory.integrate import PoseIntegrator, PoseRecord
from dashvo.trajectory.poses import (
    interpolate_pose,
    interpolate_rotations,
    make_pose,
    path_distances,
    path_length,
    quat_to_rot,
    rot_to_quat,
    rot_to_rotvec,
    rotation_angle_deg,
    rots_to_quats,
    rotvec_to_rot,
    slerp,
    yaw_deg,
    yaw_track_deg,
)


def test_quaternion_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(50):
        R = rotvec_to_rot(rng.normal(size=3))
        assert np.allclose(quat_to_rot(rot_to_quat(R)), R, atol=1e-9)
    assert np.allclose(rot_to_quat(np.eye(3)), [0, 0, 0, 1])


def test_quaternions_one_or_many_and_any_length():
    rng = np.random.default_rng(2)
    q = rng.normal(size=(20, 4))
    many = quat_to_rot(q)
    assert many.shape == (20, 3, 3)
    for k in range(20):
        np.testing.assert_allclose(many[k], quat_to_rot(q[k]), atol=1e-15)
        np.testing.assert_allclose(quat_to_rot(3.0 * q[k]), many[k], atol=1e-15)
        np.testing.assert_allclose(many[k] @ many[k].T, np.eye(3), atol=1e-12)


def _yaw(deg: float) -> np.ndarray:
    return rotvec_to_rot([0.0, np.radians(deg), 0.0])


def test_rotation_interpolation_between_and_beyond_samples():
    t = np.array([0.0, 1.0, 3.0])
    R = np.array([_yaw(0), _yaw(10), _yaw(50)])
    out = interpolate_rotations(t, R, np.array([-1.0, 0.5, 2.0, 3.0, 9.0]))
    assert [yaw_deg(r) for r in out] == pytest.approx([0, 5, 30, 50, 50])
    np.testing.assert_allclose(slerp(R[1], R[2], 0.25), _yaw(20), atol=1e-12)


def test_heading_of_one_rotation_and_of_a_track():
    assert yaw_deg(_yaw(30)) == pytest.approx(30.0)  # turning right: optical axis to +x
    assert yaw_deg(_yaw(200)) == pytest.approx(-160.0)  # one rotation: wrapped
    track = yaw_track_deg(np.array([_yaw(a) for a in range(0, 361, 20)]))
    assert track == pytest.approx(np.arange(0, 361, 20))  # a sequence: unwrapped


def test_path_length_and_distances():
    pts = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [3.0, 4.0, 2.0]])
    assert path_distances(pts) == pytest.approx([0.0, 5.0, 7.0])
    assert path_length(pts) == 7.0 and path_length(pts[:, :2]) == 5.0
    assert path_length(pts[:1]) == 0.0 and path_length(np.zeros((0, 3))) == 0.0


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(40, 3))
    R = rotvec_to_rot([0.2, -0.5, 0.3])
    y = 2.5 * x @ R.T + [1.0, -2.0, 0.5]
    al = umeyama(x, y)
    assert al.s == pytest.approx(2.5) and np.allclose(al.R, R) and np.allclose(al.apply(x), y)
    rigid = umeyama(x, x @ R.T, with_scale=False)
    assert rigid.s == 1.0 and np.allclose(rigid.R, R)


def test_interpolation_and_integration():
    T0 = np.eye(4)
    T1 = make_pose(rotvec_to_rot([0, np.radians(10), 0]), [0, 0, 2])
    mid = interpolate_pose(T0, T1, 0.5)
    assert rotation_angle_deg(mid[:3, :3]) == pytest.approx(5.0)
    assert np.allclose(mid[:3, 3], [0, 0, 1])
    integ = PoseIntegrator()
    for i in range(4):
        integ.add_frame(PoseRecord(i, i * 0.1, np.eye(4)))
        if i == 0:
            integ.hold()
    integ.add_motion(np.eye(3), np.array([0, 0, 1.0]), 3.0)
    recs = integ.finish()
    assert [r.pose[2, 3] for r in recs] == pytest.approx([0, 1, 2, 3])


def test_reintegration_changes_lengths_not_directions():
    integ = PoseIntegrator()
    for i in range(7):
        integ.add_frame(PoseRecord(i, i * 0.5, np.eye(4), speed=2.0))
        if i == 0:
            integ.hold()
        if i == 3:  # window 1: frames 1..3, 3 x 0.5 s x 2 m/s = 3 m
            integ.add_motion(np.eye(3), np.array([0, 0, 1.0]), 3.0)
    integ.add_motion(np.eye(3), np.array([1.0, 0, 0]), 0.0)  # window 2 moved at zero speed
    recs = integ.finish()
    assert recs[3].pose[2, 3] == pytest.approx(3.0) and recs[6].pose[0, 3] == pytest.approx(0.0)
    recs = integ.reintegrate(np.array([2.0, 4, 4, 4, 1, 1, 1]))
    assert len(recs) == 7
    assert recs[3].pose[:3, 3] == pytest.approx([0, 0, 6.0])  # twice as fast: twice as far
    assert recs[6].pose[:3, 3] == pytest.approx([1.5, 0, 6.0])  # now it has a length
    assert recs[5].speed == 1.0 and recs[5].pose[0, 3] == pytest.approx(1.0)


def test_slerp_follows_the_geodesic():
    """The interpolation gives the rotations of the geodesic formula
    R0 expm(a logm(R0^T R1)), turns of up to 170 degrees between samples included."""
    rng = np.random.default_rng(3)
    t = np.array([0.0, 0.4, 0.5, 1.0, 2.5])
    R = np.array([rotvec_to_rot(rng.normal(0, 1.0, 3)) for _ in t])
    tn = np.linspace(-0.5, 3.0, 41)

    def own(R0, R1, a):
        return R0 @ rotvec_to_rot(a * rot_to_rotvec(R0.T @ R1))

    j = np.clip(np.searchsorted(t, np.clip(tn, 0, 2.5), side="right") - 1, 0, len(t) - 2)
    want = []
    for jj, tt in zip(j, np.clip(tn, 0, 2.5)):
        span = t[jj + 1] - t[jj]
        want.append(own(R[jj], R[jj + 1], (tt - t[jj]) / span if span > 0 else 0.0))
    np.testing.assert_allclose(interpolate_rotations(t, R, tn), want, atol=1e-12)
    for a in (0.0, 0.3, 1.0):
        np.testing.assert_allclose(slerp(R[0], R[3], a), own(R[0], R[3], a), atol=1e-12)


def test_slerp_matches_scipy_including_half_turns():
    """The own interpolation (written to keep scipy.spatial out of a run) gives scipy's
    Slerp to rounding, for random rotations, the identity and turns of 180 degrees."""
    from scipy.spatial.transform import Rotation, Slerp

    R = Rotation.random(40, random_state=5).as_matrix()
    R[0] = np.eye(3)
    R[1] = rotvec_to_rot([np.pi, 0.0, 0.0])
    R[2] = rotvec_to_rot([0.0, np.pi - 1e-9, 0.0])
    R[3] = rotvec_to_rot([0.3, 0.0, np.pi])
    t = np.cumsum(np.r_[0.0, np.random.default_rng(1).uniform(0.1, 1.0, 39)])
    tn = np.linspace(t[0] - 1.0, t[-1] + 1.0, 400)
    want = Slerp(t, Rotation.from_matrix(R))(np.clip(tn, t[0], t[-1])).as_matrix()
    np.testing.assert_allclose(interpolate_rotations(t, R, tn), want, atol=1e-12)
    for k in range(4):
        for a in (0.0, 0.25, 1.0):
            ref = Slerp([0.0, 1.0], Rotation.from_matrix(R[k:k + 2]))(a).as_matrix()
            np.testing.assert_allclose(slerp(R[k], R[k + 1], a), ref, atol=1e-12)


def test_quaternions_of_every_branch_match_scipy():
    """rots_to_quats (and rot_to_quat) through each of Shepperd's four branches (largest w,
    x, y, z) give scipy's quaternion, sign chosen so that qw >= 0."""
    from scipy.spatial.transform import Rotation

    R = np.array([rotvec_to_rot(v) for v in ([0.1, 0.2, 0.3], [3.0, 0.1, 0.0],
                                             [0.0, 3.0, 0.1], [0.1, 0.0, 3.0])]
                 + [rotvec_to_rot(v) for v in np.random.default_rng(4).normal(0, 2, (30, 3))])
    want = Rotation.from_matrix(R).as_quat()
    want[want[:, 3] < 0] *= -1
    np.testing.assert_allclose(rots_to_quats(R), want, atol=1e-12)
    for r, w in zip(R, want):
        np.testing.assert_allclose(rot_to_quat(r), w, atol=1e-12)
