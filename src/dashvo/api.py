"""`dashvo.run`: one run as a library call, everything `dashvo run` does.

    import dashvo
    r = dashvo.run("drive.mp4", out="drive-vo",
                   options=dashvo.RunOptions(camera_height=1.3, gps="auto"))
    r.path_length, r.unit, r.evaluation, r.gps, r.speed

The pipeline, the scale stage, the evaluation against ground truth and the GPS check; with
`out` every file through a locked, staged output folder (dashvo.outputs), without it nothing
is written. No printing; a run keeps no state between calls.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from dashvo.camera.model import CameraModel
from dashvo.config import Config, ScalePrior
from dashvo.errors import DashvoError
from dashvo.evaluation.alignment import AlignMode
from dashvo.fusion import FUSION_OUTPUTS
from dashvo.options import FuseMode, ImuMode, RunOptions, Speedometry
from dashvo.results import GpsCheck, RunEvaluation, RunResult, SpeedCurve, SpeedReport
from dashvo.runner import PipelineResult, run_pipeline
from dashvo.speed.config import SpeedMethod
from dashvo.speed.road_scale import RoadPlaneScale
from dashvo.speed.stage import FrameSpeedSource

if TYPE_CHECKING:  # scipy.spatial, loaded only with --imu auto
    from dashvo.telemetry.imu_prior import RotationPrior

# the top-level entries a run may write into its output folder
RUN_OUTPUTS = ("trajectory.tum", "trajectory.kitti", "trajectory.csv", "trajectory.png",
               "summary.json", "speed.csv", "speed.png", "evaluation", "gps_overlay.png",
               "trajectory_geo.gpx", "trajectory_geo.geojson", "speed_reference.csv", "frames",
               "report.html", "camera.yaml") + FUSION_OUTPUTS


def run(input: str | os.PathLike, *, out: str | os.PathLike | None = None,
        options: RunOptions | None = None) -> RunResult:
    """Estimate the trajectory of `input` (video, image folder, KITTI sequence, capture
    device or stream URL) and check it against the references the options give.

    With `out` the outputs of `dashvo run` are written there (a new or empty folder, or one
    with an earlier run's files and `options.overwrite`); the folder is locked and checked
    before the run starts. Raises DashvoError on bad input.
    """
    o = options if options is not None else RunOptions()
    cfg = o.make_config()
    factory = speed_factory(o, cfg)
    if out is None:
        return _run(input, o, cfg, factory, None, None)
    from dashvo.outputs import open_output

    final = Path(out)
    with open_output(final, o.overwrite, names=RUN_OUTPUTS) as stage:
        return _run(input, o, cfg, factory, stage, final)


ScaleStage = FrameSpeedSource | RoadPlaneScale


def speed_factory(o: RunOptions, cfg: Config) -> Callable[[CameraModel], ScaleStage] | None:
    """The scale stage's constructor when it is on, else None (and `cfg.speed.enabled` set).
    With AUTO the road-plane scale always runs (without a camera height its speed is in
    camera heights per second, which still follows a car that slows down); the KCF
    speedometry needs a height."""
    s = o.speedometry
    on = s == Speedometry.ON or (s == Speedometry.AUTO and (
        o.camera_height is not None or cfg.speed.enabled or cfg.speed.method == SpeedMethod.PLANE))
    if not on:
        return None
    cfg.speed.enabled = True

    def factory(camera: CameraModel) -> ScaleStage:
        if cfg.speed.method == SpeedMethod.PLANE:
            return RoadPlaneScale(camera, cfg.speed, o.camera_height, o.camera_pitch)
        from dashvo.speed.speedometer import make_speedometer

        return make_speedometer(camera, cfg.speed, o.camera_height, o.camera_pitch)

    return factory


def _run(input: str | os.PathLike, o: RunOptions, cfg: Config,
         factory: Callable[[CameraModel], ScaleStage] | None, stage: Path | None,
         final: Path | None) -> RunResult:
    """The run, its files in `stage` (the staging folder of `final`) when there is one."""
    from dashvo.report.views import finish_views, make_observers, write_page

    observers = make_observers(stage is not None, o.rerun, o.rerun_spawn)
    prior, imu_warnings = _rotation_prior(input, o)
    pipe = run_pipeline(input, cfg, o.camera, o.fov, o.fps, speed_factory=factory,
                        progress=o.progress, observers=observers, rotation_prior=prior)
    result = RunResult(pipe, imu_warnings + list(pipe.warnings), out=final)
    files: dict[str, Path] = {}
    result.speed = _speed_report(pipe)
    if result.speed is not None and stage is not None:
        from dashvo.speed.io import write_speed_csv

        files["speed_csv"] = write_speed_csv(stage / "speed.csv", result.speed.samples)
    gt_curve = _evaluate(o, result, stage, final)
    gps_curve = _check_gps(input, o, result, stage, final)
    if o.fuse == FuseMode.GPS:
        files.update(_fuse_gps(input, o, result, stage))
    if result.speed is not None:
        result.speed.reference = gt_curve or gps_curve
        if stage is not None:
            files["speed_plot"] = _plot_speed(result.speed, stage)
    ref = result.speed.reference if result.speed is not None else None
    views = finish_views(observers, pipe, stage,
                         (ref.label, ref.times, ref.speeds) if ref is not None else None)
    rerun = views.pop("rerun", None)  # where it was asked for, not in the run's folder
    if stage is not None:
        from dashvo.report.html import REPORT_NAME
        from dashvo.report.summary import write_run_outputs

        assert final is not None
        files.update(views)
        files["report"] = stage / REPORT_NAME  # listed in summary.json, written from it
        files = write_run_outputs(pipe, stage, result.summary(), files)
        write_page(stage)
        result.files = {k: final / p.relative_to(stage) for k, p in files.items()}
    if rerun is not None:
        result.files["rerun"] = rerun
    return result


def _rotation_prior(input: str | os.PathLike, o: RunOptions
                    ) -> tuple[RotationPrior | None, list[str]]:
    """`imu = auto`: the input's gyro prior, or None and a warning when it has no gyro
    (an image folder, a video without GPMF or without GYRO)."""
    if o.imu != ImuMode.AUTO:
        return None, []
    from dashvo.telemetry.imu_prior import load_rotation_prior

    try:
        return load_rotation_prior(input), []
    except DashvoError as exc:
        return None, [f"--imu auto: no gyro to use ({exc}); the VO alone"]


def _speed_report(pipe: PipelineResult) -> SpeedReport | None:
    if not pipe.speed_samples or pipe.speedometer is None:
        return None
    meter = pipe.speedometer
    return SpeedReport(pipe.speed_samples, meter.unit_free, meter.describe(),
                       pipe.pitch_from_motion_deg)


def _plot_speed(speed: SpeedReport, stage: Path) -> Path:
    """speed.png, with the reference curve overlaid when there is one."""
    from dashvo.speed.io import plot_speed

    ref = speed.reference
    curve = (ref.times, ref.speeds) if ref else None
    return plot_speed(stage / "speed.png", speed.samples, curve, unit=speed.unit,
                      reference_label=ref.label if ref else "reference")


def _evaluate(o: RunOptions, result: RunResult, stage: Path | None,
              final: Path | None) -> SpeedCurve | None:
    """Against `ground_truth`, or the poses.txt a KITTI sequence brings along. Returns the
    ground truth's speed curve for speed.png."""
    from dashvo.evaluation.report import evaluate_run, write_plots

    pipe = result.pipeline
    ref = o.ground_truth or pipe.source.ground_truth
    if ref is None:
        return None
    ids = np.array([r.frame for r in pipe.records])
    align = AlignMode.SIM3 if pipe.unit == "unit-free" else AlignMode.SE3
    ev = RunEvaluation(str(ref), "--ground-truth" if o.ground_truth else "sequence poses.txt")
    result.evaluation = ev
    try:
        ev.result = evaluate_run(pipe.times, result.poses, ref, align=align, est_frame_ids=ids)
    except DashvoError as exc:  # the trajectory is still worth writing
        result.warnings.append(f"evaluation against {ref} skipped: {exc}")
        ev.skipped = str(exc)
        return None
    if stage is not None and final is not None:
        plots = write_plots(ev.result, stage / "evaluation")
        ev.plots = [final / Path(p).relative_to(stage) for p in plots]
    if result.speed is None:
        return None
    from dashvo.speed.reference import compare_speed, reference_speed_from_poses
    from dashvo.trajectory.readers import read_trajectory

    gt = read_trajectory(ref)
    if gt.times is not None:
        gt_times, gt_poses = gt.times, gt.poses
    else:  # poses by frame number (KITTI): those of the frames that ran
        ids = ids[ids < len(gt.poses)]
        gt_times, gt_poses = pipe.times[: len(ids)], gt.poses[ids]
    rt, rv = reference_speed_from_poses(gt_times, gt_poses)
    result.speed.vs_ground_truth = compare_speed(result.speed.samples, rt, rv)
    return SpeedCurve("ground truth", rt, rv)


def _check_gps(input: str | os.PathLike, o: RunOptions, result: RunResult,
               stage: Path | None, final: Path | None) -> SpeedCurve | None:
    """`gps`: distance of the path from the GPS track, heading against the IMU. Returns the
    GPS speed curve in the run's speed unit for speed.png."""
    if not o.gps:
        return None
    from dashvo.evaluation.telemetry_check import run_gps_check, run_rotation_check
    from dashvo.telemetry.gpx import load_gps_track

    pipe = result.pipeline
    source = input if o.gps_auto else o.gps
    assert source is not None
    speed = result.speed.speeds if result.speed is not None else None
    rotations = result.poses[:, :3, :3]
    gps = GpsCheck(str(source))
    result.gps = gps
    try:
        gps.track = track = load_gps_track(source)
        check = run_gps_check(source, pipe.times, pipe.positions, rotations=rotations,
                              visual_speed=speed, video=input, out_dir=stage, track=track)
    except DashvoError as exc:
        result.warnings.append(f"GPS check skipped: {exc}")
        gps.skipped = str(exc)
        if pipe.source.kind == "video":  # a gyro may be there without GPS
            rot, warnings = run_rotation_check(input, pipe.times, rotations)
            result.warnings.extend(warnings)
            result.rotation_check = rot
        return None
    result.warnings.extend(check.get("warnings", []))
    gps.summary = check["gps"]
    if stage is not None and final is not None:
        gps.outputs = {k: final / Path(v).relative_to(stage)
                       for k, v in check.get("outputs", {}).items()}
    result.rotation_check = check.get("rotation")
    if result.speed is None or track.speed2d is None:
        return None
    if pipe.unit == "m":
        return SpeedCurve("GPS speed (2D)", track.t, track.speed2d)
    factor = gps.figure("speed_factor")  # GPS speed / visual speed
    if not factor or not np.isfinite(factor):
        return None
    return SpeedCurve(f"GPS speed / {factor:.3g}", track.t, track.speed2d / factor)


def _fuse_gps(input: str | os.PathLike, o: RunOptions, result: RunResult,
              stage: Path | None) -> dict[str, Path]:
    """`fuse = "gps"`: the fused trajectory files in `stage` and summary.json's `fusion`
    section; a GPS that cannot be used is a warning, and the result stays the VO's."""
    from dashvo.fusion.files import run_gps_fusion

    pipe = result.pipeline
    speed = result.speed.speeds if result.speed is not None else None
    source = input if o.gps_auto else o.gps
    assert source is not None
    lost = np.array([r.state == "lost" for r in pipe.records])
    prior = pipe.config.gps_fusion.scale_prior
    # a height in metres (the option or speed.camera_height), not a preset: resolve_height's order
    height_given = o.camera_height is not None or pipe.config.speed.camera_height > 0
    scale_known = prior is ScalePrior.KNOWN or (
        prior is ScalePrior.AUTO and not pipe.camera.is_guess and height_given)
    fused = run_gps_fusion(source, pipe.times, pipe.positions, result.poses[:, :3, :3],
                           metric=pipe.unit == "m", speed=speed, lost=lost, out_dir=stage,
                           scale_known=scale_known)
    result.warnings.extend(fused.warnings)
    result.fusion = fused.summary
    return fused.files
