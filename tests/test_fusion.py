"""GPS fusion (dashvo.fusion): a synthetic drive with known answers, KITTI raw_0005 with the
degraded GPS of bench/fusion.py, mismatched GPS tracks, and footage without GPS."""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dashvo.fusion.files import run_gps_fusion
from dashvo.fusion.gps import (
    VO_TO_GROUND,
    FusionOptions,
    FusionStatus,
    enu_to_vo_world,
    fuse_gps,
    gps_gaps,
    gps_sigmas,
)
from dashvo.telemetry.gps import track_enu
from dashvo.telemetry.gpx import load_gps_track

BENCH = Path(__file__).resolve().parents[1] / "bench"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_fusion", BENCH / "fusion.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


bf = _bench()


def _drive(seed: int = 0, n: int = 300, hz: float = 10.0):
    """A 30 s drive at ~8 m/s with turns: true ENU (N, 3), and the VO's view of it: positions
    in the first camera's frame at 0.5x scale drifting to 0.55x, heading drifting 2 deg, with
    1 % step noise; rotations yaw-only."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / hz
    heading = 0.6 * np.sin(t / 6.0) + t / 25.0
    step = 8.0 / hz * np.column_stack([np.cos(heading), np.sin(heading)])
    en = np.vstack([[0, 0], np.cumsum(step, axis=0)[:-1]]) + [100.0, -40.0]
    truth = np.column_stack([en, 0.02 * t])
    d = np.diff(truth, axis=0)
    k = np.linspace(0, 1, n - 1)
    drift = np.radians(2.0) * k
    s = 0.5 + 0.05 * k
    c0, s0 = math.cos(-heading[0] + math.pi / 2), math.sin(-heading[0] + math.pi / 2)
    c, sn = np.cos(drift), np.sin(drift)
    dx = s * (c * d[:, 0] - sn * d[:, 1])
    dy = s * (sn * d[:, 0] + c * d[:, 1])
    dv = np.column_stack([c0 * dx - s0 * dy, s0 * dx + c0 * dy, s * d[:, 2]])
    dv *= 1 + 0.01 * rng.standard_normal((n - 1, 1))
    v = np.vstack([[0, 0, 0], np.cumsum(dv, axis=0)])
    p = v @ VO_TO_GROUND  # ground (x, z, -y) back to the camera frame
    yaw = heading - heading[0]
    R = np.array([[[math.cos(a), 0, -math.sin(a)], [0, 1, 0], [math.sin(a), 0, math.cos(a)]]
                  for a in yaw])
    return t, truth, p, R


def _gps(t, truth, seed, noise=2.5, rate=1.0, gap=(12.0, 16.0), outliers=()):
    rng = np.random.default_rng(seed)
    tg = np.arange(t[0] + 0.3, t[-1], 1 / rate)
    tg = tg[(tg < gap[0]) | (tg > gap[1])]
    g = np.column_stack([np.interp(tg, t, truth[:, i]) for i in range(3)])
    g[:, :2] += rng.normal(0, noise / math.sqrt(2), (len(tg), 2))
    for k in outliers:
        g[k, :2] += [25.0, -20.0]
    return tg, g


def _rms(a, b, mask=None):
    d = np.linalg.norm(a - b, axis=1)
    return float(np.sqrt(np.mean((d if mask is None else d[mask]) ** 2)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_synthetic_drive_fused_beats_gps_and_keeps_the_gap(seed):
    """Scale (0.5 -> 0.55) and a 2 deg heading drift are recovered; an outlier 32 m off is
    flagged and only it; the fused path is far nearer the truth than the GPS. Measured over
    seeds 0-5: fused 0.43-1.12 m RMS against the GPS's 4.9-5.4 m (the outlier's share),
    0.39-1.03 m in the dropout, scale within 4.4 %."""
    t, truth, p, R = _drive(seed)
    tg, g = _gps(t, truth, seed, outliers=(5,))
    f = fuse_gps(t, p, R, tg, g, gps_sigmas(len(tg), None, FusionOptions()), metric=False)
    assert f.status is FusionStatus.FUSED, f.reason
    assert f.positions is not None and f.scale is not None and f.gps_inlier is not None
    gps_alone = np.column_stack([np.interp(t, tg, g[:, i]) for i in range(3)])
    inside = (t > 12) & (t < 16)
    assert not f.gps_inlier[5] and f.gps_inlier.sum() == len(tg) - 1
    assert _rms(f.positions, truth) < 0.35 * _rms(gps_alone, truth)
    assert _rms(f.positions, truth) < 1.5 and _rms(f.positions, truth, inside) < 1.5
    # metres per VO unit: 1/0.5 at the start, 1/0.55 at the end
    assert f.scale[0] == pytest.approx(2.0, rel=0.06)
    assert f.scale[-1] == pytest.approx(1 / 0.55, rel=0.06)
    assert any(a < 12.5 and b > 15.5 for a, b in f.gps_gaps_s)
    pos, rot = enu_to_vo_world(f)
    assert np.allclose(pos[0], 0) and np.allclose(rot[0], np.eye(3))


def test_other_path_standing_gps_and_too_few_points_are_not_fused():
    t, truth, p, R = _drive(0)
    sig = np.full(30, 2.5)
    # another drive: the same times, a different shape
    t2, truth2, _, _ = _drive(1)
    other = np.column_stack([truth2[::-1, 1], truth2[::-1, 0], truth2[:, 2]])
    tg = np.arange(30.0)
    g = np.column_stack([np.interp(tg, t2, other[:, i]) for i in range(3)])
    f = fuse_gps(t, p, R, tg, g, sig, metric=False)
    assert f.status is FusionStatus.MISMATCH and f.positions is None
    still = np.zeros((30, 3)) + np.random.default_rng(0).normal(0, 1.0, (30, 3))
    f = fuse_gps(t, p, R, tg, still, sig, metric=False)
    assert f.status is FusionStatus.TOO_LITTLE_GPS
    f = fuse_gps(t, p, R, tg[:2], g[:2], sig[:2], metric=False)
    assert f.status is FusionStatus.TOO_LITTLE_GPS


def test_time_shifted_gps_is_detected():
    """A clean 10 Hz GPS 3 s late: the scan finds the offset and the fusion refuses."""
    t, truth, p, R = _drive(0)
    tg = np.arange(0.0, 27.0, 0.1)
    g = np.column_stack([np.interp(tg, t, truth[:, i]) for i in range(3)])
    sig = np.full(len(tg), 0.5)
    f = fuse_gps(t, p, R, tg + 3.0, g, sig, metric=False)
    assert f.status is FusionStatus.MISMATCH and "time offset" in f.reason
    assert f.offset_scan is not None and f.offset_scan.best_s == pytest.approx(-3.0, abs=0.3)
    f = fuse_gps(t, p, R, tg, g, sig, metric=False)
    assert f.fused, f.reason


def test_metric_vo_against_a_gps_of_another_scale_is_a_mismatch():
    t, truth, p, R = _drive(0)
    tg, g = _gps(t, truth, 0, noise=0.5, rate=2.0)
    sig = np.full(len(tg), 0.5)
    # the VO's unit is 0.5 m: as a "metric" run its length is half the GPS's
    f = fuse_gps(t, p, R, tg, g, sig, metric=True)
    assert f.status is FusionStatus.MISMATCH and "metric length" in f.reason
    f = fuse_gps(t, p / 0.5, R, tg, g, sig, metric=True)
    assert f.fused, f.reason


def test_gps_gaps_and_sigmas():
    assert gps_gaps(np.array([1.0, 2.0, 3.0, 8.0, 9.0]), 0.0, 9.5) == [(3.0, 8.0)]
    assert gps_gaps(np.array([]), 0.0, 5.0) == [(0.0, 5.0)]
    o = FusionOptions()
    s = gps_sigmas(3, np.array([0.5, 2.0, np.nan]), o)
    assert s.tolist() == [o.dop_sigma_m, 2 * o.dop_sigma_m, o.gps_sigma_m]


# ---- real data: KITTI raw_0005 (OXTS ground truth) with the bench's degraded GPS
@pytest.fixture(scope="module")
def raw_0005(data_dir):
    drive = data_dir / "kitti/raw_0005"
    return drive, bf.camera_enu(drive), bf.run_vo(drive, bf.CAMERA_HEIGHT)


def test_raw_0005_fused_beats_gps_alone_and_vo_alone(raw_0005):
    """bench/fusion.py's figures, seeds 0-5 (2.5 m RMS, 1 Hz, a 4 s dropout), with the scale
    prior of a known camera and height (what `dashvo run --fuse gps` takes for KITTI).
    Measured (se3 ATE, m; 18 December): GPS alone 1.30-3.24, VO alone 0.47, fused 0.37-0.46
    (0.35-0.45 with the prior of a guessed camera, which fits seeds 6 and 8 at 0.81 and
    0.97 m: 0.56 and 0.60 m now); in the dropout GPS 0.50-1.86, VO 0.37-0.39, fused
    0.34-0.37.
    Bounds: each seed below both overall (the closest: 0.45 against 0.47 m) and below the
    GPS in the dropout; the mean below 0.7 of the GPS's and below 0.45 m, overall and in the
    dropout. Through a dropout the fused track is the VO's motion, so there it is as good as
    the VO alone, not better: with the VO alone at 0.68 m (before the corridor followed the
    path) this test asked each seed below it there too, and the mean below 0.7 of it
    overall; the VO alone now reads 0.37-0.39 m in the dropout and 0.47 m overall."""
    drive, truth, (t, p, R, speed, unit) = raw_0005
    assert unit == "m"
    rows = []
    for seed in range(6):
        tg, g, gap = bf.degraded_gps(t, truth, seed, 2.5, 1.0, 4.0, 0)
        inside = (t > gap[0]) & (t < gap[1])
        gps_alone = np.column_stack([np.interp(t, tg, g[:, c]) for c in range(3)])
        opts = FusionOptions().for_scale(True)
        f = fuse_gps(t, p, R, tg, g, gps_sigmas(len(tg), None, opts), metric=True,
                     speed=speed, options=opts)
        assert f.fused, (seed, f.reason)
        rows.append([bf.ate(gps_alone, truth), bf.ate(p, truth), bf.ate(f.positions, truth),
                     bf.ate(gps_alone, truth, inside), bf.ate(p, truth, inside),
                     bf.ate(f.positions, truth, inside),
                     bf.ate(gps_alone, truth, align=False),
                     bf.ate(f.positions, truth, align=False)])
    a = np.array(rows)
    assert np.all(a[:, 2] < a[:, 0]) and np.all(a[:, 5] < a[:, 3])
    assert np.all(a[:, 2] < a[:, 1])
    m = a.mean(axis=0)
    assert m[2] < 0.7 * m[0] and m[2] < 0.45
    assert m[5] < 0.45 and m[5] < 0.7 * m[3]
    assert m[7] < m[6]  # on the map too (no alignment): measured 1.6 against 3.3 m


def test_raw_0005_mismatched_gps_is_detected(raw_0005, data_dir):
    """The drive's own OXTS track fuses (0.12 m from it); 2 s late or another recording's
    GPS (a GoPro HERO11 track put on the drive's clock) is reported, not fused."""
    drive, truth, (t, p, R, speed, unit) = raw_0005
    gpx = drive / "track.gpx"
    ok = run_gps_fusion(gpx, t, p, R, metric=True, speed=speed)
    assert ok.summary["status"] == "fused" and ok.summary["gps_residual_m"]["rms"] < 0.3
    late = run_gps_fusion(gpx, t, p, R, metric=True, speed=speed, time_offset=2.0)
    assert late.summary["status"] == "mismatch" and "time offset" in late.summary["reason"]
    assert late.summary["time_offset_check"]["best_offset_s"] == pytest.approx(-2.0, abs=0.6)
    assert late.warnings and not late.files
    other = run_gps_fusion(data_dir / "gpmf_streams/hero11.gpx", t, p, R, metric=True)
    assert other.summary["status"] == "mismatch"


def test_raw_0005_fused_files(raw_0005, tmp_path):
    drive, truth, (t, p, R, speed, unit) = raw_0005
    run = run_gps_fusion(drive / "track.gpx", t, p, R, metric=True, speed=speed,
                         out_dir=tmp_path)
    assert sorted(x.name for x in tmp_path.iterdir()) == sorted(
        ["trajectory_fused.tum", "trajectory_fused.kitti", "trajectory_fused_geo.gpx",
         "trajectory_fused_geo.geojson", "speed_fused.csv"])
    tum = np.loadtxt(tmp_path / "trajectory_fused.tum")
    assert tum.shape == (len(t), 8) and np.allclose(tum[0, 1:], [0, 0, 0, 0, 0, 0, 1])
    gt = np.loadtxt(drive / "poses.txt").reshape(-1, 3, 4)[:, :, 3]
    assert bf.ate(tum[:, 1:4], gt) < 0.3  # measured 0.16 m (the VO alone: 1.11 m)
    geo = load_gps_track(tmp_path / "trajectory_fused_geo.gpx")
    assert len(geo) == len(t)
    sp = np.loadtxt(tmp_path / "speed_fused.csv", delimiter=",", skiprows=1)
    ox = np.loadtxt(drive / "speed.csv", delimiter=",", skiprows=1)
    ref = np.interp(sp[:, 0], ox[:, 0], ox[:, 1])
    assert np.nanmedian(np.abs(sp[:, 1] - ref) / ref) < 0.1
    json.dumps(run.summary, allow_nan=False)
    enu = track_enu(load_gps_track(drive / "track.gpx"))
    assert run.summary["path_length_m"] == pytest.approx(
        float(np.linalg.norm(np.diff(enu[:, :2], axis=0), axis=1).sum()), rel=0.05)


def test_the_scale_prior_follows_what_the_run_knows(data_dir):
    """A calibrated camera with a height in metres is trusted more (5 %) than a field-of-view
    guess (15 %) unless the configuration says the height is a guess
    (`gps_fusion.scale_prior`), and the summary says which prior the fusion took."""
    import dashvo
    from dashvo.config import Config, ScalePrior

    drive = data_dir / "kitti/raw_0005"
    guessed = Config()
    guessed.gps_fusion.scale_prior = ScalePrior.GUESSED
    for extra, sigma in (({}, 0.05), ({"fov": 90.0}, 0.15), ({"config": guessed}, 0.15)):
        r = dashvo.run(drive, options=dashvo.RunOptions(
            camera_height=1.65, gps=str(drive / "track.gpx"), fuse="gps", **extra))
        assert r.fusion is not None and r.fusion["status"] == "fused"
        assert r.fusion["scale_prior_sigma"] == sigma
    assert FusionOptions().for_scale(False) == FusionOptions()
    assert FusionOptions(known_scale_sigma=0.02).for_scale(True).metric_scale_sigma == 0.02


def test_footage_without_gps_gives_a_warning_and_the_vo(data_dir, tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "dashvo.cli.main", "run",
                        str(data_dir / "dashcam/solidWhiteRight.mp4"), "--max-frames", "30",
                        "--fuse", "gps", "--out", str(out), "-q"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "GPS fusion skipped" in r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fusion"]["status"] == "no-gps"
    assert (out / "trajectory.tum").is_file() and not (out / "trajectory_fused.tum").exists()


def test_a_stretch_where_the_vo_lost_track_is_carried_by_the_gps():
    """The VO holds its pose for 5 s (tracking lost) and resumes behind. Flagged as lost,
    the fused path follows the GPS there (measured 0.61 m RMS, GPS 1 Hz at 1 m) and the
    stretch after it is placed on its own GPS points; unflagged, the VO's shape does not
    match the GPS and the run is not fused."""
    t, truth, p, R = _drive(0)
    held = (t >= 10) & (t < 15)
    k0 = int(np.argmax(held))
    p = p.copy()
    jump = p[int(np.argmax(t >= 15))] - p[k0]
    p[held] = p[k0]
    p[~held & (t >= 15)] -= jump  # the VO resumes from the held pose
    tg, g = _gps(t, truth, 0, noise=1.0, gap=(40.0, 41.0))
    sig = np.full(len(tg), 1.0)
    f = fuse_gps(t, p, R, tg, g, sig, metric=False, lost=held)
    assert f.fused and f.positions is not None, f.reason
    assert _rms(f.positions[:, :2], truth[:, :2], held) < 1.0
    assert _rms(f.positions[:, :2], truth[:, :2]) < 1.0  # measured 0.53 m
    blind = fuse_gps(t, p, R, tg, g, sig, metric=False)
    assert blind.status is FusionStatus.MISMATCH
