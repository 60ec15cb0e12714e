"""The speed filter and smoother over windows, and the road normal filter, on made-up
measurements with known answers."""

import math

import numpy as np
import pytest

from dashvo.speed.fusion import SpeedFilter
from dashvo.speed.normal_filter import GroundNormalFilter
from dashvo.speed.plane import ground_normal, normal_angles, tangent_basis
from dashvo.trajectory.poses import rotvec_to_rot


def _feed(f, times, z, sigma):
    return [f.update(float(t), float(v), float(s)) for t, v, s in zip(times, z, sigma)]


def test_constant_speed_is_recovered_and_outliers_rejected():
    rng = np.random.default_rng(0)
    t = np.arange(0, 20, 0.1)
    z = 10 + rng.normal(0, 0.5, len(t))
    z[[30, 31, 90]] = [2.0, 25.0, 0.5]  # a car ahead, a mistracked window
    f = SpeedFilter(accel_noise=2.0)
    out = _feed(f, t, z, np.full(len(t), 0.5))
    assert out[31].rejected and out[90].rejected and not out[50].rejected
    sm = f.smoothed()
    assert np.abs(sm.speeds - 10).max() < 0.5
    # the causal speed settles too, and the fitted speed change is small for a steady speed
    assert abs(out[-1].speed - 10) < 0.6
    assert sm.accel_noise < 2.0


def test_windows_without_road_hold_the_speed():
    t = np.arange(0, 6, 0.1)
    z = np.full(len(t), 8.0)
    z[20:40] = np.nan  # two seconds without a length
    f = SpeedFilter(accel_noise=1.0)
    out = _feed(f, t, z, np.full(len(t), 0.2))
    assert all(abs(o.speed - 8.0) < 1e-6 for o in out[20:40])
    assert out[39].sigma > out[19].sigma  # less sure, not zero
    assert np.allclose(f.smoothed().speeds, 8.0)


def test_a_speed_change_is_followed_and_a_wrong_start_recovers():
    t = np.arange(0, 10, 0.1)
    truth = np.where(t < 5, 10.0, 4.0 + 0 * t)  # brakes hard at 5 s
    truth[(t >= 5) & (t < 6)] = np.linspace(10, 4, 10)
    z = truth.copy()
    z[0] = 30.0  # the first window was wrong
    f = SpeedFilter(accel_noise=1.0, gate=3.0, reset_after=3)
    _feed(f, t, z, np.full(len(t), 0.2))
    sm = f.smoothed()
    assert abs(sm.speeds[-1] - 4.0) < 0.2 and abs(sm.speeds[10] - 10.0) < 0.2
    assert np.abs(sm.speeds[3:] - truth[3:]).max() < 1.5


def test_unfitted_smoother_uses_the_configured_noise():
    t = np.arange(0, 3, 0.1)
    f = SpeedFilter(accel_noise=0.5)
    _feed(f, t, np.full(len(t), 3.0), np.full(len(t), 0.1))
    sm = f.smoothed(fit=False)
    assert sm.accel_noise == pytest.approx(0.5) and sm.noise_scale == 1.0


def test_no_measurement_at_all_gives_nan():
    f = SpeedFilter(accel_noise=1.0)
    _feed(f, [0.0, 0.1], [math.nan, math.nan], [math.inf, math.inf])
    assert np.isnan(f.smoothed().speeds).all()


def test_normal_filter_finds_the_road_seen_from_turning_cameras():
    """The road is pitched 1.5 deg and rolled -0.8 deg in the world; each window sees it from
    a camera that has turned (yaw up to 90 deg, pitching with the brakes), with noise. The
    filter, started at the level guess, converges; a wild observation is not used."""
    rng = np.random.default_rng(1)
    true_w = ground_normal(math.radians(1.5), math.radians(-0.8))
    f = GroundNormalFilter(ground_normal(0.0), sigma_deg=3.0, drift_deg=0.05)
    info = np.diag([4e4, 1e4])  # 1/rad^2: pitch better known than roll
    for k in range(200):
        R_wc = rotvec_to_rot(np.radians([rng.normal(0, 1.0), 90.0 * k / 200, 0.0]))
        n_c = R_wc.T @ true_w
        basis = tangent_basis(n_c)
        noise = rng.multivariate_normal([0, 0], np.linalg.inv(info))
        obs = n_c + basis @ noise
        f.predict(0.1 * k)
        f.update(R_wc, obs / np.linalg.norm(obs), basis, info, 1.0)
    pitch, roll = normal_angles(f.n)
    assert math.degrees(pitch) == pytest.approx(1.5, abs=0.1)
    assert math.degrees(roll) == pytest.approx(-0.8, abs=0.15)
    R = rotvec_to_rot(np.radians([0, 45.0, 0]))
    wild = R.T @ ground_normal(math.radians(12.0))
    assert not f.update(R, wild, tangent_basis(wild), info, 1.0)
    assert f.rejected >= 1


def test_lengths_that_jump_from_window_to_window_are_called_erratic():
    """A steady speed with honest errors is not erratic; lengths that wander by 3 m/s from one
    0.2 s window to the next (15 m/s^2, no vehicle brakes so), each claiming 2 % accuracy, make
    the fit take its largest speed change: erratic."""
    rng = np.random.default_rng(1)
    t = np.arange(0, 10, 0.2)
    steady = SpeedFilter(accel_noise=1.5)
    _feed(steady, t, 10 + rng.normal(0, 0.2, len(t)), np.full(len(t), 0.2))
    assert not steady.smoothed().erratic
    jumpy = SpeedFilter(accel_noise=1.5)
    _feed(jumpy, t, np.abs(20 + np.cumsum(rng.normal(0, 3.0, len(t)))), np.full(len(t), 0.2))
    assert jumpy.smoothed().erratic
    assert not jumpy.smoothed(fit=False).erratic  # nothing fitted, nothing to say


def test_a_start_on_bad_windows_is_mended_by_the_pass_from_the_other_end():
    """Two windows that agree on a few m/s open the run (the own hood's points, before they
    are seen to stand still), then 60 at 24 m/s: the causal filter keeps its start and
    rejects the good windows until three agree; the smoother takes the pass from the far end,
    which starts on the good windows and rejects the two."""
    rng = np.random.default_rng(4)
    t = np.arange(0, 9.3, 0.15)
    z = 24.0 + rng.normal(0, 0.4, len(t))
    z[:2] = [0.9, 2.1]
    f = SpeedFilter(accel_noise=1.5)
    out = _feed(f, t, z, np.full(len(t), 0.4))
    assert out[2].rejected and out[3].rejected  # the failure it mends
    sm = f.smoothed()
    assert np.abs(sm.speeds - 24.0).max() < 1.0
