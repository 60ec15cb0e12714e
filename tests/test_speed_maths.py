"""Visual speedometry maths: flat-ground model, combination, smoothing, region, references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dashvo.errors import ConfigError
from dashvo.speed.combine import (
    CausalMovingAverage,
    centred_moving_average,
    combine_speeds,
    fill_carried,
    fit_rate_and_shift,
)
from dashvo.speed.config import SpeedConfig
from dashvo.speed.ground import GroundModel, pitch_from_horizon
from dashvo.speed.horizon import focus_of_expansion, horizon_cost
from dashvo.speed.reference import compare_speed, path_length, reference_speed_from_poses
from dashvo.speed.region import (
    clip_mask,
    mask_coords,
    polygon_mask,
    sample_points,
    texture_score,
    trapezoid_corners,
)
from dashvo.speed.speedometer import SpeedSample


def test_flat_ground_distance_matches_method_formula():
    g = GroundModel(f=500.0, cy=200.0, height=1.5)
    v = np.array([210.0, 250.0, 300.0])
    np.testing.assert_allclose(g.distance(v), 500 * 1.5 / (v - 200))
    np.testing.assert_allclose(g.row(g.distance(v)), v)
    assert np.isnan(g.distance(199.0)) and np.isnan(g.distance(200.0))
    assert g.horizon_row == 200.0


@pytest.mark.parametrize("pitch_deg", [0.0, 8.0])
def test_single_rows_and_arrays_give_the_same_distances(pitch_deg):
    """The speedometer calls the model with one float per road point (a scalar fast path)."""
    g = GroundModel(f=600.0, cy=240.0, height=1.4, pitch=math.radians(pitch_deg))
    rows = np.array([100.0, 150.0, 200.0, 240.0, 250.0, 300.0, 470.0])
    single = np.array([g.distance(float(v)) for v in rows])
    assert all(isinstance(z, float) for z in single)
    np.testing.assert_allclose(single, g.distance(rows), rtol=1e-12, equal_nan=True)
    z = np.array([2.0, 7.5, 30.0])
    np.testing.assert_allclose([g.row(float(d)) for d in z], g.row(z), rtol=1e-12)


def test_kcf_patches_have_fast_fft_windows():
    """The rule: the patch in [lo, hi] nearest to the one asked for (the smaller on a tie)
    whose window of two patches has no prime factor above 5; the size asked for when there
    is none. Checked against the primes themselves, not against OpenCV's table."""
    from dashvo.speed.road_tracker import fast_kcf_patch

    def smooth(n: int) -> bool:  # no prime factor above 5
        for p in (2, 3, 5):
            while n % p == 0:
                n //= p
        return n == 1

    for lo, hi in ((24, 32), (8, 64), (40, 41)):
        fast = [p for p in range(lo, hi + 1) if smooth(2 * p)]
        for want in range(lo - 3, hi + 4):
            got = fast_kcf_patch(want, lo, hi)
            assert got in fast, (want, lo, hi, got)
            assert all((abs(got - want), got) <= (abs(p - want), p) for p in fast)
    assert not smooth(2 * 29) and fast_kcf_patch(29, 29, 29) == 29  # none allowed: as asked


def test_speed_formula_from_two_rows():
    g = GroundModel(f=700.0, cy=180.0, height=1.65)
    # a point 20 m ahead, 12 m/s, 0.1 s later it is 18.8 m ahead
    v1, v2 = g.row(20.0), g.row(18.8)
    s = g.speed(v1, v2, 0.1)
    assert s == pytest.approx(12.0)
    # METHOD.md: s = f h (1/(v1 - cy) - 1/(v2 - cy)) / dt
    assert s == pytest.approx(700 * 1.65 * (1 / (v1 - 180) - 1 / (v2 - 180)) / 0.1)


