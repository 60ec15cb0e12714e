"""VO-vs-GPS verification and the gyro heading check (dashvo.evaluation.gps, .imu), with
the IMU read in camera axes (dashvo.telemetry.imu), on synthetic and real data."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dashvo.errors import InputError
from dashvo.evaluation.association import interpolate_at, interpolation_mask
from dashvo.evaluation.gps import verification_summary, verify_trajectory
from dashvo.evaluation.imu import fit_axis_mapping, gyro_heading_check, relative_rotvecs
from dashvo.telemetry.gps import GpsTrack, enu_to_geodetic, track_enu
from dashvo.telemetry.imu import (
    GOPRO_TO_CAMERA,
    axis_matrix,
    gyro_axis_order,
    gyro_to_camera,
    imu_orientation,
    integrate_gyro,
)
from dashvo.trajectory.poses import (
    interpolate_rotations,
    path_length,
    rotation_angle_deg,
    rotvec_to_rot,
)


def rot2(deg):
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def vo_from_en(en: np.ndarray, deg: float, scale: float, noise: float = 0.0, seed: int = 0):
    """Camera-frame world positions whose ground plane (x, z) is `en` rotated and scaled."""
    rng = np.random.default_rng(seed)
    xz = scale * en @ rot2(deg).T + rng.normal(0, noise * scale, en.shape)
    y = rng.normal(0, noise * scale, len(en))
    return np.column_stack([xz[:, 0], y, xz[:, 1]])


def synthetic_gps(n=200, dt=0.1):
    t = np.arange(n) * dt
    en = np.column_stack([20 * np.sin(t / 5), 3 * t])  # a gentle curve northwards, metres
    lat, lon, alt = enu_to_geodetic(np.column_stack([en, np.zeros(n)]), 48.0, 9.0, 300.0)
    speed = np.linalg.norm(np.gradient(en, dt, axis=0), axis=1)
    return GpsTrack(t, lat, lon, alt, speed), en


def test_association_masks_span_and_gaps():
    g = np.array([0.0, 1, 2, 3, 4, 5, 8, 9, 10])
    t = np.array([-0.5, 0.5, 4.5, 6.0, 7.9, 8.5, 10.0, 10.5])
    np.testing.assert_array_equal(interpolation_mask(t, g, max_gap_s=2.0),
                                  [False, True, True, False, False, True, True, False])
    vals = np.column_stack([g * 2, g * 3])
    np.testing.assert_allclose(interpolate_at(g, vals, np.array([0.5, 8.5])),
                               [[1.0, 1.5], [17.0, 25.5]])


def test_similarity_2d_exact_recovery():
    gps, en = synthetic_gps()
    t = np.arange(0.05, 19.9, 1 / 30)
    en_t = interpolate_at(gps.t, track_enu(gps)[:, :2], t)
    pos = vo_from_en(en_t, deg=-37.0, scale=0.2)
    res = verify_trajectory(t, pos, gps)
    assert res["n_associated"] == len(t)
    assert res["scale"] == pytest.approx(5.0, rel=1e-6)
    assert res["rotation_deg"] == pytest.approx(37.0, abs=1e-4)
    assert res["rms_m"] < 1e-3 and res["max_m"] < 1e-3
    assert res["path_length_ratio"] == pytest.approx(1.0, abs=1e-4)
    np.testing.assert_allclose(res["aligned_path"], en_t, atol=1e-3)
    s = verification_summary(res)
    json.dumps(s)
    assert set(s) >= {"rms_m", "max_m", "scale", "path_length_ratio", "n_associated"}


def test_3d_alignment_and_speed_correlation():
    gps, en = synthetic_gps()
    t = np.arange(0.05, 19.9, 1 / 30)
    en_t = interpolate_at(gps.t, track_enu(gps)[:, :2], t)
    pos = vo_from_en(en_t, deg=10.0, scale=2.0)
    speed_t = np.interp(t, gps.t, gps.speed2d)
    res = verify_trajectory(t, pos, gps, visual_speed=0.25 * speed_t, align="3d")
    assert res["rms_m"] < 0.02 and res["scale"] == pytest.approx(0.5, rel=1e-3)
    assert res["speed_corr"] == pytest.approx(1.0, abs=1e-9)
    assert res["speed_factor"] == pytest.approx(4.0, rel=1e-9)
    assert res["speed_lag_s"] == pytest.approx(0.0, abs=1e-9)  # the GPS's speed, not late
    assert res["speed_corr_at_lag"] == pytest.approx(1.0, abs=1e-9)


def test_no_time_overlap_is_a_clear_error():
    gps, _ = synthetic_gps()
    t = np.arange(100.0, 110.0, 0.1)
    with pytest.raises(InputError, match="hardly overlap"):
        verify_trajectory(t, np.zeros((len(t), 3)), gps)


def test_verify_on_max_heromode_gps(data_dir, tmp_path):
    """A VO path made from the clip's own GPS (rotated 120 deg, scaled 1/7, noised 5 cm) is
    aligned back: scale found to 2 %, RMS near the noise."""
    from dashvo.evaluation.gps_files import write_gps_outputs
    from dashvo.telemetry.gpx import load_gps_track

    gps = load_gps_track(data_dir / "gopro" / "max-heromode.mp4")
    t = np.arange(0.0, 10.5, 1 / 29.97)
    en_t = interpolate_at(gps.t, track_enu(gps)[:, :2], np.clip(t, gps.t[0], gps.t[-1]))
    pos = vo_from_en(en_t, deg=120.0, scale=1 / 7, noise=0.05, seed=3)
    res = verify_trajectory(t, pos, gps)
    assert res["n_associated"] == int(((t >= gps.t[0]) & (t <= gps.t[-1])).sum()) > 300
    assert res["scale"] == pytest.approx(7.0, rel=0.02)
    assert res["rms_m"] < 0.1 and res["max_m"] < 0.3
    assert res["rotation_deg"] == pytest.approx(-120.0, abs=2.0)
    # the GPS interpolated at the VO times lies on the track: never longer than the track
    full = path_length(track_enu(gps)[:, :2])
    assert res["gps_path_length_m"] <= full + 1e-9
    assert res["gps_path_length_m"] == pytest.approx(13.6, abs=0.5)  # regression snapshot
    files = write_gps_outputs(tmp_path, res, gps)
    assert (tmp_path / "gps_overlay.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    geo = json.loads((tmp_path / "trajectory_geo.geojson").read_text())
    coords = np.array(geo["features"][0]["geometry"]["coordinates"])
    assert len(coords) == len(t)
    # the aligned path converted back to lat/lon lies on the GPS track (within 0.3 m)
    assert np.abs(coords[res["associated"], 1] - np.interp(t[res["associated"]], gps.t,
                                                           gps.lat)).max() < 0.3 / 111e3
    gpxpy = pytest.importorskip("gpxpy")
    g = gpxpy.parse(open(files["trajectory_geo_gpx"]).read())
    assert sum(len(s.points) for tr in g.tracks for s in tr.segments) == len(t)


# ---- gyro ----
def test_axis_matrix_and_order():
    M = axis_matrix("ZXY")
    np.testing.assert_array_equal(M @ np.array([3.0, 1.0, 2.0]), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(axis_matrix("XzY") @ np.array([1.0, 3.0, 2.0]),
                                  [1.0, 2.0, -3.0])

    class S:
        orin = None
        name = "Gyroscope (z,x,y)"

    assert gyro_axis_order(S()) == "ZXY"
    assert np.linalg.det(GOPRO_TO_CAMERA) == pytest.approx(1.0)
    # GoPro Z (up) is camera -y (down)
    np.testing.assert_array_equal(gyro_to_camera(np.array([[1.0, 0, 0]]), "ZXY"), [[0, -1, 0]])


def _yaw(deg):
    return rotvec_to_rot(np.array([0.0, math.radians(deg), 0.0]))


def test_integrate_gyro_constant_rates():
    t = np.arange(0, 5.0001, 0.005)
    w = np.tile([0.0, math.radians(10), 0.0], (len(t), 1))
    R = integrate_gyro(t, w, np.array([0.0, 1.0, 2.5, 5.0]))
    assert [rotation_angle_deg(r) for r in R] == pytest.approx([0, 10, 25, 50], abs=1e-6)
    w2 = np.tile([0.1, -0.2, 0.3], (len(t), 1))  # fixed axis: exact at any step
    R = integrate_gyro(t, w2, np.array([0.0, 4.0]))
    np.testing.assert_allclose(R[1], rotvec_to_rot(4.0 * w2[0]), atol=1e-9)


def test_heading_check_synthetic():
    t_imu = np.arange(0, 10.0001, 0.005)
    rate = np.where(t_imu < 5, math.radians(6), math.radians(-2))  # turn right, then left
    w = np.column_stack([np.zeros_like(rate), rate, np.zeros_like(rate)])
    tv = np.arange(0.0, 10.0, 1 / 30)
    true = np.where(tv < 5, 6 * tv, 30 - 2 * (tv - 5))
    res = gyro_heading_check(tv, np.array([_yaw(a) for a in true]), (t_imu, w))
    assert abs(res["heading_error_final_deg"]) < 0.05 and res["heading_error_max_deg"] < 0.05
    assert res["imu_heading_change_deg"] == pytest.approx(true[-1], abs=0.05)
    res = gyro_heading_check(tv, np.array([_yaw(0.9 * a) for a in true]), (t_imu, w))
    assert res["heading_error_final_deg"] == pytest.approx(-0.1 * true[-1], abs=0.05)
    assert res["rotation_ratio"] == pytest.approx(0.9, abs=0.01)


def test_gyro_axis_mapping_on_max_heromode(data_dir):
    """Our gyro mapping agrees with the camera's own fusion (CORI) on max-heromode.mp4:
    integrating GYRO in camera axes gives the same total rotation (sum of frame-to-frame
    angles, 134 deg) and the same net rotation as CORI read in camera axes."""
    from dashvo.telemetry.source import read_telemetry

    tel = read_telemetry(data_dir / "gopro" / "max-heromode.mp4")
    g = tel.streams["GYRO"]
    assert gyro_axis_order(g) == "ZXY" and g.units == ["rad/s"]
    _, tc, Rc = imu_orientation(tel, "camera")
    w = gyro_to_camera(g.values, gyro_axis_order(g))
    Rg = integrate_gyro(g.times, w, tc)
    Rg = np.einsum("ji,kjl->kil", Rg[0], Rg)
    def total(R):
        return sum(rotation_angle_deg(a.T @ b) for a, b in zip(R[:-1], R[1:]))
    assert total(Rg) == pytest.approx(total(Rc), rel=0.05)
    assert total(Rc) > 100  # a hand-held walk: plenty of body rotation
    assert rotation_angle_deg(Rg[-1].T @ Rc[-1]) < 3.0
    step = [rotation_angle_deg((a.T @ b).T @ (c.T @ d))
            for a, b, c, d in zip(Rg[:-4:4], Rg[4::4], Rc[:-4:4], Rc[4::4])]
    assert np.mean(step) < 0.5
    # gravity: camera y (down) gets +g specific force upwards -> ACCL in camera axes ~ -g y
    a = gyro_to_camera(tel.streams["ACCL"].values, tel.streams["ACCL"].orin).mean(axis=0)
    assert a[1] < -9.0
    # the stabilised image turns much less than the body
    _, ti, Ri = imu_orientation(tel, "image")
    assert total(Ri) < 0.5 * total(Rc)
    res = gyro_heading_check(tc, Rc, g)
    assert abs(res["heading_error_final_deg"]) < 3.0


def test_run_gps_check_one_call(data_dir, tmp_path):
    """The helper `dashvo run` calls: GPS from the video, IMU heading from CORI x IORI."""
    from dashvo.evaluation.telemetry_check import run_gps_check
    from dashvo.telemetry.gpx import load_gps_track
    from dashvo.telemetry.source import read_telemetry

    video = data_dir / "gopro" / "max-heromode.mp4"
    gps = load_gps_track(video)
    t = np.arange(0.0, 10.4, 1 / 29.97)
    en_t = interpolate_at(gps.t, track_enu(gps)[:, :2], np.clip(t, gps.t[0], gps.t[-1]))
    pos = vo_from_en(en_t, deg=30.0, scale=0.5, noise=0.02, seed=5)
    _, ti, Ri = imu_orientation(read_telemetry(video), "image")
    R = interpolate_rotations(ti, Ri, t)
    out = run_gps_check(video, t, pos, rotations=R, out_dir=tmp_path)
    json.dumps(out)
    assert out["gps"]["scale"] == pytest.approx(2.0, rel=0.02) and out["gps"]["rms_m"] < 0.1
    assert out["gps"]["points"] == 191 and out["warnings"] == []
    assert out["rotation"]["reference"].startswith("CORI x IORI")
    assert abs(out["rotation"]["heading_error_final_deg"]) < 0.1
    assert set(out["outputs"]) == {"gps_overlay", "trajectory_geo_gpx", "trajectory_geo_geojson"}


def test_axis_mapping_is_found_from_rotation_vectors():
    """The signed axis permutation between body and camera rotations of the same intervals."""
    rng = np.random.default_rng(7)
    P_true = GOPRO_TO_CAMERA @ axis_matrix("ZXY")
    body = np.cumsum(rng.normal(0, 0.05, (40, 3)), axis=0)
    R_body = np.array([rotvec_to_rot(v) for v in body])
    R_cam = np.einsum("ij,kjl,ml->kim", P_true, R_body, P_true)  # P R P^T
    rv_b, rv_c = relative_rotvecs(R_body), relative_rotvecs(R_cam)
    P, residual_deg = fit_axis_mapping(rv_c, rv_b)
    np.testing.assert_array_equal(P, P_true)
    assert residual_deg < 1e-6
