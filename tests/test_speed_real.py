"""The speedometry stage on real footage: KITTI (ground truth), GoPro (GPS5), dashcam (sanity)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dashvo.camera.model import CameraModel
from dashvo.input import open_source
from dashvo.speed import (
    SpeedConfig,
    Speedometer,
    compare_speed,
    path_length,
    reference_speed_from_poses,
    speed_summary,
)

# speed.path_length integrates the measured speeds over time; this one sums a polyline
from dashvo.trajectory.poses import path_length as trajectory_length

KITTI_HEIGHT = 1.65


@pytest.fixture(scope="module")
def kitti(data_dir):
    src = open_source(data_dir / "kitti" / "snippet_a")
    frames = list(src)
    cam = src.camera.scaled(src.out_width, src.out_height)
    poses = np.loadtxt(src.ground_truth).reshape(-1, 3, 4)
    times = np.array([f.time for f in frames])
    return frames, cam, times, poses


def travel_pitch_deg(poses: np.ndarray) -> float:
    """Mean angle (deg, positive = camera looks below it) between the camera's optical axis
    and its direction of travel: the camera's pitch relative to the road it drives on. The
    pipeline gets the same from the translation direction of its essential matrices."""
    angles = []
    for k in range(len(poses) - 1):
        d = poses[k, :, :3].T @ (poses[k + 1, :, 3] - poses[k, :, 3])
        angles.append(math.degrees(math.atan2(-d[1], d[2])))
    return float(np.mean(angles))


def run(frames, cam, cfg, **kw):
    meter = Speedometer(cam, cfg, **kw)
    causal = [meter.update(f) for f in frames]
    return meter, causal, meter.finish()


def kitti_errors(samples, times, poses):
    rt, rs = reference_speed_from_poses(times, poses)
    c = compare_speed(samples, rt, rs)
    ref_len = trajectory_length(poses[:, :, 3])
    return path_length(samples) / ref_len - 1.0, c["smoothed"]["median_relative_error"], c


# The method tests below were measured with 8 road trackers and 4 new points a frame; the
# defaults (4 and 2, set by the time budget) are checked end to end through `dashvo run` in
# tests/test_run_stages.py. With the defaults the quantile combination at known pitch reads the
# KITTI path 15 % short and the causal GoPro correlation drops to 0.34 (see docs/speedometry.md).
DENSE = {"max_trackers": 8, "samples_per_frame": 4}


def test_kitti_metric_speed_with_known_pitch(kitti):
    """The issue's criteria: path length within 10%, per-frame median relative error < 15%,
    for the causal speed the pipeline integrates and for the centred one of speed.csv."""
    frames, cam, times, poses = kitti
    pitch = travel_pitch_deg(poses)
    assert 0.5 < pitch < 2.0  # the KITTI rig looks ~1.2 deg below the road direction
    cfg = SpeedConfig(combine="quantile", **DENSE)
    meter, causal, final = run(frames, cam, cfg, camera_height=KITTI_HEIGHT,
                               camera_pitch_deg=pitch)
    ref_len = trajectory_length(poses[:, :, 3])
    assert ref_len == pytest.approx(59.86, abs=0.05)
    for samples in (causal, final):
        err, medrel, _ = kitti_errors(samples, times, poses)
        assert abs(err) < 0.10, f"path length off by {100 * err:.1f}%"
        assert medrel < 0.15, f"median relative error {100 * medrel:.1f}%"
    s = speed_summary(final, unit_free=False, settings=meter.describe())
    assert s["unit"] == "m/s" and s["horizon_source"].startswith("camera pitch")
    assert s["mean_speed"] == pytest.approx(12.0, rel=0.1)


def test_kitti_default_combination_with_known_pitch(kitti):
    """The default (median) reads a little slow on KITTI; within 20% on path and speed."""
    frames, cam, times, poses = kitti
    _, causal, _ = run(frames, cam, SpeedConfig(), camera_height=KITTI_HEIGHT,
                       camera_pitch_deg=travel_pitch_deg(poses))
    err, medrel, _ = kitti_errors(causal, times, poses)
    assert abs(err) < 0.20 and medrel < 0.20


def test_kitti_median_beats_the_papers_maximum_on_speed(kitti):
    """Per-frame speeds: the paper's maximum follows single bad points; the median does not."""
    frames, cam, times, poses = kitti
    errs = {}
    for combine in ("max", "median"):
        _, causal, _ = run(frames, cam, SpeedConfig(combine=combine), camera_height=KITTI_HEIGHT)
        errs[combine] = kitti_errors(causal, times, poses)[1]
    assert errs["median"] < errs["max"]


def test_kitti_without_pitch_horizon_from_focus_of_expansion(kitti):
    """No pitch given: the horizon moves to the road points' focus of expansion once it
    settles (~frame 20 of 51). speed.csv (finish(), recomputed with that horizon) meets the
    criteria; the causal speeds of the first frames still use the principal point."""
    frames, cam, times, poses = kitti
    meter, causal, final = run(frames, cam, SpeedConfig(), camera_height=KITTI_HEIGHT)
    assert meter.describe()["horizon_source"].startswith("focus of expansion")
    assert 105 < meter.ground.horizon_row < 118  # direction of travel: row 109.5
    err, medrel, _ = kitti_errors(final, times, poses)
    assert abs(err) < 0.10 and medrel < 0.15
    err, medrel, _ = kitti_errors(causal, times, poses)
    assert abs(err) < 0.30