def test_pitch_aware_model():
    f, cy, h = 600.0, 240.0, 1.4
    th = math.radians(8.0)
    g = GroundModel(f, cy, h, th)
    # the ray through row v meets the ground at Z = h / tan(theta + atan((v - cy) / f))
    v = 300.0
    assert float(g.distance(v)) == pytest.approx(h / math.tan(th + math.atan((v - cy) / f)))
    np.testing.assert_allclose(g.row(g.distance([250.0, 300.0, 400.0])), [250, 300, 400])
    assert g.horizon_row == pytest.approx(cy - f * math.tan(th))
    assert pitch_from_horizon(g.horizon_row, f, cy) == pytest.approx(th)
    assert np.isnan(g.distance(g.horizon_row - 1))
    # a small pitch changes the level model smoothly
    g0, g1 = GroundModel(f, cy, h), GroundModel(f, cy, h, 1e-6)
    assert float(g1.distance(300.0)) == pytest.approx(float(g0.distance(300.0)), rel=1e-4)


def test_combine_methods():
    s = np.array([10.0, 11.0, 12.0, 13.0, 50.0, np.nan])
    assert combine_speeds(s, "max") == 50.0
    assert combine_speeds(s, "median") == 12.0
    assert combine_speeds(s, "trimmed", trim=0.2) == pytest.approx(12.0)
    assert combine_speeds(s, "quantile", quantile=0.75) == pytest.approx(13.0)
    assert math.isnan(combine_speeds(np.array([np.nan]), "median"))
    assert math.isnan(combine_speeds(np.array([]), "max"))
    with pytest.raises(ValueError):
        combine_speeds(s, "mode")


def test_fit_removes_common_row_shift():
    vh, k, b = 100.0, 2e-4, 1.5
    v0 = np.array([130.0, 150.0, 170.0, 190.0, 210.0, 230.0])
    # exact rows for rate k, then every row shifted by b (camera pitching)
    v1 = vh + 1 / (1 / (v0 - vh) - k) + b
    k_fit, b_fit = fit_rate_and_shift(v0, v1, vh)
    assert k_fit == pytest.approx(k, rel=0.05)
    assert b_fit == pytest.approx(b, abs=0.1)
    assert all(math.isnan(x) for x in fit_rate_and_shift(v0[:2], v1[:2], vh))


def test_moving_averages():
    t = np.arange(10) * 0.1
    x = np.arange(10, dtype=float)
    valid = np.ones(10, bool)
    c = centred_moving_average(t, x, valid, 0.2)  # +-0.1 s: three samples
    np.testing.assert_allclose(c[1:-1], x[1:-1])
    assert c[0] == pytest.approx(0.5)
    valid[4] = False
    c = centred_moving_average(t, x, valid, 0.2)
    assert c[4] == pytest.approx(4.0)  # mean of 3 and 5
    ma = CausalMovingAverage(0.2)
    out = [ma.push(ti, xi) for ti, xi in zip(t, x, strict=True)]
    assert out[0] == 0.0 and out[1] == 0.5 and out[5] == pytest.approx(4.0)
    assert ma.push(1.0, None) == pytest.approx(8.5)  # 0.8, 0.9 still in the window
    assert math.isnan(CausalMovingAverage(0.1).push(0.0, None))


def test_fill_carried():
    np.testing.assert_allclose(fill_carried(np.array([np.nan, 2.0, np.nan, 4.0, np.nan])),
                               [2, 2, 2, 4, 4])
    np.testing.assert_allclose(fill_carried(np.array([np.nan, np.nan])), [0, 0])


def test_trapezoid_region_below_horizon():
    corners = trapezoid_corners(800, 400, 200.0, 400.0, 0.25, 0.9, 0.2, 0.8)
    assert corners[0, 1] == pytest.approx(200 + 0.25 * 199)
    assert corners[2, 1] == pytest.approx(0.9 * 399)
    mask = clip_mask(polygon_mask(800, 400, corners), 200.0, 20)
    assert not mask[:250].any() and mask[300, 400] and not mask[300, 50]
    pts = sample_points(mask_coords(mask), 50, np.random.default_rng(1))
    assert pts.shape == (50, 2)
    assert all(mask[int(y), int(x)] for x, y in pts)
    with pytest.raises(ConfigError):
        trapezoid_corners(800, 400, 390.0, 400.0, 0.5, 0.9, 0.2, 0.8)


def test_texture_score_rejects_flat_and_lines():
    rng = np.random.default_rng(0)
    flat = np.full((64, 64), 100, np.uint8)
    line = flat.copy()
    line[:, 30:34] = 250
    noise = rng.integers(0, 255, (64, 64)).astype(np.uint8)
    assert texture_score(flat, 32, 32, 12) == 0.0
    assert texture_score(line, 32, 32, 12) < 1.0
    assert texture_score(noise, 32, 32, 12) > 100.0


