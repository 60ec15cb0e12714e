"""One `dashvo run`: open the input, resolve the camera, drive the pipeline, collect results.

No printing here: progress is reported through a callback, results come back as a
PipelineResult; `dashvo.run` (api.py) adds the evaluation, the GPS check and the files.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
from threadpoolctl import threadpool_limits

from dashvo.camera.io import read_camera
from dashvo.camera.model import DEFAULT_HFOV_DEG, CameraModel
from dashvo.config import Config, config_to_dict
from dashvo.errors import CameraError, TrackingError
from dashvo.input.frames import FrameSource, upright_axes
from dashvo.input.sources import open_source
from dashvo.motion.prior_motion import GyroPriorSession, ImuPriorReport
from dashvo.numerics import numeric_paths
from dashvo.pipeline import FrameObserver, Gap, VisualOdometry
from dashvo.speed.road_scale import RoadPlaneScale
from dashvo.speed.sample import SpeedSample
from dashvo.speed.stage import FrameSpeedSource, SpeedStage
from dashvo.telemetry.settings import read_gopro_settings
from dashvo.trajectory.integrate import PoseRecord

if TYPE_CHECKING:  # scipy.spatial, loaded only with --imu auto
    from dashvo.telemetry.imu_prior import RotationPrior


@dataclass
class PipelineResult:
    """What the pipeline produced over one input, before evaluation and files."""

    source: FrameSource
    camera: CameraModel  # at processing size
    config: Config
    records: list[PoseRecord]
    gaps: list[Gap]
    motion_counts: dict[str, int]
    stage_seconds: dict[str, float]
    wall_seconds: float
    max_live: int
    interval: int = 1
    warnings: list[str] = field(default_factory=list)
    speedometer: SpeedStage | None = None
    speed_samples: list[SpeedSample] | None = None  # final samples of the speed stage
    pitch_from_motion_deg: float | None = None
    unit: str = "unit-free"  # "m" when metric speedometry ran
    imu: ImuPriorReport | None = None  # the gyro prior (`--imu auto`) when there was one
    motion_continued: int = 0  # windows solved again from the last one's motion
    repeated_frames: int = 0  # frames that repeat the one before: not tracked
    taken_fps: float | None = None  # the frame rate they were taken at, for a conversion

    @property
    def positions(self) -> np.ndarray:
        return np.array([r.pose[:3, 3] for r in self.records])

    @property
    def times(self) -> np.ndarray:
        return np.array([r.time for r in self.records])

    @property
    def path_length(self) -> float:
        p = self.positions
        return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0

    @property
    def processing_fps(self) -> float:
        return len(self.records) / self.wall_seconds if self.wall_seconds > 0 else 0.0


def resolve_camera(source: FrameSource, camera_file: str | os.PathLike | None,
                   fov_deg: float | None) -> CameraModel:
    """The camera at the size of the source's frames as shown (upright, square pixels): a
    file, the sequence's own, a pinhole of `fov_deg`, a guess from the lens settings a GoPro
    recording names (its mode and diagonal field of view), or the 70 deg pinhole guess."""
    if camera_file is not None:
        cam = read_camera(os.fspath(camera_file), (source.width, source.height))
        try:
            cam.check_frame_size(source.width, source.height)
        except CameraError as exc:
            w, h = source.stored_size
            if source.turns % 2:  # a camera for the frames as stored: say why it does not fit
                raise CameraError(
                    f"{exc}; the video's frames are stored {w}x{h} and shown turned by "
                    f"{90 * source.turns} deg, and are turned upright to be processed: give a "
                    "camera for the upright frames, or set input.autorotate = false") from exc
            if source.display.pixel_aspect != 1:
                raise CameraError(
                    f"{exc}; the video's frames are stored {w}x{h} with pixels "
                    f"{source.display.pixel_aspect} as wide as high, and are processed with "
                    f"square pixels, {source.width}x{source.height}: give a camera for those, "
                    "or set input.square_pixels = false") from exc
            raise
        return cam
    if source.camera is not None and fov_deg is None:
        return source.camera
    if fov_deg is not None:
        return CameraModel.from_fov(source.width, source.height, fov_deg)
    guess = CameraModel.from_fov(source.width, source.height, DEFAULT_HFOV_DEG)
    path = getattr(source, "path", None)
    settings = read_gopro_settings(path) if path is not None and os.path.isfile(path) else None
    if settings is None:
        return guess
    lens = settings.camera(source.width, source.height)
    if lens is not None:
        return lens
    missing = settings.missing_fov_note()
    return replace(guess, source=f"{guess.source} ({missing})") if missing else guess


def _process_frames(source: FrameSource, vo: VisualOdometry,
                    observers: Sequence[FrameObserver], limit: int | None,
                    progress: Callable[[int, int | None], None] | None,
                    total: int | None) -> int:
    """Feed the source's frames (at most `limit`) to `vo`; returns how many it processed."""
    n = 0
    frames = iter(source)
    try:
        for frame in frames:
            if limit and n >= limit:
                break
            fr = vo.process(frame)
            for o in observers:
                o.on_frame(frame, fr, vo)
            n += 1
            if progress:
                progress(n, total)
    finally:
        # the reading thread is joined here, not whenever the generator is collected: one
        # that takes the GIL back inside OpenCV while the interpreter exits aborts the
        # process ("terminate called without an active exception")
        close = getattr(frames, "close", None)
        if close is not None:
            close()
    return n


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """A context (or decorator: run_pipeline runs in it) in which the BLAS (NumPy's
    OpenBLAS) runs on the calling thread alone, for the whole process; the limit it had
    comes back on leaving normally.

    Its own pool (a thread per core) only competes with the pipeline's threads for the
    cores: its matrices in a run are small (the essential matrix's samples, the road's
    lengths) and its threads spin between them (the 480p clip: 41 against 33 ms of CPU a
    frame). Left by an exception (Ctrl-C) the pool stays at one thread: restoring it starts
    OpenBLAS's threads as the process ends, which aborted a batch worker on Ctrl-C ("terminate
    called without an active exception", 2 of 32 runs of test_batch's Ctrl-C test; 0 of 24
    without the restore)."""
    limiter = threadpool_limits(limits=1, user_api="blas")
    yield
    limiter.restore_original_limits()


