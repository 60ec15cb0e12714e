"""The gyro prior: window rotations from gyro rates (offset, mapping, bias), the gyro's lag to
CORI, the session's checks against the VO's windows, the bias fit, and a window's motion with
the prior. Synthetic, with known answers."""

import math

import numpy as np
import pytest

from dashvo.config import ImuConfig, MotionConfig, PriorUse
from dashvo.motion.essential import MotionEstimate, MotionStatus, RotationSource
from dashvo.motion.prior_motion import GyroPriorSession, _BiasFit, estimate_with_prior
from dashvo.telemetry.imu_prior import (
    GyroSamples,
    ImageOrientation,
    RotationPrior,
    gyro_lag_to_cori,
)
from dashvo.trajectory.poses import rot_to_rotvec, rotation_angle_deg, rotvec_to_rot

K = np.array([[700.0, 0, 400], [0, 700.0, 240], [0, 0, 1]])
RATE_HZ = 200.0


def wobble(t: np.ndarray) -> np.ndarray:
    """(M, 3) rad/s: a hand-held camera's rates, different on each axis (no symmetry)."""
    return np.c_[0.3 * np.sin(2.1 * t), 0.5 * np.sin(1.3 * t + 1.0) + 0.2 * np.sin(5.0 * t),
                 0.15 * np.cos(3.7 * t)]


def gyro(duration=12.0, rates=wobble) -> GyroSamples:
    t = np.arange(0, duration, 1 / RATE_HZ)
    return GyroSamples(t, rates(t))


def windows(start=1.0, stop=10.0, step=0.133):
    t0 = np.arange(start, stop, step)
    return t0, t0 + step


def test_constant_rate_rotation_offset_mapping_bias():
    w = np.array([0.1, -0.2, 0.05])
    g = gyro(rates=lambda t: np.tile(w, (len(t), 1)))
    p = RotationPrior(g)
    assert rot_to_rotvec(p.rotation(2.0, 2.5)) == pytest.approx(w * 0.5, abs=1e-9)
    # the bias comes out, the offset shifts the window along the (constant) rates
    p.bias = w.copy()
    assert rotation_angle_deg(p.rotation(2.0, 2.5)) < 1e-9
    # a mapping P turns the rotation's axis: P R P^T
    P = np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]])
    p = RotationPrior(g, mapping=P, offset=0.3)
    assert rot_to_rotvec(p.rotation(2.0, 2.5)) == pytest.approx(P @ w * 0.5, abs=1e-9)
    assert p.covers(0.5, 12.0) and not p.covers(0.1, 1.0)


def test_exact_chain_and_first_order_agree_on_small_windows():
    p = RotationPrior(gyro())
    t0, t1 = windows()
    exact = np.array([rot_to_rotvec(p.rotation(a, b)) for a, b in zip(t0, t1)])
    first = p.rotvecs(t0, t1)
    assert np.degrees(np.linalg.norm(exact - first, axis=1)).max() < 0.01
    # a window split in two chains to the whole
    R = p.rotation(3.0, 3.2) @ p.rotation(3.2, 3.5)
    assert rotation_angle_deg(R.T @ p.rotation(3.0, 3.5)) < 1e-9


def test_gyro_lag_to_cori_is_recovered():
    g = gyro()
    lag = -0.016  # the gyro's stamps are 16 ms late
    tc = np.arange(0.5, 11.0, 1 / 30.0)
    body = RotationPrior(g.shifted(lag))
    Rb = [np.eye(3)]
    for a, b in zip(tc[:-1], tc[1:]):
        Rb.append(Rb[-1] @ body.rotation(a, b))
    Qc = np.transpose(np.array(Rb), (0, 2, 1))  # CORI rotates world into the body
    image = ImageOrientation(tc, Qc, np.tile(np.eye(3), (len(tc), 1, 1)))
    assert gyro_lag_to_cori(g, image) == pytest.approx(lag, abs=0.0015)
    # with IORI fixed the image turns with the body: A = identity
    p = RotationPrior(g, image, gyro_lag=lag)
    assert rotation_angle_deg(p.rotation(2.0, 2.4).T @ body.rotation(2.0, 2.4)) < 1e-6


