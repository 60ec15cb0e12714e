"""ATE/RPE against evo (its Python API when importable, else its saved results)."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from dashvo.evaluation.report import EvalOptions, evaluate_files

REL = 1e-6


def _evo_stats(kind: str, ref: str, est: str, align: bool, scale: bool) -> dict:
    file_interface = pytest.importorskip("evo.tools.file_interface")
    from evo.core import metrics, sync

    if kind == "kitti":
        r, e = file_interface.read_kitti_poses_file(ref), file_interface.read_kitti_poses_file(est)
    else:
        r, e = file_interface.read_tum_trajectory_file(ref), \
            file_interface.read_tum_trajectory_file(est)
        r, e = sync.associate_trajectories(r, e, max_diff=0.01)
    e.align(r, correct_scale=scale) if align else None
    m = metrics.APE(metrics.PoseRelation.translation_part)
    m.process_data((r, e))
    return m.get_all_statistics()


def _check(ours, theirs: dict) -> None:
    for key in ("rmse", "mean", "median", "max", "min", "std"):
        assert getattr(ours, key) == pytest.approx(theirs[key], rel=REL), key


def test_ate_kitti00_sim3_matches_evo(data_dir):
    d = data_dir / "trajectories" / "evo"
    ref, est = str(d / "KITTI_00_gt.txt"), str(d / "KITTI_00_ORB.txt")
    res = evaluate_files(est, ref, EvalOptions(align="sim3"))
    assert res.n_pairs == 4541
    _check(res.ate.stats, _evo_stats("kitti", ref, est, True, True))


def test_ate_fr2_desk_se3_matches_evo(data_dir):
    d = data_dir / "trajectories" / "evo"
    ref, est = str(d / "fr2_desk_groundtruth.txt"), str(d / "fr2_desk_ORB.txt")
    res = evaluate_files(est, ref, EvalOptions(align="se3"))
    theirs = _evo_stats("tum", ref, est, True, False)
    _check(res.ate.stats, theirs)
    # evo's performance page lists these (6 decimals)
    assert res.ate.stats.rmse == pytest.approx(0.008119, abs=1e-6)
    assert res.ate.stats.max == pytest.approx(0.024300, abs=1e-6)


def _saved(data_dir, name: str) -> dict:
    with zipfile.ZipFile(data_dir / "trajectories" / "evo" / "res_files" / name) as z:
        return json.loads(z.read("stats.json"))


def test_ate_kitti00_se3_matches_saved_evo_result(data_dir):
    d = data_dir / "trajectories" / "evo"
    res = evaluate_files(d / "KITTI_00_ORB.txt", d / "KITTI_00_gt.txt", EvalOptions(align="se3"))
    _check(res.ate.stats, _saved(data_dir, "orb_ape.zip"))


def test_rpe_kitti00_10m_matches_evo(data_dir):
    """Pairs 10 m apart along the reference path (evo's --pairs_from_reference).

    The saved orb_rpe.zip (evo of 2018) picked its pairs differently, so it is not used.
    """
    pytest.importorskip("evo")
    from evo.core import metrics
    from evo.tools import file_interface

    d = data_dir / "trajectories" / "evo"
    ref = file_interface.read_kitti_poses_file(str(d / "KITTI_00_gt.txt"))
    est = file_interface.read_kitti_poses_file(str(d / "KITTI_00_ORB.txt"))
    m = metrics.RPE(metrics.PoseRelation.translation_part, delta=10,
                    delta_unit=metrics.Unit.meters, pairs_from_reference=True)
    m.process_data((ref, est))
    theirs = m.get_all_statistics()
    res = evaluate_files(d / "KITTI_00_ORB.txt", d / "KITTI_00_gt.txt",
                         EvalOptions(align="none", delta=10, delta_unit="m"))
    assert res.rpe.trans.count == len(m.error)
    for key in ("rmse", "mean", "median", "max", "min"):
        # same rigid inverse as evo: equal to 1e-6 relative
        assert getattr(res.rpe.trans, key) == pytest.approx(theirs[key], rel=REL), key


def test_rpe_frames_matches_evo(data_dir):
    pytest.importorskip("evo")
    from evo.core import metrics
    from evo.tools import file_interface

    d = data_dir / "trajectories" / "evo"
    ref = file_interface.read_kitti_poses_file(str(d / "KITTI_00_gt.txt"))
    est = file_interface.read_kitti_poses_file(str(d / "KITTI_00_ORB.txt"))
    res = evaluate_files(d / "KITTI_00_ORB.txt", d / "KITTI_00_gt.txt",
                         EvalOptions(align="none", delta=5, delta_unit="frames"))
    for rel, ours in ((metrics.PoseRelation.translation_part, res.rpe.trans),
                      (metrics.PoseRelation.rotation_angle_deg, res.rpe.rot_deg)):
        m = metrics.RPE(rel, delta=5, delta_unit=metrics.Unit.frames)
        m.process_data((ref, est))
        theirs = m.get_all_statistics()
        for key in ("rmse", "mean", "median", "max"):
            assert getattr(ours, key) == pytest.approx(theirs[key], rel=REL), key


def test_euroc_reader_and_time_association_match_evo(data_dir):
    file_interface = pytest.importorskip("evo.tools.file_interface")
    from evo.core import metrics, sync

    d = data_dir / "trajectories" / "evo"
    res = evaluate_files(d / "V102.txt", d / "V102_groundtruth.csv", EvalOptions(align="se3"))
    assert res.association == "time"
    r = file_interface.read_euroc_csv_trajectory(str(d / "V102_groundtruth.csv"))
    e = file_interface.read_tum_trajectory_file(str(d / "V102.txt"))
    r, e = sync.associate_trajectories(r, e, max_diff=0.01)
    assert res.n_pairs == e.num_poses
    e.align(r)
    m = metrics.APE(metrics.PoseRelation.translation_part)
    m.process_data((r, e))
    _check(res.ate.stats, m.get_all_statistics())
    assert np.isfinite(res.sim3_scale)
