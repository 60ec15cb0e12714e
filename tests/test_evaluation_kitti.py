"""The KITTI odometry metric against a plain re-implementation of the devkit loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dashvo.evaluation.kitti import kitti_odometry
from dashvo.evaluation.report import EvalOptions, evaluate_files
from dashvo.trajectory.readers import read_kitti

LENGTHS = [100, 200, 300, 400, 500, 600, 700, 800]


def devkit_loop(gt: dict, est: dict) -> tuple[float, float, int]:
    """evaluate_odometry.cpp calcSequenceErrors, written out: dicts {frame: 4x4}."""
    frames = sorted(gt)
    dist = [0.0]
    for a, b in zip(frames[:-1], frames[1:]):
        dist.append(dist[-1] + float(np.linalg.norm(gt[a][:3, 3] - gt[b][:3, 3])))
    t_sum = r_sum = 0.0
    n = 0
    for first in range(0, len(frames), 10):
        for length in LENGTHS:
            last = -1
            for i in range(first, len(dist)):
                if dist[i] > dist[first] + length:
                    last = i
                    break
            if last == -1 or frames[first] not in est or frames[last] not in est:
                continue
            f, g = frames[first], frames[last]
            d_gt = np.linalg.inv(gt[f]) @ gt[g]
            d_est = np.linalg.inv(est[f]) @ est[g]
            e = np.linalg.inv(d_est) @ d_gt
            c = 0.5 * (e[0, 0] + e[1, 1] + e[2, 2] - 1.0)
            r_sum += math.acos(max(min(c, 1.0), -1.0)) / length
            t_sum += math.sqrt(e[0, 3] ** 2 + e[1, 3] ** 2 + e[2, 3] ** 2) / length
            n += 1
    return 100 * t_sum / n, 100 * math.degrees(r_sum / n), n


def _dicts(gt_path, est_path):
    gt, est = read_kitti(gt_path), read_kitti(est_path)
    return ({int(i): T for i, T in zip(gt.frame_ids, gt.poses)},
            {int(i): T for i, T in zip(est.frame_ids, est.poses)})


@pytest.mark.parametrize("example", ["example_0", "example_1"])
@pytest.mark.parametrize("seq", ["09", "10"])
def test_kitti_metric_matches_devkit_loop(data_dir, example, seq):
    t = data_dir / "trajectories"
    gt_path = t / "kitti_gt" / f"{seq}.txt"
    est_path = t / "kitti_odom_eval" / example / f"{seq}.txt"
    gt, est = _dicts(gt_path, est_path)
    t_ref, r_ref, n_ref = devkit_loop(gt, est)
    res = evaluate_files(est_path, gt_path, EvalOptions(align="none"))
    assert res.kitti.count == n_ref
    assert res.kitti.t_err_pct == pytest.approx(t_ref, rel=1e-9)
    assert res.kitti.r_err_deg_per_100m == pytest.approx(r_ref, rel=1e-9)
    assert sum(x.count for x in res.kitti.per_length) == n_ref


def test_kitti_metric_sim3_aligned_is_scale_free(data_dir):
    """A scaled, moved copy of the ground truth has zero error once sim3-aligned."""
    gt = read_kitti(data_dir / "trajectories" / "kitti_gt" / "10.txt")
    A = np.eye(4)
    A[:3, :3] = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    A[:3, 3] = [5, -2, 7]
    est = A @ gt.poses
    est[:, :3, 3] *= 0.3
    raw = kitti_odometry(gt.poses, est)
    assert raw.t_err_pct > 10
    from dashvo.evaluation.alignment import apply_alignment, fit_alignment

    al = fit_alignment(gt.positions, est[:, :3, 3], "sim3")
    res = kitti_odometry(gt.poses, apply_alignment(al, est))
    assert res.t_err_pct < 1e-6 and res.r_err_deg_per_100m < 1e-4


def test_kitti_metric_short_path_is_nan():
    poses = np.tile(np.eye(4), (20, 1, 1))
    poses[:, 2, 3] = np.arange(20) * 1.0
    res = kitti_odometry(poses, poses)
    assert res.count == 0 and math.isnan(res.t_err_pct)
