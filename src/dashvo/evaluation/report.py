"""Evaluate an estimated trajectory against a reference: associate, align, ATE, RPE, KITTI.

The options and the result are in `dashvo.evaluation.result` (shared with the plots).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from dashvo.errors import DashvoError, FormatError
from dashvo.evaluation.alignment import AlignMode, apply_alignment, fit_alignment
from dashvo.evaluation.association import associate_by_index, associate_by_time, check_pairs
from dashvo.evaluation.ate import ate
from dashvo.evaluation.kitti import kitti_odometry
from dashvo.evaluation.plots import plot_all
from dashvo.evaluation.reference_fill import filled_spans, measured_range
from dashvo.evaluation.result import EvalOptions, EvaluationResult
from dashvo.evaluation.rpe import rpe
from dashvo.evaluation.stats import spread
from dashvo.trajectory.align import umeyama
from dashvo.trajectory.readers import Trajectory, read_trajectory

MIN_SPREAD = 1e-9  # RMS distance of positions from their mean below which nothing moved


def _sim3_scale(ref_pos: np.ndarray, est_pos: np.ndarray, n: int | None) -> float:
    m = len(ref_pos) if not n or n <= 0 else min(n, len(ref_pos))
    try:
        return float(umeyama(est_pos[:m], ref_pos[:m], with_scale=True).s)
    except DashvoError:  # degenerate input gives no scale, not a failure
        return math.nan


def _associate(ref: Trajectory, est: Trajectory, o: EvalOptions) -> tuple[np.ndarray,
                                                                             np.ndarray, str]:
    if o.by_index or ref.times is None or est.times is None:
        if not (ref.explicit_ids or est.explicit_ids) and len(ref) != len(est):
            raise FormatError(
                f"the estimate has {len(est)} poses and the reference {len(ref)}: matching by "
                "index needs equal lengths or frame ids (13-column KITTI, dashvo CSV); give "
                "times (--times/--fps) to match by timestamp")
        i_ref, i_est = associate_by_index(ref.frame_ids, est.frame_ids)
        check_pairs(i_ref)
        return i_ref, i_est, "index"
    if o.t_max_diff < 0:
        raise FormatError("--t-max-diff must not be negative")
    i_ref, i_est = associate_by_time(ref.times, est.times, o.t_max_diff, o.t_offset)
    check_pairs(i_ref)
    return i_ref, i_est, "time"


def evaluate_trajectories(ref: Trajectory, est: Trajectory,
                          options: EvalOptions | None = None) -> EvaluationResult:
    """Pair `est` with `ref`, align, and compute ATE, RPE and the KITTI metric. The spans
    of the paired reference that repeat one motion (`reference_fill`) are reported; with
    `options.skip_fill` those at its ends are left out and both trajectories start at the
    first pair kept."""
    o = options or EvalOptions()
    for name, tr in (("reference", ref), ("estimate", est)):
        if len(tr) < 3:
            raise FormatError(f"the {name} has {len(tr)} poses; evaluation needs at least 3")
    i_ref, i_est, how = _associate(ref, est, o)
    G = ref.poses[i_ref]
    P = est.poses[i_est]
    fill = filled_spans(G)
    kept: tuple[int, int] | None = measured_range(len(G), fill) if o.skip_fill else None
    if kept == (0, len(G)):
        kept = None
    if kept is not None:
        if kept[1] - kept[0] < 3:
            raise FormatError(f"{kept[1] - kept[0]} pairs are left outside the reference's "
                              "constant-motion fill; evaluation needs at least 3")
        i_ref, i_est = i_ref[kept[0]:kept[1]], i_est[kept[0]:kept[1]]
        # both start where the measured reference starts, as a run started there would
        G = np.linalg.inv(G[kept[0]]) @ G[kept[0]:kept[1]]
        P = np.linalg.inv(P[kept[0]]) @ P[kept[0]:kept[1]]
    if o.align in (AlignMode.SIM3, AlignMode.SCALE):
        for name, X in (("reference", G[:, :3, 3]), ("estimate", P[:, :3, 3])):
            if spread(X) < MIN_SPREAD:
                raise FormatError(
                    f"the {name} does not move over the {len(X)} paired poses (spread "
                    f"{spread(X):.3g}): a {o.align} alignment has no scale to find; use "
                    "--align se3 or none")
    al = fit_alignment(G[:, :3, 3], P[:, :3, 3], o.align, o.align_frames)
    Pa = apply_alignment(al, P)
    scale = (al.s if o.align is AlignMode.SIM3
             else _sim3_scale(G[:, :3, 3], P[:, :3, 3], o.align_frames))
    a = ate(G[:, :3, 3], Pa[:, :3, 3])
    r = rpe(G, Pa, o.delta, o.delta_unit)
    ids = est.frame_ids[i_est] if how == "index" else None
    k = kitti_odometry(G, Pa, ids)
    if how == "time" and ref.times is not None:  # paired by time: both have times
        times = ref.times[i_ref]
    else:
        times = est.times[i_est] if est.times is not None else ref.frame_ids[i_ref].astype(float)
    return EvaluationResult(o, how, len(ref), len(est), al, scale, a, r, k, times, G, Pa,
                            reference_fill=fill, kept_pairs=kept)


def evaluate_files(est_path: str | os.PathLike, ref_path: str | os.PathLike,
                   options: EvalOptions | None = None, est_format: str | None = None,
                   ref_format: str | None = None, est_times: np.ndarray | None = None,
                   ref_times: np.ndarray | None = None, fps: float | None = None
                   ) -> EvaluationResult:
    """Read both files (formats detected unless given) and evaluate. `est_times`,
    `ref_times` and `fps` apply to KITTI files only."""
    est = read_trajectory(est_path, est_format, est_times, fps)
    ref = read_trajectory(ref_path, ref_format, ref_times, fps)
    return evaluate_trajectories(ref, est, options)


def write_plots(result: EvaluationResult, out_dir: str | os.PathLike) -> list[str]:
    """Write the plots into `out_dir` and record their paths in `result.plots`."""
    result.plots = [str(p) for p in plot_all(result, Path(out_dir))]
    return result.plots


def evaluate_run(est_times: np.ndarray, est_poses: np.ndarray,
                 reference_path: str | os.PathLike, align: AlignMode | str = AlignMode.SIM3,
                 est_frame_ids: np.ndarray | None = None, ref_format: str | None = None,
                 t_max_diff: float = 0.01, t_offset: float = 0.0, delta: float = 1.0,
                 delta_unit: str = "frames") -> EvaluationResult:
    """Evaluate a run's trajectory against a ground-truth file.

    `est_times` (N,) seconds, `est_poses` (N, 4, 4) T_wc, `est_frame_ids` (N,) input frame
    indices (default 0..N-1). A KITTI reference (no times) is matched by frame index, any other
    by timestamp.
    """
    poses = np.asarray(est_poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise FormatError(f"estimate poses must be (N, 4, 4), got {poses.shape}")
    times = np.asarray(est_times, dtype=np.float64).ravel()
    if len(times) != len(poses):
        raise FormatError(f"{len(times)} times for {len(poses)} poses")
    ids = np.arange(len(poses)) if est_frame_ids is None else np.asarray(est_frame_ids, np.int64)
    est = Trajectory(poses, times, ids, "run", "run", explicit_ids=True)
    ref = read_trajectory(reference_path, ref_format)
    opts = EvalOptions(align=align, by_index=ref.times is None, t_max_diff=t_max_diff,
                       t_offset=t_offset, delta=delta, delta_unit=delta_unit)
    return evaluate_trajectories(ref, est, opts)


def evaluate_against_reference(est_times: np.ndarray, est_poses: np.ndarray,
                               reference_path: str | os.PathLike,
                               out_dir: str | os.PathLike | None = None,
                               align: AlignMode | str = AlignMode.SIM3,
                               est_frame_ids: np.ndarray | None = None,
                               ref_format: str | None = None, t_max_diff: float = 0.01,
                               t_offset: float = 0.0, delta: float = 1.0,
                               delta_unit: str = "frames") -> dict:
    """`evaluate_run`, its plots written into `out_dir` when given; returns
    `EvaluationResult.to_dict()`."""
    result = evaluate_run(est_times, est_poses, reference_path, align, est_frame_ids,
                          ref_format, t_max_diff, t_offset, delta, delta_unit)
    if out_dir is not None:
        write_plots(result, out_dir)
    return result.to_dict()