@single_threaded_blas()
def run_pipeline(input_path: str | os.PathLike, config: Config,
                 camera_file: str | os.PathLike | None = None,
                 fov_deg: float | None = None, fps: float | None = None,
                 speed_factory: Callable[[CameraModel], FrameSpeedSource | RoadPlaneScale]
                 | None = None,
                 progress: Callable[[int, int | None], None] | None = None,
                 observers: Sequence[FrameObserver] = (),
                 rotation_prior: RotationPrior | None = None) -> PipelineResult:
    """Run the VO pipeline over a whole input, streaming its frames; each of `observers`
    sees every frame after the pipeline has processed it (a viewer, the report's frames).
    With `rotation_prior` (the input's gyro) each motion window uses its rotation
    (`config.imu`, dashvo.motion.prior_motion)."""
    source = open_source(os.fspath(input_path), config.input.process_width, fps,
                         realtime=config.input.realtime, autorotate=config.input.autorotate,
                         square_pixels=config.input.square_pixels)
    camera = resolve_camera(source, camera_file, fov_deg)
    cam = camera.scaled(source.out_width, source.out_height)
    stage = speed_factory(cam) if speed_factory else None
    scale: RoadPlaneScale | None = None
    speed: FrameSpeedSource | None = None
    if isinstance(stage, RoadPlaneScale):
        scale = stage
    elif stage is not None:
        speed = stage
    if rotation_prior is not None and source.turns:
        rotation_prior = rotation_prior.turned(upright_axes(source.turns))  # gyro axes too
    imu = GyroPriorSession(rotation_prior, config.imu) if rotation_prior is not None else None
    vo = VisualOdometry(cam, config, speed, source.fps, scale=scale, imu=imu)
    total = source.frame_count
    limit = config.input.max_frames or None
    if limit and total:
        total = min(total, limit)
    start = time.perf_counter()
    try:
        n = _process_frames(source, vo, observers, limit, progress, total)
    except BaseException:
        vo.close()  # the worker threads end with the run, whatever ended it
        raise
    wall = time.perf_counter() - start
    if n < config.input.min_frames:
        vo.close()
        raise TrackingError(f"{input_path} has {n} frame{'s' if n != 1 else ''}; the pipeline "
                            f"needs at least {config.input.min_frames}")
    if vo.max_live == 0:
        vo.close()
        raise TrackingError(f"{input_path}: no feature found in any frame (blank or "
                            "featureless footage)")
    records = vo.finish()
    t = vo.times
    stage_s = {"track": t.track, "detect": t.detect, "motion": t.motion,
               "motion_wait": t.motion_wait, "speed": t.speed}
    warnings = _warnings(source, camera, vo, stage)
    unit = "m" if stage is not None and stage.metric else "unit-free"
    report = None
    if imu is not None:
        warnings.extend(imu.warnings)
        report = imu.report(config.imu.use)
    return PipelineResult(source, cam, config, records, vo.gaps, dict(vo.motion_counts),
                          stage_s, wall, vo.max_live, vo.interval, warnings, stage,
                          vo.speed_samples, vo.pitch_from_motion_deg, unit, report,
                          vo.continued, len(vo.repeated), vo.taken_rate)


