"""dashvo synth: reproducible, geometrically consistent, readable as a sequence, fast enough."""

from __future__ import annotations

import hashlib
import json
import time

import cv2
import numpy as np
import pytest

from dashvo.camera.io import read_camera
from dashvo.cli.main import main
from dashvo.input.sources import open_source
from dashvo.synth.generate import synthesize
from dashvo.synth.path import make_drive
from dashvo.synth.scene import ROAD_WIDTH
from dashvo.trajectory.readers import read_kitti, read_tum

SMALL = dict(duration=3.0, fps=10.0, width=320, height=180, workers=1)


def _digest(folder) -> str:
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.name != "metadata.json":  # metadata holds timings
            h.update(p.name.encode())
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def drive_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "seq"
    synthesize(out, seed=7, duration=4.0, fps=10.0, width=640, height=360, workers=2)
    return out


def test_same_seed_same_files(tmp_path):
    synthesize(tmp_path / "a", seed=3, **SMALL)
    synthesize(tmp_path / "b", seed=3, **SMALL)
    synthesize(tmp_path / "c", seed=4, **SMALL)
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    assert _digest(tmp_path / "a") != _digest(tmp_path / "c")


def test_files_agree(drive_dir):
    meta = json.loads((drive_dir / "metadata.json").read_text())
    n = meta["frames"]
    assert n == 40 and meta["camera_height_m"] == 1.5
    kitti = read_kitti(drive_dir / "poses.txt")
    tum = read_tum(drive_dir / "groundtruth.tum")
    times = np.loadtxt(drive_dir / "times.txt")
    assert len(kitti) == len(tum) == len(times) == n
    np.testing.assert_allclose(tum.times, times, atol=1e-6)
    np.testing.assert_allclose(tum.positions, kitti.positions, atol=1e-6)
    np.testing.assert_allclose(kitti.poses[0], np.eye(4), atol=1e-9)
    np.testing.assert_allclose(np.diff(times), 0.1, atol=1e-6)
    # level camera at constant height: y stays 0, speeds are plausible for a car
    assert np.abs(kitti.positions[:, 1]).max() < 1e-9
    step = np.linalg.norm(np.diff(kitti.positions, axis=0), axis=1) / 0.1
    assert 3 < step.min() and step.max() < 20
    src = open_source(drive_dir)
    assert src.kind == "kitti" and src.frame_count == n
    assert (src.width, src.height) == (640, 360)
    cam = read_camera(drive_dir / "camera.yaml")
    np.testing.assert_allclose(cam.K, src.camera.K, rtol=1e-9)
    frames = list(src)
    np.testing.assert_allclose([f.time for f in frames], times - times[0], atol=1e-9)
    assert frames[0].image.std() > 20  # textured, not blank


def test_texture_gives_corners(drive_dir):
    """FAST finds plenty of corners on the road (bottom) and on the buildings (top)."""
    fast = cv2.FastFeatureDetector_create(20)
    for i in (0, 20, 39):
        img = cv2.imread(str(drive_dir / "image_0" / f"{i:06d}.png"), cv2.IMREAD_GRAYSCALE)
        pts = np.array([k.pt for k in fast.detect(img)])
        assert (pts[:, 1] > 200).sum() > 80, i  # road, kerbs, sidewalk
        assert (pts[:, 1] < 170).sum() > 80, i  # facades, trees


def _project(K, T_wc, pts):
    T_cw = np.linalg.inv(T_wc)
    pc = pts @ T_cw[:3, :3].T + T_cw[:3, 3]
    uv = pc @ K.T
    return uv[:, :2] / uv[:, 2:3], pc[:, 2]