def fake_vo(p_true: RotationPrior, t0, t1, noise_deg=0.02, seed=0):
    """VO window rotations: the true prior's, with noise."""
    rng = np.random.default_rng(seed)
    out = []
    for a, b in zip(t0, t1):
        rv = rot_to_rotvec(p_true.rotation(a, b)) + np.radians(rng.normal(0, noise_deg, 3))
        out.append(rotvec_to_rot(rv))
    return out


def run_session(session: GyroPriorSession, t0, t1, Rs):
    for a, b, R in zip(t0, t1, Rs):
        session.rotation_for(a, b)
        session.observe(a, b, MotionEstimate(R, np.array([0, 0, 1.0]), MotionStatus.OK))


def test_session_finds_the_offset_and_keeps_the_known_mapping():
    g = gyro()
    t0, t1 = windows()
    Rs = fake_vo(RotationPrior(g, offset=0.12), t0, t1)
    s = GyroPriorSession(RotationPrior(g), ImuConfig(bias=False))
    run_session(s, t0, t1, Rs)
    assert s.checks.checks >= 1
    assert s.prior.offset == pytest.approx(0.12, abs=0.011)
    assert np.array_equal(s.prior.mapping, np.eye(3)) and s.active
    assert s.checks.mapping_cos is not None and s.checks.mapping_cos > 0.95
    assert s.windows == {"vo": len(t0), "prior": 0, "fused": 0}  # as the estimates said
    assert s.warnings == []


def walk(t: np.ndarray) -> np.ndarray:
    """(M, 3) rad/s: a walker's camera, yawing left on one step and right on the next (a
    stride of 1 s), bobbing in pitch with every step, and rolling slowly."""
    return np.c_[0.1 * np.sin(4 * math.pi * t), 0.4 * np.sin(2 * math.pi * t),
                 0.02 * np.sin(0.5 * t)]


def test_the_offset_search_is_not_fooled_by_a_walkers_steps():
    """Half a stride away the window rotations have the same magnitudes but the opposite
    yaw: the magnitudes correlate there about as well as at the true offset, the mapped
    vectors do not. The session searches with the vectors and keeps the true offset."""
    from dashvo.motion.prior_motion import _best_offset

    g = gyro(rates=walk)
    t0, t1 = windows()
    Rs = fake_vo(RotationPrior(g), t0, t1, noise_deg=0.05)
    rv = np.array([rot_to_rotvec(R) for R in Rs])
    prior = RotationPrior(g)
    half = np.array([0.0, 0.5])
    _, mag_corr, _ = _best_offset(prior, t0, t1, half[1:], rv, None)
    _, vec_corr, vec_here = _best_offset(prior, t0, t1, half[1:], rv, prior.mapping)
    assert mag_corr > 0.9 and vec_corr < 0.0 and vec_here > 0.99
    off, corr, _ = _best_offset(prior, t0, t1, np.linspace(-0.5, 0.5, 201), rv, prior.mapping)
    assert off == pytest.approx(0.0, abs=0.011) and corr > 0.99
    s = GyroPriorSession(RotationPrior(g), ImuConfig(bias=False))
    run_session(s, t0, t1, Rs)
    assert s.checks.checks >= 1 and s.prior.offset == pytest.approx(0.0, abs=0.011)


def test_the_offset_search_maps_the_gyro_not_the_vo():
    """With another axis mapping in force the gyro's rotations are mapped onto the VO's, whose
    own stay as measured: the offset is found through the mapping."""
    from dashvo.motion.prior_motion import _best_offset

    g = gyro()
    t0, t1 = windows()
    P = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])
    rv = np.array([rot_to_rotvec(R) for R in
                   fake_vo(RotationPrior(g, mapping=P, offset=0.12), t0, t1)])
    off, corr, _ = _best_offset(RotationPrior(g, mapping=P), t0, t1, np.linspace(-0.5, 0.5, 201),
                                rv, P)
    assert off == pytest.approx(0.12, abs=0.011) and corr > 0.99