def _warnings(source: FrameSource, camera: CameraModel, vo: VisualOdometry,
              stage: SpeedStage | None) -> list[str]:
    """What the run's user should know, in the order a run finds it out."""
    warnings = []
    if camera.is_guess:
        warnings.append(f"no camera file: intrinsics are a {camera.source}; rotations and "
                        "shape are approximate (give --camera)")
    if not vo.motion_counts.get("ok"):
        warnings.append("no motion could be estimated: the trajectory stays at the start")
    if vo.repeated:
        warnings.append(_repeats_note(vo))
    warnings.extend(getattr(source, "notes", []))  # a live stream: dropped, interrupted
    truncated = source.truncation_note()
    if truncated:
        warnings.append(truncated)
    if stage is not None:
        warnings.extend(stage.warnings())
    return warnings


def _repeats_note(vo: VisualOdometry) -> str:
    """What the user should know of frames that repeat the frame before."""
    k = len(vo.repeated)
    n = k + vo.times.frames
    note = (f"{k} of {n} frames ({100.0 * k / n:.0f} %) repeat the frame before (footage "
            "converted to a higher frame rate, or dropped frames filled in): they are not "
            "tracked, and each holds the pose of the frame it repeats")
    rate = vo.taken_rate
    if rate is not None:
        note += (f"; they come at a regular period, so the frames kept are timed as taken, "
                 f"{rate:.3g} frames/s")
    return note


def summary_dict(result: PipelineResult) -> dict:
    """The content of summary.json."""
    rec = result.records
    ratios = [r.inlier_ratio for r in rec if r.inlier_ratio is not None]
    return {
        "input": result.source.describe() | {
            "time_source": getattr(result.source, "time_source", "container timestamps")},
        "camera": result.camera.to_dict(),
        "frames": len(rec),
        "duration_s": round(rec[-1].time - rec[0].time, 6) if rec else 0.0,
        "processing_fps": round(result.processing_fps, 2),
        "wall_seconds": round(result.wall_seconds, 3),
        "stage_seconds": {k: round(v, 3) for k, v in result.stage_seconds.items()},
        "path_length": round(result.path_length, 4),
        "unit": result.unit,
        "motion_interval_frames": result.interval,
        "motion_estimates": result.motion_counts,
        "motion_continued": result.motion_continued,
        "mean_inlier_ratio": round(float(np.mean(ratios)), 4) if ratios else None,
        "max_live_features": result.max_live,
        "repeated_frames": result.repeated_frames,
        "taken_fps": (round(result.taken_fps, 4) if result.taken_fps is not None else None),
        "tracking_gaps": [
            {"start_frame": g.start_frame, "end_frame": g.end_frame,
             "start_time": round(g.start_time, 3), "end_time": round(g.end_time, 3)}
            for g in result.gaps
        ],
        "warnings": result.warnings,
        "config": config_to_dict(result.config),
        "numerics": numeric_paths().to_dict(),
    } | ({"imu": result.imu.to_dict()} if result.imu is not None else {})