def test_focus_of_expansion_and_horizon_cost():
    rng = np.random.default_rng(0)
    foe = np.array([400.0, 180.0])
    p0 = np.stack([rng.uniform(100, 700, 60), rng.uniform(220, 400, 60)], axis=1)
    p1 = foe + (p0 - foe) * 1.08
    est, used = focus_of_expansion(p0, p1)
    np.testing.assert_allclose(est, foe, atol=1e-6)
    assert used >= 8
    # rows of points all moving at one ground rate: the cost is least at the true horizon
    g = GroundModel(500.0, 180.0, 1.0)
    z0 = rng.uniform(5, 30, 80)
    v0, v1 = g.row(z0), g.row(z0 - 0.4)
    grid = np.arange(160.0, 200.5, 1.0)
    cost = horizon_cost(grid, np.arange(80) // 8, v0, v1, np.full(80, 0.1))
    assert grid[np.argmin(cost)] == pytest.approx(180.0, abs=1.0)


def test_reference_speed_from_poses():
    t = np.arange(5) * 0.1
    poses = np.tile(np.eye(4), (5, 1, 1))
    poses[:, 2, 3] = np.array([0, 1, 2, 4, 6.0])
    rt, rs = reference_speed_from_poses(t, poses)
    np.testing.assert_allclose(rs, [10, 10, 10, 20, 20])
    np.testing.assert_allclose(rt, t)
    rt, rs = reference_speed_from_poses(t, poses[:, :3, :])
    np.testing.assert_allclose(rs, [10, 10, 10, 20, 20])
    with pytest.raises(ValueError):
        reference_speed_from_poses(t[:3], poses)


def test_compare_speed_and_path_length():
    t = np.arange(20) * 0.1
    ref = 10 + np.sin(t)
    samples = [SpeedSample(float(ti), 2 * r, 2 * r, 3, "ok") for ti, r in zip(t, ref, strict=True)]
    c = compare_speed(samples, t, ref)
    assert c["smoothed"]["correlation"] == pytest.approx(1.0)
    assert c["smoothed"]["median_relative_error"] == pytest.approx(1.0)
    assert c["smoothed"]["fitted_scale"] == pytest.approx(0.5)
    assert c["smoothed"]["median_relative_error_after_scale"] == pytest.approx(0.0, abs=1e-9)
    assert c["path_length_error"] == pytest.approx(1.0)
    assert path_length(samples) == pytest.approx(float(np.sum(2 * ref[1:] * 0.1)))


def test_config_validation():
    SpeedConfig().validate()
    for bad in (dict(combine="mean"), dict(horizon="sky"), dict(region="mask"),
                dict(height_preset="bus"), dict(patch_min=4), dict(trim=0.6),
                dict(camera_height=-1.0), dict(quantile=1.5)):
        with pytest.raises(ConfigError):
            SpeedConfig(**bad).validate()


def test_speed_config_round_trips_through_toml(tmp_path):
    from dashvo.config import Config, config_to_toml, load_config

    path = tmp_path / "c.toml"
    path.write_text(config_to_toml(Config()))
    assert load_config(path).speed == SpeedConfig()
    path.write_text('[speed]\ncombine = "quantile"\ncamera_height = 1.5\nhorizon = "foe"\n')
    cfg = load_config(path).speed
    assert (cfg.combine, cfg.camera_height, cfg.horizon) == ("quantile", 1.5, "foe")


def test_grid_index_reads_masks_and_coarser_grids_at_points():
    """Pixel (7.9, 3.2) lies in row 3, column 7 of a mask and in the 4 px cell (0, 1); points
    off the grid (negative, beyond its edge) are clamped to its border."""
    from dashvo.speed.region import grid_index

    xy = np.array([[7.9, 3.2], [-0.5, -3.0], [50.0, 9.99]])
    rows, cols = grid_index(xy, (10, 12))
    assert rows.tolist() == [3, 0, 9] and cols.tolist() == [7, 0, 11]
    rows, cols = grid_index(xy, (3, 3), cell=4)
    assert rows.tolist() == [0, 0, 2] and cols.tolist() == [1, 0, 2]
