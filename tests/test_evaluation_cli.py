"""`dashvo evaluate`: formats, options, outputs, and clear errors for bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dashvo.cli.main import main
from dashvo.errors import FormatError
from dashvo.evaluation.report import evaluate_against_reference
from dashvo.trajectory.readers import detect_format, read_trajectory
from dashvo.trajectory.writers import write_kitti, write_trajectory_csv, write_tum


def _drive(n: int = 60) -> np.ndarray:
    """(n, 4, 4) poses along a curve in the x-z plane, 1 m a frame."""
    poses = np.tile(np.eye(4), (n, 1, 1))
    yaw = np.linspace(0, 1.0, n)
    for i, a in enumerate(yaw):
        c, s = np.cos(a), np.sin(a)
        poses[i, :3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    step = np.stack([np.sin(yaw), np.zeros(n), np.cos(yaw)], 1)
    poses[:, :3, 3] = np.cumsum(step, 0) - step[0]
    return poses


def test_formats_roundtrip_and_detection(tmp_path):
    poses = _drive()
    times = 100 + np.arange(len(poses)) * 0.1
    write_tum(tmp_path / "a.tum", times, poses)
    write_kitti(tmp_path / "a.txt", poses)
    write_trajectory_csv(tmp_path / "a.csv",
                         [{"frame": i, "time": t - 100, "pose": T}
                          for i, (t, T) in enumerate(zip(times, poses))])
    for name, fmt in (("a.tum", "tum"), ("a.txt", "kitti"), ("a.csv", "csv")):
        assert detect_format(tmp_path / name) == fmt
        tr = read_trajectory(tmp_path / name)
        np.testing.assert_allclose(tr.poses, poses, atol=1e-6)


def test_cli_table_json_plots(tmp_path, capsys):
    gt = _drive()
    est = gt.copy()
    est[:, :3, 3] = est[:, :3, 3] * 0.5 + 0.01 * np.random.default_rng(0).normal(size=(60, 3))
    write_kitti(tmp_path / "gt.txt", gt)
    write_kitti(tmp_path / "est.txt", est)
    rc = main(["evaluate", str(tmp_path / "est.txt"), str(tmp_path / "gt.txt"), "--fps", "10",
               "--json", str(tmp_path / "r.json"), "--plot", str(tmp_path / "plots")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "ATE (m)" in out and "sim3 scale" in out
    d = json.loads((tmp_path / "r.json").read_text())
    assert d["pairs"] == 60 and d["association"] == "time"
    assert d["sim3_scale"] == pytest.approx(2.0, rel=0.05)
    assert d["ate_m"]["rmse"] < 0.05
    assert (tmp_path / "plots" / "trajectories.png").stat().st_size > 1000
    assert (tmp_path / "plots" / "ate_over_time.png").is_file()
    # refuses to overwrite the JSON or the plots
    rc = main(["evaluate", str(tmp_path / "est.txt"), str(tmp_path / "gt.txt"),
               "--json", str(tmp_path / "r.json")])
    assert rc == 2
    rc = main(["evaluate", str(tmp_path / "est.txt"), str(tmp_path / "gt.txt"), "--fps", "10",
               "--plot", str(tmp_path / "plots")])
    assert rc == 2
    rc = main(["evaluate", str(tmp_path / "est.txt"), str(tmp_path / "gt.txt"), "--fps", "10",
               "--plot", str(tmp_path / "plots"), "--overwrite"])
    assert rc == 0


def test_align_frames_and_none(tmp_path):
    gt = _drive()
    est = gt.copy()
    est[:, 0, 3] += 3.0  # constant offset: se3 on 5 frames removes it exactly
    write_kitti(tmp_path / "gt.txt", gt)
    write_kitti(tmp_path / "est.txt", est)
    from dashvo.evaluation.report import EvalOptions, evaluate_files

    r0 = evaluate_files(tmp_path / "est.txt", tmp_path / "gt.txt", EvalOptions(align="none"))
    assert r0.ate.stats.rmse == pytest.approx(3.0)
    r1 = evaluate_files(tmp_path / "est.txt", tmp_path / "gt.txt",
                        EvalOptions(align="se3", align_frames=5))
    assert r1.ate.stats.rmse < 1e-6
    r2 = evaluate_files(tmp_path / "est.txt", tmp_path / "gt.txt",
                        EvalOptions(align="none", delta=5, delta_unit="m"))
    assert r2.rpe.trans.max < 1e-6 and r2.rpe.trans.count >= 10


def test_evaluate_against_reference(tmp_path):
    gt = _drive(150)
    write_kitti(tmp_path / "poses.txt", gt)
    est = gt.copy()
    est[:, :3, 3] *= 0.25
    d = evaluate_against_reference(np.arange(150) * 0.05, est, tmp_path / "poses.txt",
                                   out_dir=tmp_path / "plots")
    assert d["association"] == "index" and d["pairs"] == 150
    assert d["sim3_scale"] == pytest.approx(4.0)
    assert d["ate_m"]["rmse"] < 1e-6
    assert d["kitti"]["t_err_pct"] < 1e-6  # 149 m path: 100 m segments exist
    assert len(d["plots"]) == 3


def _run(argv):
    return main(["evaluate", *map(str, argv)])


def test_bad_input_exits_2(tmp_path, capsys):
    gt = _drive()
    write_kitti(tmp_path / "gt.txt", gt)
    write_kitti(tmp_path / "short.txt", gt[:40])
    write_kitti(tmp_path / "two.txt", gt[:2])
    write_tum(tmp_path / "late.tum", 1000 + np.arange(60) * 0.1, gt)
    write_tum(tmp_path / "early.tum", np.arange(60) * 0.1, gt)
    (tmp_path / "junk.txt").write_text("1 2 3\n4 5 6\n")
    (tmp_path / "words.txt").write_text("hello world\n")
    cases = [
        ([tmp_path / "junk.txt", tmp_path / "gt.txt"], "cannot tell the trajectory format"),
        ([tmp_path / "words.txt", tmp_path / "gt.txt"], "trajectory format"),
        ([tmp_path / "short.txt", tmp_path / "gt.txt"], "40 poses"),
        ([tmp_path / "late.tum", tmp_path / "early.tum"], "no poses of the estimate match"),
        ([tmp_path / "two.txt", tmp_path / "gt.txt", "--by-index"], "at least 3"),
        ([tmp_path / "missing.txt", tmp_path / "gt.txt"], "not found"),
        ([tmp_path / "gt.txt", tmp_path / "gt.txt", "--est-format", "tum"], "TUM lines need 8"),
    ]
    for argv, message in cases:
        assert _run(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err, (argv, err)
        assert "Traceback" not in err


def test_reader_errors_are_format_errors(tmp_path):
    (tmp_path / "bad.tum").write_text("0 1 2 3 0 0 0 0\n1 1 2 3 0 0 0 1\n")
    with pytest.raises(FormatError, match="quaternion"):
        read_trajectory(tmp_path / "bad.tum")
    with pytest.raises(FormatError, match="unknown trajectory format"):
        read_trajectory(tmp_path / "bad.tum", "g2o")


def test_top_down_axes_for_camera_frame_and_z_up_worlds():
    import numpy as np

    from dashvo.evaluation.plots import top_down_axes

    # a straight drive in a first-camera world that sinks 1.2 m over 60 m: still x-z
    drive = np.c_[np.linspace(0, -1.0, 50), np.linspace(0, -1.2, 50), np.linspace(0, 60, 50)]
    assert top_down_axes(drive, np.eye(3)) == (0, 2)
    # a z-up world (TUM, EuRoC): drop the axis of least spread
    walk = np.c_[np.linspace(0, 5, 50), np.sin(np.linspace(0, 3, 50)) * 4, np.full(50, 1.5)]
    tilted = np.array([[0, 0, 1.0], [-1, 0, 0], [0, -1, 0]])
    assert top_down_axes(walk, tilted) == (0, 1)
