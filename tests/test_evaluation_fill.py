"""The reference's constant-motion fill: found, reported, and left out on request."""

from __future__ import annotations

import numpy as np
import pytest

from dashvo.cli.main import main
from dashvo.evaluation.reference_fill import filled_spans, measured_range
from dashvo.evaluation.report import EvalOptions, evaluate_trajectories
from dashvo.trajectory.poses import path_length, rotvec_to_rot
from dashvo.trajectory.readers import Trajectory, read_trajectory
from dashvo.trajectory.writers import write_kitti


def _chain(rotvecs: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """(N+1, 4, 4) camera-to-world poses from per-step rotations (N, 3) rad and translations
    (N, 3), both in the frame of the pose each step starts from."""
    poses = [np.eye(4)]
    for w, t in zip(rotvecs, steps):
        step = np.eye(4)
        step[:3, :3] = rotvec_to_rot(w)
        step[:3, 3] = t
        poses.append(poses[-1] @ step)
    return np.array(poses)


def _measured_drive(n: int = 120, fill: tuple[int, int] | None = (0, 12),
                    seed: int = 0) -> np.ndarray:
    """A car's ground truth at 10 Hz, 1 m a step: a measured bounce of about a milliradian
    a step, except that steps `fill[0]..fill[1]-1` repeat one motion (a constant-velocity
    fill)."""
    rng = np.random.default_rng(seed)
    rot = rng.normal(0.0, 1e-3, (n, 3)) + [0.0, 2e-3, 0.0]
    trans = np.tile([0.0, 0.0, 1.0], (n, 1)) + rng.normal(0.0, 0.01, (n, 3))
    if fill is not None:  # the fill copies the measured step next to it
        a, b = fill
        src = b if a == 0 else a - 1
        rot[a:b] = rot[src]
        trans[a:b] = trans[src]
    return _chain(rot, trans)


def test_a_fill_at_the_start_is_found_and_cut_one_pose_past_it():
    poses = _measured_drive(fill=(0, 12))
    spans = filled_spans(poses)
    # steps 0..12 turn alike (step 12 is the first measured one and fill copies it)
    assert [(s.first, s.last) for s in spans] == [(0, 13)]
    assert spans[0].max_change_rad < 1e-9
    assert measured_range(len(poses), spans) == (14, len(poses))


def test_a_fill_at_the_end_and_one_in_the_middle():
    n = 120
    poses = _measured_drive(n, fill=(100, n))
    spans = filled_spans(poses)
    assert [(s.first, s.last) for s in spans] == [(99, n)]
    assert measured_range(len(poses), spans) == (0, 99)
    middle = _measured_drive(n, fill=(40, 50))
    spans = filled_spans(middle)
    assert [(s.first, s.last) for s in spans] == [(39, 50)]
    assert measured_range(len(middle), spans) == (0, len(middle))  # only ends are cut


def test_measured_motion_standing_still_and_planned_paths_are_not_fills():
    assert filled_spans(_measured_drive(fill=None)) == []
    # four repeated steps are not enough
    assert filled_spans(_measured_drive(fill=(0, 3))) == []
    # standing still repeats the identity, and is measured as such
    still = _measured_drive(fill=None)
    still[30:60] = still[30]
    assert filled_spans(still) == []
    # a constant turn all along (a synthetic or planned path) has nothing measured to keep
    planned = _chain(np.tile([0.0, 0.01, 0.0], (80, 1)), np.tile([0.0, 0.0, 1.0], (80, 1)))
    assert filled_spans(planned) == []
    # a precise, smooth measurement whose steps change by 3e-5 rad here and 1.2e-4 elsewhere:
    # under the tolerance, but not an order of magnitude steadier than the rest
    rng = np.random.default_rng(1)
    rot = np.tile([0.0, 2e-3, 0.0], (120, 1)) + rng.normal(0.0, 7e-5, (120, 3))
    rot[40:50] = rot[40] + rng.normal(0.0, 8e-6, (10, 3))
    smooth = _chain(rot, np.tile([0.0, 0.0, 1.0], (120, 1)))
    changes = np.linalg.norm(np.diff(rot, axis=0), axis=1)
    assert changes[40:49].max() < 5e-5 < np.median(changes)
    assert filled_spans(smooth) == []


def _estimate_from(reference: np.ndarray, scale_in_fill: float, fill_steps: int) -> np.ndarray:
    """The reference's own steps, those in the fill scaled by `scale_in_fill`: an estimate
    exact on what was measured that reads the fill's steps differently."""
    rel = np.linalg.inv(reference[:-1]) @ reference[1:]
    rel[:fill_steps, :3, 3] *= scale_in_fill
    out = [np.eye(4)]
    for r in rel:
        out.append(out[-1] @ r)
    return np.array(out)


def test_skip_fill_evaluates_only_the_measured_poses():
    ref_poses = _measured_drive(n=200, fill=(0, 12))  # 200 m: KITTI segments of 100 m
    est_poses = _estimate_from(ref_poses, 0.8, 14)
    ref = Trajectory(ref_poses, None, np.arange(len(ref_poses)), "kitti")
    est = Trajectory(est_poses, None, np.arange(len(est_poses)), "kitti")
    full = evaluate_trajectories(ref, est, EvalOptions(align="none", by_index=True))
    cut = evaluate_trajectories(ref, est, EvalOptions(align="none", by_index=True,
                                                      skip_fill=True))
    assert [(s.first, s.last) for s in full.reference_fill] == [(0, 13)]
    assert full.kept_pairs is None and cut.kept_pairs == (14, 201)
    # the fill read 2.8 m short: two of the twelve 100 m segments start in it
    assert full.kitti.count == 12 and full.kitti.t_err_pct > 0.3
    assert cut.n_pairs == 201 - 14
    assert cut.kitti.t_err_pct < 1e-6 and cut.ate.stats.rmse < 1e-9
    # both start at the first measured pose, so unaligned positions compare directly
    np.testing.assert_allclose(cut.ref_poses[0], np.eye(4), atol=1e-12)
    assert path_length(cut.ref_poses[:, :3, 3]) == pytest.approx(
        path_length(ref_poses[14:, :3, 3]))
    d = cut.to_dict()
    assert d["reference_fill"][0]["steps"] == 13 and d["kept_pairs"] == [14, 201]


def test_evaluate_cli_reports_the_fill_and_skips_it(tmp_path, capsys):
    ref_poses = _measured_drive(n=60, fill=(0, 12))
    write_kitti(tmp_path / "gt.txt", ref_poses)
    write_kitti(tmp_path / "est.txt", _estimate_from(ref_poses, 0.8, 14))
    assert main(["evaluate", str(tmp_path / "est.txt"), str(tmp_path / "gt.txt"),
                 "--align", "none"]) == 0
    out = capsys.readouterr().out
    assert "pairs 0-13 repeat one motion exactly" in out and "--skip-fill evaluates" in out
    assert main(["evaluate", str(tmp_path / "est.txt"), str(tmp_path / "gt.txt"),
                 "--align", "none", "--skip-fill"]) == 0
    out = capsys.readouterr().out
    assert "pairs 14-60 evaluated" in out and out.startswith("pairs: 47 ")


def test_kitti_ground_truth_fills(data_dir):
    """KITTI odometry 00 and the snippet begin with a fill; the raw drive's OXTS poses
    (converted by the devkit, every pose measured) have none."""
    kitti = data_dir / "kitti"
    got = {name: [(s.first, s.last) for s in
                  filled_spans(read_trajectory(kitti / name / "poses.txt").poses)]
           for name in ("seq00_200", "snippet_a", "raw_0005")}
    assert got == {"seq00_200": [(0, 13)], "snippet_a": [(0, 11)], "raw_0005": []}