def test_session_fits_another_mapping_and_drops_a_gyro_that_explains_nothing():
    g = gyro()
    t0, t1 = windows()
    P = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])  # the axes as another camera's
    s = GyroPriorSession(RotationPrior(g), ImuConfig(bias=False, offset_search_s=0.0))
    run_session(s, t0, t1, fake_vo(RotationPrior(g, mapping=P), t0, t1))
    assert np.array_equal(s.prior.mapping, P) and s.active
    assert "axis mapping fitted" in s.warnings[0]
    other = gyro(rates=lambda t: np.c_[0.4 * np.sin(0.7 * t + 2), 0.3 * np.cos(2.9 * t),
                                       0.5 * np.sin(4.3 * t)])
    s = GyroPriorSession(RotationPrior(g), ImuConfig(bias=False, offset_search_s=0.0))
    run_session(s, t0, t1, fake_vo(RotationPrior(other), t0, t1))
    assert not s.active and "do not follow" in s.warnings[-1]
    assert s.rotation_for(5.0, 5.1) is None  # the VO alone from then on


def test_bias_fit_finds_a_real_bias_and_leaves_none_where_there_is_none():
    rng = np.random.default_rng(1)
    t0, t1 = windows(0.0, 60.0)
    x = np.radians(rng.normal(0, 0.5, (len(t0), 3)))
    bias = np.radians([0.3, 0.0, -0.2])  # deg/s
    for true, applied in ((bias, [True, False, True]), (np.zeros(3), [False] * 3)):
        fit = _BiasFit(memory_s=1e9)
        for a, b, xi in zip(t0, t1, x):
            vo = 0.8 * xi - true * (b - a) + np.radians(rng.normal(0, 0.03, 3))
            fit.add(b, xi, vo - xi, b - a)
        est = fit.solve(ridge_s2=1.0, significance=3.0)
        assert est.value == pytest.approx(np.degrees(true), abs=0.05)
        assert list(est.applied) == applied
        assert est.vo_scale == pytest.approx(0.8, abs=0.02)


def two_views(R, c, noise=0.2, n=200, seed=0):
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(-15, 15, n), rng.uniform(-3, 1.5, n), rng.uniform(6, 60, n)]

    def project(P):
        x = P @ K.T
        return x[:, :2] / x[:, 2:] + rng.normal(0, noise, (n, 2))

    return project(X), project((X - c) @ R)


@pytest.mark.parametrize("use", list(PriorUse))
def test_window_motion_with_the_prior(use):
    R = rotvec_to_rot(np.radians([0.3, 2.0, -0.2]))
    c = np.array([0.05, 0.0, 1.0]) / math.hypot(0.05, 1.0)
    p0, p1 = two_views(R, c)
    prior = rotvec_to_rot(np.radians([0.3, 2.05, -0.2]))  # the gyro, 0.05 deg off
    m = estimate_with_prior(p0, p1, K, MotionConfig(), prior, ImuConfig(use=use))
    assert m.status == "ok" and m.vo_rotation is not None
    assert rotation_angle_deg(m.vo_rotation.T @ R) < 0.2
    assert math.degrees(math.acos(np.clip(m.direction @ c, -1, 1))) < 2.0
    if use == PriorUse.FUSED:
        assert m.source == RotationSource.FUSED
        assert rotation_angle_deg(m.R.T @ prior) < 0.05
    else:
        assert m.source == RotationSource.PRIOR and rotation_angle_deg(m.R.T @ prior) < 1e-9
    if use == PriorUse.ORIENTATION:  # the window's own geometry stays the VO's
        assert m.solved_with is m.vo_rotation
        assert rotation_angle_deg(m.geometry_rotation.T @ m.vo_rotation) == 0.0
    else:
        assert m.geometry_rotation is m.R