def _edge_line_contrast(folder, seed: int, duration: float, fps: float):
    """Project the solid right edge line (from the seeded road) with the written poses and
    K; return the image values on it and half a metre towards the lane."""
    K = read_camera(folder / "camera.yaml").K
    poses = read_kitti(folder / "poses.txt").poses
    meta = json.loads((folder / "metadata.json").read_text())
    M = np.array(meta["world_from_level"])
    drive = make_drive(np.random.default_rng(seed), duration, fps, height=1.5)
    d_line = ROAD_WIDTH / 2 - 0.3  # right edge line, as drawn by the scene
    n_gp, d_gp = np.array(meta["ground_plane_world"]["normal"]), \
        meta["ground_plane_world"]["offset"]
    w, h = meta["width"], meta["height"]
    bright, dark = [], []
    for i in range(0, len(poses), 5):
        img = cv2.imread(str(folder / "image_0" / f"{i:06d}.png"), cv2.IMREAD_GRAYSCALE)
        s = drive.s[i] + np.arange(6.0, 14.0, 0.5)
        for d, sink in ((d_line, bright), (d_line - 0.5, dark)):
            xz = drive.road.offset(s, d)
            level = np.stack([xz[:, 0], np.full(len(s), 1.5), xz[:, 1]], 1)
            pts = level @ M[:3, :3].T + M[:3, 3]  # into the written world frame
            np.testing.assert_allclose(pts @ n_gp, d_gp, atol=1e-6)  # on the ground plane
            uv, z = _project(K, poses[i], pts)
            ok = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < w - 1) & (uv[:, 1] >= 0) \
                & (uv[:, 1] < h - 1)
            u, v = np.round(uv[ok]).astype(int).T
            sink += list(img[v, u].astype(float))
    return np.array(bright), np.array(dark)


def test_lane_markings_land_where_the_pose_says(drive_dir):
    bright, dark = _edge_line_contrast(drive_dir, 7, 4.0, 10.0)
    assert len(bright) > 50
    assert np.median(bright) > np.median(dark) + 40
    assert np.mean(bright > dark.mean() + 25) > 0.8


def test_pitched_shaking_camera_is_consistent(tmp_path):
    out = tmp_path / "tilt"
    synthesize(out, seed=5, duration=3.0, fps=10.0, width=640, height=360, workers=1,
               pitch_deg=5.0, shake_deg=1.5)
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["camera_pitch_deg"] == 5.0
    poses = read_kitti(out / "poses.txt").poses
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)
    # the camera centre stays 1.5 m above the ground plane
    n_gp, d_gp = np.array(meta["ground_plane_world"]["normal"]), \
        meta["ground_plane_world"]["offset"]
    np.testing.assert_allclose(d_gp - poses[:, :3, 3] @ n_gp, 1.5, atol=1e-6)
    bright, dark = _edge_line_contrast(out, 5, 3.0, 10.0)
    assert len(bright) > 30
    assert np.median(bright) > np.median(dark) + 40


def test_render_speed(tmp_path):
    t = time.process_time()
    res = synthesize(tmp_path / "s", seed=1, duration=2.0, fps=20.0, workers=1)
    cpu = time.process_time() - t
    per_frame = res.render_seconds / res.frames
    # 640x360: about 25 ms a frame on one idle core; generous bound for loaded machines
    assert per_frame < 0.25, per_frame
    assert cpu < 60


def test_video_output(tmp_path):
    pytest.importorskip("av")
    res = synthesize(tmp_path / "v", seed=2, video=True, **SMALL)
    src = open_source(res.files["video"])
    frames = list(src)
    assert len(frames) == res.frames == 30
    np.testing.assert_allclose([f.time for f in frames], np.arange(30) / 10.0, atol=2e-3)


def test_overwrite_replaces_a_longer_drive(tmp_path):
    synthesize(tmp_path / "s", seed=1, **SMALL)
    synthesize(tmp_path / "s", seed=1, overwrite=True, **{**SMALL, "duration": 1.0})
    assert len(list((tmp_path / "s" / "image_0").glob("*.png"))) == 10
    assert open_source(tmp_path / "s").frame_count == 10


def test_cli_errors(tmp_path, capsys):
    assert main(["synth", "--out", str(tmp_path / "x"), "--duration", "0"]) == 2
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "f").write_text("x")
    assert main(["synth", "--out", str(tmp_path / "full"), "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert "not empty" in err and "Traceback" not in err


def test_speed_scale_makes_a_faster_road(tmp_path, capsys):
    """`--speed-scale K`: K times the speeds and the road's straights and radii (the same
    turn rates); out of 0.25-4 it is an error."""
    from dashvo.synth.path import make_drive

    town = make_drive(np.random.default_rng(0), 10.0, 20.0)
    highway = make_drive(np.random.default_rng(0), 10.0, 20.0, speed_scale=2.5)
    np.testing.assert_allclose(highway.speeds, 2.5 * town.speeds)
    curvature = [np.abs(np.diff(d.road.psi)).max() / 0.05 for d in (town, highway)]
    assert curvature[1] == pytest.approx(curvature[0] / 2.5, rel=0.05)
    assert main(["synth", "--out", str(tmp_path / "x"), "--speed-scale", "5"]) == 2
    assert "Traceback" not in capsys.readouterr().err
