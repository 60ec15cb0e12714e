"""`dashvo run` end to end on real footage, and its handling of bad input."""

import json
import shutil
import subprocess
import sys
from fractions import Fraction

import cv2
import numpy as np
import pytest
from conftest import write_grey_clip

from dashvo.cli.main import main
from dashvo.config import load_config
from dashvo.runner import run_pipeline
from dashvo.trajectory.align import umeyama
from dashvo.trajectory.poses import yaw_deg


@pytest.fixture(scope="module")
def kitti_run(data_dir):
    return run_pipeline(data_dir / "kitti/snippet_a", load_config())


def test_kitti_trajectory_within_one_percent_after_sim3(kitti_run, data_dir):
    gt = np.loadtxt(data_dir / "kitti/snippet_a/poses.txt").reshape(-1, 3, 4)
    est = kitti_run.positions
    assert len(est) == len(gt) == 51
    al = umeyama(est, gt[:, :, 3])
    rms = np.sqrt((np.linalg.norm(al.apply(est) - gt[:, :, 3], axis=1) ** 2).mean())
    length = np.linalg.norm(np.diff(gt[:, :, 3], axis=0), axis=1).sum()
    assert length == pytest.approx(60, abs=1)
    assert rms < 0.01 * length, f"RMS {rms:.3f} m over {length:.1f} m"


def test_kitti_heading_change_within_one_degree(kitti_run, data_dir):
    gt = np.loadtxt(data_dir / "kitti/snippet_a/poses.txt").reshape(-1, 3, 4)
    est_yaw = yaw_deg(kitti_run.records[-1].pose[:3, :3])
    gt_yaw = yaw_deg(gt[-1, :, :3])
    assert abs(est_yaw - gt_yaw) < 1.0, (est_yaw, gt_yaw)
    assert not kitti_run.gaps and kitti_run.motion_counts.get("ok", 0) >= 20


def test_raw_drive_heading_within_one_degree_past_a_cyclist(data_dir):
    """kitti/raw_0005: 48 deg left then 27 deg right at 3-4 m/s behind a cyclist. Without
    bucketing the features of the fit (motion.spread = "all"), the dense cluster on the cyclist
    tipped 16 of 90 windows into a sideways translation and the heading ended 4.8 deg off."""
    run = run_pipeline(data_dir / "kitti/raw_0005", load_config())
    gt = np.loadtxt(data_dir / "kitti/raw_0005/poses.txt").reshape(-1, 3, 4)
    assert len(run.records) == len(gt) == 91
    est_yaw = yaw_deg(run.records[-1].pose[:3, :3])
    gt_yaw = yaw_deg(gt[-1, :, :3])
    assert abs(gt_yaw) > 15  # the drive turns: left 48 deg, then right 27 deg
    assert abs(est_yaw - gt_yaw) < 1.0, (est_yaw, gt_yaw)
    assert not run.gaps


@pytest.mark.parametrize("clip, frames", [("gopro/max-heromode.mp4", 315),
                                          ("dashcam/solidWhiteRight.mp4", 221)])
def test_full_run_writes_one_pose_per_frame(data_dir, tmp_path, clip, frames):
    out = tmp_path / "out"
    assert main(["run", str(data_dir / clip), "--out", str(out), "--quiet"]) == 0
    tum = np.loadtxt(out / "trajectory.tum")
    kitti = np.loadtxt(out / "trajectory.kitti")
    csv = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True, dtype=None,
                        encoding="utf-8")
    assert len(tum) == len(kitti) == len(csv) == frames
    assert np.all(np.diff(tum[:, 0]) > 0)
    assert np.allclose(tum[:, 1:4], kitti[:, [3, 7, 11]], atol=1e-6)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == frames and summary["camera"]["is_guess"]
    assert summary["path_length"] > 0 and summary["motion_estimates"].get("ok", 0) > 10
    assert (out / "trajectory.png").stat().st_size > 10_000
    # no temporary files left behind: only the lock and the manifest of dashvo's outputs
    assert sorted(p.name for p in out.glob(".*")) == [".dashvo-manifest.json", ".dashvo.lock"]


def test_existing_output_folder_is_refused_unless_overwrite(data_dir, tmp_path, capsys):
    out = tmp_path / "used"
    out.mkdir()
    (out / "mine.txt").write_text("keep me")
    args = ["run", str(data_dir / "kitti/snippet_a"), "--out", str(out), "-q"]
    assert main(args) == 2
    assert "not empty" in capsys.readouterr().err
    assert main(args + ["--overwrite"]) == 0
    assert (out / "mine.txt").read_text() == "keep me" and (out / "trajectory.tum").exists()


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "dashvo.cli.main", *args], capture_output=True,
                          text=True, timeout=120)