def test_no_prior_is_the_vo_alone_and_still_holds():
    R = rotvec_to_rot(np.radians([0.0, 1.0, 0.0]))
    p0, p1 = two_views(R, np.array([0.0, 0.0, 1.0]))
    from dashvo.motion.essential import estimate_motion

    vo = estimate_motion(p0, p1, K, MotionConfig())
    m = estimate_with_prior(p0, p1, K, MotionConfig(), None, ImuConfig())
    assert np.array_equal(m.R, vo.R) and m.source == RotationSource.VO
    still = estimate_with_prior(p0, p0 + 0.01, K, MotionConfig(), R, ImuConfig())
    assert still.status == "still"


@pytest.mark.parametrize("use", list(PriorUse))
def test_a_window_the_vo_loses_turns_by_the_prior_and_stays_lost(use):
    """Too few features (a dark frame, a lens covered): the status stays lost (a tracking
    gap), the position holds, the rotation is the gyro's."""
    R = rotvec_to_rot(np.radians([0.2, 3.0, -0.1]))
    p0, p1 = two_views(R, np.array([0.0, 0.0, 1.0]))
    m = estimate_with_prior(p0[:4], p1[:4], K, MotionConfig(), R, ImuConfig(use=use))
    assert m.status == MotionStatus.FEW and m.status.lost and not m.moved
    assert m.source == RotationSource.PRIOR and rotation_angle_deg(m.R.T @ R) < 1e-12
    assert not np.any(m.direction)
    without = estimate_with_prior(p0[:4], p1[:4], K, MotionConfig(), None, ImuConfig(use=use))
    assert without.status == MotionStatus.FEW and np.array_equal(without.R, np.eye(3))


def test_the_gyros_translation_fit_keeps_its_own_samples():
    """With the gyro's rotation the direction comes from two-point samples (300 of them,
    dashvo.motion.known_rotation); motion.lmeds_hypotheses is the five-point fit's count and
    does not move it."""
    R = rotvec_to_rot(np.radians([0.3, 2.0, -0.2]))
    c = np.array([0.05, 0.0, 1.0]) / math.hypot(0.05, 1.0)
    p0, p1 = two_views(R, c)
    cfg = ImuConfig(use=PriorUse.PRIOR)
    a = estimate_with_prior(p0, p1, K, MotionConfig(), R, cfg)
    b = estimate_with_prior(p0, p1, K, MotionConfig(lmeds_hypotheses=7), R, cfg)
    assert a.status == "ok" and np.array_equal(a.direction, b.direction)
    assert math.degrees(math.acos(np.clip(a.direction @ c, -1, 1))) < 2.0


@pytest.mark.parametrize("with_image", [False, True])
def test_a_turned_prior_gives_the_rotations_in_the_turned_axes(with_image):
    """A video turned upright by a quarter turn: the prior's rotations are M R M^T, with
    CORI/IORI's correction turned alike (dashvo.input.frames.upright_axes)."""
    from dashvo.input.frames import upright_axes

    g = gyro()
    image = None
    if with_image:
        t = np.arange(0, 12, 0.1)
        Qc = np.array([rotvec_to_rot(np.array([0.1, 0.2 * s, 0.05])) for s in np.sin(t)])
        Qi = np.array([rotvec_to_rot(np.array([0.02 * s, 0.0, 0.1])) for s in np.cos(t)])
        image = ImageOrientation(t, Qc, Qi)
    prior = RotationPrior(g, image, offset=0.2, gyro_lag=0.01)
    M = upright_axes(1)
    turned = prior.turned(M)
    for t0, t1 in zip(*windows()):
        assert np.allclose(turned.rotation(t0, t1), M @ prior.rotation(t0, t1) @ M.T)
    assert turned.frame is prior.frame and turned.offset == prior.offset