def test_kitti_principal_point_horizon_is_biased(kitti):
    """Known limitation: with the horizon kept at the principal point KITTI's speeds read
    25-40% fast, because its camera looks 1.2 deg down at the road."""
    frames, cam, times, poses = kitti
    _, causal, _ = run(frames, cam, SpeedConfig(horizon="principal"), camera_height=KITTI_HEIGHT)
    err, _, _ = kitti_errors(causal, times, poses)
    assert 0.1 < err < 0.6


@pytest.fixture(scope="module")
def gopro(data_dir):
    path = data_dir / "gopro" / "max-heromode.mp4"
    src = open_source(path)
    frames = list(src)
    cam = CameraModel.from_fov(src.out_width, src.out_height)
    return path, frames, cam


def test_gopro_relative_speed_follows_gps(gopro):
    telemetry = pytest.importorskip("dashvo.telemetry.source")
    gps = pytest.importorskip("dashvo.telemetry.gps")
    path, frames, cam = gopro
    track = gps.track_from_telemetry(telemetry.read_telemetry(path), max_dop=None)
    assert track.speed2d is not None and len(track) > 100
    meter, causal, final = run(frames, cam, SpeedConfig(**DENSE))
    assert meter.unit_free
    c = compare_speed(causal, track.t, track.speed2d)
    assert c["n_compared"] > 250
    # the focus of expansion of a swaying walker moves the horizon while running: the causal
    # speed changes scale there; speed.csv is recomputed with the final horizon
    assert c["smoothed"]["correlation"] > 0.35
    cf = compare_speed(final, track.t, track.speed2d)
    assert cf["smoothed"]["correlation"] > 0.6
    s = speed_summary(causal, unit_free=True, settings=meter.describe())
    assert "unit-free" in s["unit"]
    # with the horizon kept at the principal point the causal speed follows GPS as well
    _, causal, _ = run(frames, cam, SpeedConfig(horizon="principal"))
    assert compare_speed(causal, track.t, track.speed2d)["smoothed"]["correlation"] > 0.5


@pytest.fixture(scope="module")
def dashcam(data_dir):
    src = open_source(data_dir / "dashcam" / "solidWhiteRight.mp4")
    frames = list(src)
    return frames, CameraModel.from_fov(src.out_width, src.out_height)


@pytest.fixture(scope="module")
def dashcam_default(dashcam):
    """The dashcam clip through the KCF speedometry with default settings at 1.3 m."""
    frames, cam = dashcam
    return run(frames, cam, SpeedConfig(), camera_height=1.3)


def test_dashcam_runs_and_is_steady(dashcam_default):
    """Default settings, 1.3 m: the horizon settles near the lane lines' vanishing row
    (~256) and the highway speed reads 15-20 m/s (the focal length is a 70 deg guess)."""
    meter, _, final = dashcam_default
    sm = np.array([s.smoothed for s in final])
    assert np.all(np.isfinite(sm)) and np.all(sm >= 0)
    assert abs(meter.ground.horizon_row - 256) < 10
    assert 12.0 < np.median(sm) < 35.0


@pytest.mark.xfail(strict=False, reason="OpenCV 5.1.0.95 with IPP's AVX2 code path (l9): KCF "
                   "measures 195 of the 221 frames (88 %); 90 % before (the environment of "
                   "December 15); with IPP's AVX-512 path (k0) it passes")
def test_dashcam_measures_nine_frames_in_ten(dashcam_default):
    _, causal, _ = dashcam_default
    assert sum(s.flag == "ok" for s in causal) > 0.9 * len(causal)


def test_dashcam_highway_speed_with_foe_horizon(dashcam):
    """With the horizon from the road points' focus of expansion and a 1.2-1.5 m height the
    highway speed must be in the region of 25-30 m/s (the camera's focal length is a guess)."""
    frames, cam = dashcam
    meter, _, final = run(frames, cam, SpeedConfig(horizon="foe", combine="quantile"),
                          camera_height=1.35)
    assert abs(meter.ground.horizon_row - 256) < 10  # lane lines meet near row 256
    median = float(np.median([s.smoothed for s in final[50:]]))
    assert 17.0 < median < 35.0


@pytest.mark.xfail(strict=True, reason="principal-point horizon is ~32 px below the real one on "
                   "this clip: speeds read ~7 m/s instead of ~25-30 m/s")
def test_dashcam_highway_speed_with_principal_point_horizon(dashcam):
    frames, cam = dashcam
    _, _, final = run(frames, cam, SpeedConfig(horizon="principal"), camera_height=1.35)
    assert 20.0 < float(np.median([s.smoothed for s in final])) < 35.0


def test_speed_on_its_own_thread_gives_the_same_run(kitti):
    """The pipeline measures speed on a worker thread while it tracks the same frame: the run
    must be the one a single thread gives (no shared state raced)."""
    from dashvo.config import load_config
    from dashvo.pipeline import VisualOdometry

    frames, cam, _, _ = kitti
    results = []
    for threaded in (True, False):
        cfg = load_config()
        cfg.speed.enabled, cfg.speed.threaded = True, threaded
        vo = VisualOdometry(cam, cfg, Speedometer(cam, cfg.speed, camera_height=KITTI_HEIGHT),
                            fps=10.0)
        for f in frames:
            vo.process(f)
        records = vo.finish()
        results.append(([r.speed for r in records], [s.smoothed for s in vo.speed_samples],
                        np.array([r.pose for r in records])))
    assert results[0][0] == results[1][0] and results[0][1] == results[1][1]
    assert len(results[0][1]) == len(frames) and max(results[0][1]) > 5.0
    np.testing.assert_array_equal(results[0][2], results[1][2])
