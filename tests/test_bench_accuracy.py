"""The accuracy bench's metric helpers and the peer's geometry, on synthetic trajectories with
known answers (bench/accuracy.py, bench/peer.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import load_bench

from dashvo.config import load_config
from dashvo.speed import SpeedSample
from dashvo.trajectory.readers import Trajectory

acc = load_bench("accuracy")
peer = load_bench("peer")


def rot_y(deg: float) -> np.ndarray:
    """Camera turning right by `deg` (yaw_deg convention: optical axis toward +x)."""
    a = math.radians(deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def drive(yaws_deg, step: float = 1.0) -> np.ndarray:
    """(N, 4, 4) poses driving `step` forward each frame along the given headings."""
    T = np.tile(np.eye(4), (len(yaws_deg), 1, 1))
    for k in range(1, len(yaws_deg)):
        T[k, :3, :3] = rot_y(yaws_deg[k])
        T[k, :3, 3] = T[k - 1, :3, 3] + step * T[k - 1, :3, 2]
    return T


def traj(poses: np.ndarray, times: bool = False) -> Trajectory:
    n = len(poses)
    return Trajectory(poses, np.arange(n) / 10.0 if times else None, np.arange(n), "test")


def test_heading_error_of_a_three_degree_turn_too_many():
    yaws = np.linspace(0, 30, 50)
    ref = drive(yaws)
    est = drive(yaws * 1.1)  # turns 33 deg where the reference turns 30
    change, worst = acc.heading_errors(ref, est)
    assert change == pytest.approx(3.0, abs=1e-9)
    assert worst == pytest.approx(3.0, abs=1e-9)
    m = acc.unit_free_metrics(traj(ref), traj(est, times=True))
    assert m["heading_change_err_deg"] == pytest.approx(3.0, abs=1e-9)
    assert m["ref_yaw_change_deg"] == pytest.approx(30.0)


def test_heading_error_is_relative_to_the_first_pose_and_wraps():
    yaws = np.linspace(0, 200, 60)  # past +180: yaw_deg wraps to negative angles
    ref = drive(yaws)
    # the same drive in another world frame (first pose not the identity): no error
    W = np.eye(4)
    W[:3, :3] = rot_y(77.0) @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    W[:3, 3] = [5, -2, 9]
    assert acc.heading_errors(ref, W @ ref) == pytest.approx((0.0, 0.0), abs=1e-9)
    # 5 deg off in the middle, right again at the end: change 0, max 5
    bump = yaws + 5.0 * np.sin(np.linspace(0, math.pi, 60))
    change, worst = acc.heading_errors(ref, drive(bump))
    assert change == pytest.approx(0.0, abs=1e-9)
    assert worst == pytest.approx(5.0, abs=0.01)
    # 3 deg over at the end across the wrap: 3, not 357
    assert acc.heading_errors(ref, drive(yaws * 203 / 200))[0] == pytest.approx(3.0, abs=1e-9)


def test_ate_percent_zero_for_a_similar_copy_and_known_for_an_offset():
    ref = drive(np.linspace(0, 40, 80), step=1.5)
    S = np.eye(4)
    S[:3, :3] = rot_y(20.0)
    S[:3, 3] = [3, 1, -4]
    est = S @ ref
    est[:, :3, 3] *= 0.2  # another scale, as a unit-free run has
    m = acc.unit_free_metrics(traj(ref), traj(est, times=True))
    assert m["ate_pct"] == pytest.approx(0.0, abs=1e-9)
    assert m["sim3_scale"] == pytest.approx(5.0)
    assert m["ref_path_m"] == pytest.approx(79 * 1.5)
    # straight 99 m; the estimate 0.5 m to the side in a +,-,-,+ pattern that no rotation or
    # shift can take out (zero mean, orthogonal to the motion). Umeyama's scale then is
    # s = var_z / (var_z + 0.25): the error is s * 0.5 m across, (1 - s) z along.
    ref = drive(np.zeros(100))
    est = ref.copy()
    est[:, 0, 3] = 0.5 * np.tile([1, -1, -1, 1], 25)
    m = acc.unit_free_metrics(traj(ref), traj(est, times=True))
    var_z = (100**2 - 1) / 12
    s = var_z / (var_z + 0.25)
    rms = math.sqrt((s * 0.5) ** 2 + (1 - s) ** 2 * var_z)
    assert rms == pytest.approx(0.5, abs=1e-3)
    assert m["ate_pct"] == pytest.approx(100 * rms / 99, rel=1e-9)


def test_metric_figures_of_a_long_and_a_rigidly_moved_copy():
    ref = drive(np.zeros(301))  # 300 m straight: KITTI segments of 100 and 200 m
    long = ref.copy()
    long[:, :3, 3] *= 1.1
    m = acc.metric_metrics(traj(ref), traj(long, times=True))
    assert m["path_err_pct"] == pytest.approx(10.0)
    # a segment ends at the first frame *beyond* L (the devkit's rule): 101 and 201 m long,
    # from every 10th frame while it fits: 20 of 100 m, 10 of 200 m
    assert m["kitti_segments"] == 30
    assert m["t_err_pct"] == pytest.approx((20 * 10 * 1.01 + 10 * 10 * 1.005) / 30, rel=1e-9)
    assert m["r_err_deg_100m"] == pytest.approx(0.0, abs=1e-6)
    assert m["ate_se3_m"] > 1.0
    ref = drive(np.linspace(0, 40, 301))
    A = np.eye(4)
    A[:3, :3] = rot_y(-35.0)
    A[:3, 3] = [10, 0, -3]
    m = acc.metric_metrics(traj(ref), traj(A @ ref, times=True))
    assert m["path_err_pct"] == pytest.approx(0.0, abs=1e-9)
    assert m["ate_se3_m"] == pytest.approx(0.0, abs=1e-6)
    assert m["t_err_pct"] == pytest.approx(0.0, abs=1e-6)
    short = drive(np.zeros(61))  # 60 m: no KITTI segment
    m = acc.metric_metrics(traj(short), traj(short, times=True))
    assert math.isnan(m["t_err_pct"]) and m["kitti_segments"] == 0


def test_speed_metrics_against_a_reference():
    t = np.arange(50) / 10.0
    ref = 8.0 + 2.0 * np.sin(t)
    fast = [SpeedSample(float(a), float(b), float(b), 3, "ok") for a, b in zip(t, 1.1 * ref)]
    m = acc.speed_metrics(fast, t, ref)
    assert m["speed_med_rel_err_pct"] == pytest.approx(10.0)
    assert m["speed_corr"] == pytest.approx(1.0)
    flat = [SpeedSample(float(a), 8.0, 8.0 + 0.01 * (k % 2), 3, "ok") for k, a in enumerate(t)]
    assert abs(acc.speed_metrics(flat, t, ref)["speed_corr"]) < 0.3


def test_extra_arguments_and_seed_configs(tmp_path):
    extra, config, preset = acc.split_extra_args(["--config=x.toml", "--camera-pitch 1.2"])
    assert (extra, config, preset) == (["--camera-pitch", "1.2"], "x.toml", "paper")
    s = acc.Settings(tmp_path, tmp_path, [], None, "paper")
    args = acc.config_for_seed(3, s, tmp_path)
    assert load_config(args[1]).speed.seed == 3
    user = tmp_path / "user.toml"
    user.write_text("[motion]\nestimator = \"ransac\"\n")
    s = acc.Settings(tmp_path, tmp_path, [], str(user), "paper")
    assert acc.config_for_seed(None, s, tmp_path) == ["--config", str(user)]
    cfg = load_config(acc.config_for_seed(7, s, tmp_path)[1])
    assert cfg.speed.seed == 7 and cfg.motion.estimator == "ransac"


def test_rows_show_failures_and_seed_ranges():
    d = acc.DRIVES[0]
    runs = []
    for seed, ate in ((0, 0.1), (1, 0.3)):
        runs.append(acc.Outcome(acc.Task(d, "dashvo", "unit-free", seed), ok=True,
                                metrics={"ate_pct": ate, "heading_change_err_deg": 1.0,
                                         "heading_max_err_deg": 2.0}))
        runs.append(acc.Outcome(acc.Task(d, "dashvo", "metric", seed), ok=False, error="boom"))
    rows = acc.build_rows([d], [0, 1], runs)
    assert [r["seed"] for r in rows] == ["0", "1", "range"]
    assert rows[0]["path_err_pct"] == "FAIL" and rows[2]["path_err_pct"] == "FAIL"
    assert rows[2]["ate_pct"] == (0.1, 0.3) and rows[0].get("gps_rms_m") is None
    text = acc.format_table(rows)
    assert "0.100..0.300" in text and "FAIL" in text and "—" in text
    assert "1.00..1.00" not in text  # equal over the seeds: printed once


def test_peer_recovers_a_known_motion():
    """[R | t] = the current camera's pose in the previous one's frame, |t| = 1."""
    rng = np.random.default_rng(1)
    K = np.array([[500.0, 0, 400], [0, 500, 120], [0, 0, 1]])
    X_prev = np.column_stack([rng.uniform(-10, 10, 300), rng.uniform(-3, 2, 300),
                              rng.uniform(5, 40, 300)])
    R, t = rot_y(4.0), np.array([0.1, 0.0, 1.0])
    X_cur = (X_prev - t) @ R  # X_prev = R X_cur + t

    def project(X):
        x = X @ K.T
        return (x[:, :2] / x[:, 2:]).astype(np.float32)

    R_est, t_est = peer.relative_motion(project(X_prev), project(X_cur), K)
    assert np.degrees(np.arccos((np.trace(R_est.T @ R) - 1) / 2)) < 0.05
    assert np.allclose(t_est, t / np.linalg.norm(t), atol=2e-3)


def test_every_kth_frame_keeps_images_poses_and_times_together(tmp_path):
    """`--every 3`: frames 0, 3, 6 of a 7-frame sequence, renumbered, with their own poses
    and times (10 Hz when there is no times.txt), the calibration copied."""
    src = tmp_path / "seq"
    (src / "image_0").mkdir(parents=True)
    for k in range(7):
        (src / "image_0" / f"{k:06d}.png").write_bytes(bytes([k]))
    (src / "poses.txt").write_text("".join(f"pose {k}\n" for k in range(7)))
    (src / "calib.txt").write_text("P0: 1\n")
    acc.subsample_kitti(src, tmp_path / "a", 3)
    a = tmp_path / "a"
    assert [p.read_bytes() for p in sorted((a / "image_0").iterdir())] == [b"\0", b"\3", b"\6"]
    assert (a / "poses.txt").read_text().split("\n")[:3] == ["pose 0", "pose 3", "pose 6"]
    assert [float(t) for t in (a / "times.txt").read_text().split()] == [0.0, 0.3, 0.6]
    assert (a / "calib.txt").read_text() == "P0: 1\n"
    (src / "times.txt").write_text("".join(f"{0.104 * k:.6e}\n" for k in range(7)))
    acc.subsample_kitti(src, tmp_path / "b", 2)
    assert np.allclose([float(t) for t in (tmp_path / "b" / "times.txt").read_text().split()],
                       [0.0, 0.208, 0.416, 0.624])


@pytest.mark.skipif(__import__("platform").machine() not in ("x86_64", "AMD64"),
                    reason="NumPy's X86_V4 target and OpenCV's IPP exist on x86-64 only")
def test_avx2_numerics_reach_the_runs():
    """`--numerics avx2`: the runs see the environment that turns NumPy's and OpenCV's
    AVX-512 code off (the README's table), and the header says which code they took."""
    env = acc._child_env(acc.AVX2_NUMERICS)
    assert all(env[k] == v for k, v in acc.AVX2_NUMERICS.items())
    line = acc.numerics_line(acc.AVX2_NUMERICS)
    native = acc.numerics_line({})

    def simd(text: str) -> set[str]:
        return set(text.split("(SIMD ", 1)[1].split(")", 1)[0].split())

    assert not {"X86_V4", "AVX512_ICL", "AVX512_SPR"} & simd(line)
    assert simd(line) <= simd(native) and "(k0)" not in line