@pytest.mark.parametrize("make, message", [
    (lambda p: p / "nothing.mp4", "not found"),
    (lambda p: (p / "x.mp4").write_bytes(b"\x00" * 4096) and p / "x.mp4", "not a readable video"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, make, message):
    r = _cli("run", str(make(tmp_path)), "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert message in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_bad_camera_file_and_mismatched_camera(data_dir, tmp_path):
    bad = tmp_path / "cam.yaml"
    bad.write_text("%YAML:1.0\n---\nimage_width: 640\n")
    r = _cli("run", str(data_dir / "kitti/snippet_a"), "--camera", str(bad), "--out",
             str(tmp_path / "o"))
    assert r.returncode == 2 and "no camera_matrix" in r.stderr and "Traceback" not in r.stderr
    r = _cli("run", str(data_dir / "kitti/snippet_a"), "--camera",
             str(data_dir / "calibration/opencv_chessboard/left_intrinsics.yml"),
             "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "640x480" in r.stderr


def test_blank_frames_and_too_few_frames(tmp_path):
    blank = tmp_path / "blank"
    blank.mkdir()
    for i in range(6):
        cv2.imwrite(str(blank / f"{i:03d}.png"), np.full((120, 160), 128, np.uint8))
    r = _cli("run", str(blank), "--fps", "10", "--out", str(tmp_path / "o1"))
    assert r.returncode == 2 and "no feature" in r.stderr
    few = tmp_path / "few"
    few.mkdir()
    for i in range(2):
        cv2.imwrite(str(few / f"{i:03d}.png"), np.random.default_rng(i).integers(
            0, 255, (120, 160), dtype=np.uint8))
    r = _cli("run", str(few), "--fps", "10", "--out", str(tmp_path / "o2"))
    assert r.returncode == 2 and "needs at least" in r.stderr


def test_tracking_loss_mid_sequence_is_reported_and_recovers(data_dir, tmp_path):
    seq = tmp_path / "seq"
    seq.mkdir()
    images = sorted((data_dir / "kitti/snippet_a/image_0").iterdir())
    for i, p in enumerate(images):
        if 20 <= i < 26:
            h, w = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE).shape
            cv2.imwrite(str(seq / p.name), np.zeros((h, w), np.uint8))
        else:
            shutil.copy(p, seq / p.name)
    result = run_pipeline(seq, load_config(), fps=10.0)
    assert len(result.records) == len(images)
    assert result.gaps, "the blank stretch must show as a tracking gap"
    gap = result.gaps[0]
    assert 18 <= gap.start_frame <= 26 and gap.end_frame <= 36
    after = [r for r in result.records if r.frame > gap.end_frame]
    assert after and after[-1].pose[2, 3] > result.records[gap.start_frame].pose[2, 3]


def test_a_plain_run_does_not_load_scipy(data_dir):
    """scipy (with scipy.special, 25 MB of resident memory) is for the gyro and the GPS fusion
    only: a metric run with the road-plane scale, its files and its plots, loads none of it."""
    code = (
        "import sys, tempfile, dashvo\n"
        "with tempfile.TemporaryDirectory() as d:\n"
        f"    dashvo.run({str(data_dir / 'kitti' / 'snippet_a')!r}, out=d + '/out',\n"
        "               options=dashvo.RunOptions(camera_height=1.65, max_frames=15))\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "[]"


def test_a_video_stored_sideways_runs_as_the_upright_one(data_dir, tmp_path, capsys):
    """snippet_a's first 24 frames in two lossless clips: upright, and stored turned a quarter
    turn clockwise with a display rotation of 90 deg (what a phone held the other way
    writes). Turned upright on reading, the second gives the same trajectory, bit for bit,
    and its summary says how it was stored; with `input.autorotate = false` it does not
    (the VO then sees the road on the image's side)."""
    names = sorted((data_dir / "kitti/snippet_a/image_0").glob("*.png"))[:24]
    frames = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in names]
    write_grey_clip(tmp_path / "up.mp4", frames)
    write_grey_clip(tmp_path / "turned.mp4", [np.rot90(f, -1) for f in frames], 90)
    cfg = tmp_path / "full.toml"  # no downscaling: the same pixels in both
    cfg.write_text("[input]\nprocess_width = 1300\n")
    for name in ("up", "turned"):
        assert main(["run", str(tmp_path / f"{name}.mp4"), "--out", str(tmp_path / name),
                     "--config", str(cfg), "--fov", "82"]) == 0
    assert "frames stored 370x1226 turned by 90 deg to 1226x370" in capsys.readouterr().out
    up = (tmp_path / "up" / "trajectory.tum").read_text()
    assert (tmp_path / "turned" / "trajectory.tum").read_text() == up
    summary = json.loads((tmp_path / "turned" / "summary.json").read_text())
    assert summary["input"]["rotation_deg"] == 90
    assert (summary["input"]["width"], summary["input"]["stored_width"]) == (1226, 370)
    cfg.write_text("[input]\nprocess_width = 1300\nautorotate = false\n")
    assert main(["run", str(tmp_path / "turned.mp4"), "--out", str(tmp_path / "raw"),
                 "--config", str(cfg), "--fov", "82", "-q"]) == 0
    raw = json.loads((tmp_path / "raw" / "summary.json").read_text())["input"]
    assert (raw["width"], raw["height"]) == (370, 1226) and "rotation_deg" not in raw


@pytest.mark.parametrize("rotation, pixel_aspect, reason, way_out", [
    (90, None, "stored 640x480 and shown turned by 90 deg", "input.autorotate = false"),
    (None, Fraction(4, 3), "stored 640x480 with pixels 4/3 as wide as high",
     "input.square_pixels = false"),
], ids=["turned", "anamorphic"])
def test_a_camera_for_the_stored_frames_is_refused_with_the_reason(
        data_dir, tmp_path, rotation, pixel_aspect, reason, way_out):
    """The 640x480 chessboard camera for a video stored 640x480 but shown otherwise: turned
    by 90 deg (480x640 upright), or with pixels 4:3 as wide as high (854x480): a clear error
    naming how it is shown and the way out, no traceback."""
    rng = np.random.default_rng(0)
    write_grey_clip(tmp_path / "clip.mp4",
                    [rng.integers(0, 256, (480, 640), dtype=np.uint8) for _ in range(3)],
                    rotation, pixel_aspect)
    r = _cli("run", str(tmp_path / "clip.mp4"), "--camera",
             str(data_dir / "calibration/opencv_chessboard/left_intrinsics.yml"),
             "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert reason in r.stderr and way_out in r.stderr
