"""The front object that users drive frame by frame: wires the stages, holds no algorithm.

    vo = VisualOdometry(camera, config)
    for frame in source:
        vo.process(frame)
    records = vo.finish()

Scale comes from one of two stages: a per-frame speed source (the paper's KCF speedometry,
`speed`) or the road-plane scale, which measures each motion window (`scale`).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from functools import partial
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from dashvo.camera.model import CameraModel
from dashvo.config import Config
from dashvo.features.track import FeatureTracker, TrackStats
from dashvo.input.frames import Frame
from dashvo.input.repeats import RepeatFilter
from dashvo.interrupts import wait_holding_ctrl_c
from dashvo.motion.essential import MotionContext, MotionEstimate, MotionStatus
from dashvo.motion.prior_motion import GyroPriorSession, estimate_with_prior, turned_while_lost
from dashvo.trajectory.integrate import FrameState, PoseIntegrator, PoseRecord

# measured windows whose median direction of travel the next window is checked against
# (about a second at the default 0.15 s windows)
CONTEXT_WINDOWS = 7

if TYPE_CHECKING:
    from dashvo.speed.road_scale import RoadPlaneScale
    from dashvo.speed.sample import SpeedSample
    from dashvo.speed.stage import FrameSpeedSource
    from dashvo.speed.window import RoadCorrespondences, WindowPrior, WindowScale


def _timed_estimate(p0: np.ndarray, p1: np.ndarray, K: np.ndarray, cfg: Config,
                    R_prior: np.ndarray | None, context: MotionContext | None
                    ) -> tuple[MotionEstimate, float]:
    """A window's motion, with the gyro's rotation R_prior (3, 3) when there is one and the
    motion of the windows before (`context`) when they measured one."""
    t = time.perf_counter()
    m = estimate_with_prior(p0, p1, K, cfg.motion, R_prior, cfg.imu, context)
    return m, time.perf_counter() - t


def _timed_window(p0: np.ndarray, p1: np.ndarray, K: np.ndarray, cfg: Config,
                  R_prior: np.ndarray | None, context: MotionContext | None,
                  scale: RoadPlaneScale, road: RoadCorrespondences, prior: WindowPrior,
                  t0: float, t1: float) -> tuple[tuple[MotionEstimate, WindowScale], float]:
    """A window's motion, then its length from the road plane (one job on the worker)."""
    t = time.perf_counter()
    m = estimate_with_prior(p0, p1, K, cfg.motion, R_prior, cfg.imu, context)
    w = scale.measure(m.geometry_rotation, m.direction, m.moved,
                      m.status is MotionStatus.STILL, road, p0, p1, prior, t0, t1)
    return (m, w), time.perf_counter() - t


def _timed_speed(source: FrameSpeedSource, frame: Frame) -> tuple[float, float]:
    """The source's smoothed speed for `frame` (0 when it has none) and the seconds it took."""
    t = time.perf_counter()
    speed = float(source.update(frame).smoothed)
    return (speed if np.isfinite(speed) else 0.0), time.perf_counter() - t


def _timed_track(scale: RoadPlaneScale, frame: Frame) -> tuple[float, float]:
    """Follow the road points into `frame`; the frame's speed is known only at its window's
    end (NaN until then) and the seconds it took."""
    t = time.perf_counter()
    scale.track(frame)
    return float("nan"), time.perf_counter() - t


class FrameObserver(Protocol):
    """Sees each frame after `VisualOdometry.process` (a viewer, the report's frame strip);
    reads the pipeline, never changes it."""

    def on_frame(self, frame: Frame, result: FrameResult, vo: VisualOdometry) -> None:
        ...


@dataclass
class FrameResult:
    """What `process` returns for one frame. `pose` is the latest resolved keyframe pose (4x4);
    final, interpolated poses for every frame come from `finish()`."""

    frame: int
    time: float
    pose: np.ndarray
    stats: TrackStats
    repeat: bool = False  # the frame repeats the one before: not tracked (input/repeats.py)


@dataclass
class Gap:
    """Frames over which tracking was lost and the pose held."""

    start_frame: int
    end_frame: int
    start_time: float
    end_time: float


@dataclass
class StageTimes:
    """Seconds spent per stage (for the throughput benchmark and the summary)."""

    track: float = 0.0
    detect: float = 0.0
    motion: float = 0.0  # essential matrix + refinement, on whichever thread ran it
    speed: float = 0.0  # speed source, on whichever thread ran it
    speed_wait: float = 0.0  # time the tracking thread waited for the speed source
    motion_wait: float = 0.0  # time the tracking thread waited for the motion worker
    frames: int = 0


def _stop_worker(executor: ThreadPoolExecutor) -> None:
    """Shut a one-thread executor down once its work has ended, a first Ctrl-C held until it
    has (dashvo.interrupts); it is waited for on a last no-op job, not on the thread."""
    last = executor.submit(lambda: None)  # one thread: it runs after every earlier job
    try:
        wait_holding_ctrl_c(lambda: last.result() is None)
    finally:
        executor.shutdown(wait=last.done())  # not done: a second Ctrl-C, go on at once


class VisualOdometry:
    """Monocular VO: tracker per feature, essential matrix every n frames, pose chaining."""

    def __init__(self, camera: CameraModel, config: Config,
                 speed: FrameSpeedSource | None = None,
                 fps: float | None = None, scale: RoadPlaneScale | None = None,
                 imu: GyroPriorSession | None = None):
        if speed is not None and scale is not None:
            raise ValueError("give a per-frame speed source or a window scale, not both")
        self.camera = camera
        self.cfg = config
        self.interval = self._shown_interval = config.motion_interval(fps)
        # the frame rate taken that `interval` was set for, once a conversion showed: set once
        # a conversion, not followed frame by frame (its estimate wavers about a rounding)
        self._interval_rate: float | None = None
        self.speed = speed
        self.scale = scale
        self.imu = imu  # the gyro prior of `--imu auto`, None without
        self.tracker = FeatureTracker(camera.width, camera.height, config.detect, config.track)
        self.integrator = PoseIntegrator()
        self.times = StageTimes()
        self.gaps: list[Gap] = []
        self.motion_counts: dict[str, int] = {}
        self.continued = 0  # windows solved again from the motion of the windows before
        self._context: MotionContext | None = None
        self._recent_travel: deque[np.ndarray] = deque(maxlen=CONTEXT_WINDOWS)
        self._lost_since: PoseRecord | None = None
        self._window_distance = 0.0
        self._last_time: float | None = None
        self._frames_in_window = 0
        self.max_live = 0
        self.speed_samples: list | None = None  # the speed source's final samples, if any
        self.pitch_from_motion_deg: float | None = None
        self._directions: list[np.ndarray] = []
        # the last OK window's unit direction of travel, carried through windows the VO loses
        self._last_travel: np.ndarray | None = None
        self._pitch_done = False
        self._pending_motion: tuple | None = None
        # OpenCV releases the GIL: the essential matrix of one window is computed on a second
        # core while the next window's frames are tracked.
        self._executor = (ThreadPoolExecutor(1, thread_name_prefix="dashvo-motion")
                          if config.motion.threaded else None)
        # The speed source (KCF, OpenCV) measures a frame on its own thread while the same
        # frame's features are tracked; it is joined before anything else touches it.
        self._speed_executor = (ThreadPoolExecutor(1, thread_name_prefix="dashvo-speed")
                                if (speed or scale) is not None and config.speed.threaded
                                else None)
        self._window_start: float | None = None  # time of the current window's first frame
        self._window_records: list[PoseRecord] = []
        self._repeats = RepeatFilter() if config.input.skip_repeats else None
        self.repeated: list[tuple[int, float]] = []  # (index, time) of the frames skipped
        self._last_stats: TrackStats | None = None
        self._tracked = 0  # frames tracked: the trackers' clock (repeats do not count)

    def process(self, frame: Frame) -> FrameResult:
        """Run all stages on the next frame (frames must come in order). A frame that
        repeats the one before is not tracked: it gets the pose of the frame it repeats.
        Where repeats come at a regular period (a frame-rate conversion) the frames kept
        are timed as taken, not as shown (input/repeats.py)."""
        if self._repeats is not None:
            kept = self._kept(frame)
            if kept is None:
                assert self._last_stats is not None  # the first frame repeats nothing
                return FrameResult(frame.index, frame.time, self.integrator.pose.copy(),
                                   self._last_stats, repeat=True)
            frame = kept
        measure: Callable[[], tuple[float, float]] | None = None
        if self.speed is not None:
            measure = partial(_timed_speed, self.speed, frame)
        elif self.scale is not None:
            measure = partial(_timed_track, self.scale, frame)
        speed_job = (self._speed_executor.submit(measure)
                     if self._speed_executor is not None and measure is not None else None)
        t0 = time.perf_counter()
        stats = self.tracker.process(frame.image, self._tracked)
        self._tracked += 1
        self._last_stats = stats
        t1 = time.perf_counter()
        self.times.detect += stats.detect_seconds
        self.times.track += t1 - t0 - stats.detect_seconds
        self.max_live = max(self.max_live, stats.live)
        speed = 1.0
        if measure is not None:
            ts = time.perf_counter()
            if speed_job is not None:
                speed, seconds = speed_job.result()
                self.times.speed_wait += time.perf_counter() - ts
            else:
                speed, seconds = measure()
            self.times.speed += seconds
        first = self._last_time is None
        dt = 0.0 if self._last_time is None else frame.time - self._last_time
        self._last_time = frame.time
        self._window_distance += speed * dt
        rec = PoseRecord(frame.index, frame.time, np.eye(4), tracked=stats.live, speed=speed)
        self.integrator.add_frame(rec)
        self._window_records.append(rec)
        if first:
            self._window_start = frame.time
        else:  # a window counts the frames after its start
            self._frames_in_window += 1
        if self._frames_in_window >= self.interval:
            self._keyframe(rec)
        self.times.frames += 1
        return FrameResult(frame.index, frame.time, self.integrator.pose.copy(), stats)

    def _kept(self, frame: Frame) -> Frame | None:
        """None for a frame that repeats the last one tracked (noted in `repeated`), else
        the frame to track, at the time it was taken; windows follow the frame rate taken
        once a frame-rate conversion shows (as if the footage had been recorded at it)."""
        assert self._repeats is not None
        kept = self._repeats(frame)
        if kept is None:
            self.repeated.append((frame.index, frame.time))
            return None
        rate = self._repeats.clock.rate
        if rate is not None and self._interval_rate is None:
            self._interval_rate = rate
            self.interval = self.cfg.motion_interval(rate)
        elif rate is None:
            self._interval_rate = None
            self.interval = self._shown_interval
        return kept

    @property
    def taken_rate(self) -> float | None:
        """Frames/s the frames kept were taken at, where the repeats showed a frame-rate
        conversion (None otherwise, or without `input.skip_repeats`)."""
        return self._repeats.clock.rate if self._repeats is not None else None

    def _keyframe(self, rec: PoseRecord) -> None:
        """Close a window: estimate its motion (on the worker thread when threaded)."""
        n = self._frames_in_window
        _, p0, p1 = self.tracker.correspondences(n)
        road = None
        if self.scale is not None:
            image = self.tracker.image
            assert image is not None  # a window closes on a processed frame
            road = self.scale.close_window(image, p1)
        if self.camera.has_distortion:
            p0, p1 = self.camera.undistort_points(p0), self.camera.undistort_points(p1)
        distance = self._window_distance
        self._window_distance = 0.0
        self._frames_in_window = 0
        records, self._window_records = self._window_records, []
        t0 = self._window_start if self._window_start is not None else rec.time
        self._window_start = rec.time
        self._resolve()  # windows are applied in order (the gyro prior learns from each)
        R_prior = self.imu.rotation_for(t0, rec.time) if self.imu is not None else None
        prior = None
        work: Callable[[], tuple[Any, float]]
        if self.scale is not None and road is not None:
            prior = self.scale.prior(self.integrator.pose[:3, :3])
            work = partial(_timed_window, p0, p1, self.camera.K, self.cfg, R_prior,
                           self._context, self.scale, road, prior, t0, rec.time)
        else:
            work = partial(_timed_estimate, p0, p1, self.camera.K, self.cfg, R_prior,
                           self._context)
        job = self._executor.submit(work) if self._executor is not None else work()
        self._pending_motion = (job, rec, distance, prior, records, t0)

    def _resolve(self) -> MotionEstimate | None:
        """Apply the motion of the last closed window to the trajectory."""
        if self._pending_motion is None:
            return None
        job, rec, distance, prior, records, t0 = self._pending_motion
        self._pending_motion = None
        tm = time.perf_counter()
        m, seconds = job.result() if isinstance(job, Future) else job
        self.times.motion_wait += time.perf_counter() - tm
        self.times.motion += seconds
        if self.scale is not None:
            m, window = m
            fused = self.scale.accept(window, prior)
            if (self.cfg.detect.skip_still
                    and self.scale.still_overlay is not self.tracker.excluded):
                self.tracker.exclude(self.scale.still_overlay)
            # the speed is known once the window is measured; unknown before the first length
            v = fused.speed if np.isfinite(fused.speed) else 0.0
            for r in records:
                r.speed = v
            distance = v * window.duration
        if self.imu is not None:
            self.imu.observe(t0, rec.time, m)
        status = m.status.value
        self.motion_counts[status] = self.motion_counts.get(status, 0) + 1
        self.continued += int(m.continued)
        self._update_context(m)
        rec.inlier_ratio = m.inlier_ratio
        if m.moved:
            self.integrator.add_motion(m.R, m.direction, distance, rec.frame)
            self._end_gap(rec)
            if m.status is MotionStatus.OK:
                self._pitch_from_motion(m.direction)
                self._last_travel = np.array(m.direction, dtype=np.float64)
        else:
            self._through_gap(m, rec, distance)
            if m.status.lost:
                rec.state = FrameState.LOST
                if self._lost_since is None:
                    self._lost_since = rec
            else:
                rec.state = FrameState(m.status.value)  # still
                self._end_gap(rec)
        return m

    def _update_context(self, m: MotionEstimate) -> None:
        """What the next window's motion is checked against: the last measured rotation and
        the median direction of travel of the last CONTEXT_WINDOWS measured windows (one
        window's wrong answer does not move it). Kept through a sideways window; a window the
        VO lost or saw standing still leaves the next one without (the rotation rate is not
        known after it)."""
        if m.status is MotionStatus.OK:
            self._recent_travel.append(np.asarray(m.direction, dtype=np.float64))
            d = np.median(np.array(self._recent_travel), axis=0)
            self._context = MotionContext(m.R.copy(), d / (np.linalg.norm(d) + 1e-12))
        elif m.status is not MotionStatus.SIDEWAYS:
            self._context = None

    def _through_gap(self, m: MotionEstimate, rec: PoseRecord, distance: float) -> None:
        """A window without a motion estimate: still, the pose holds. Lost, the camera turns
        by the gyro when it knows how (`--imu auto`), and with
        `motion.carry_through_gaps` moves on along the last direction of travel in its own
        frame (it turns with the vehicle) at the speed known now; else it stands."""
        travel = self._last_travel if (m.status.lost and self.cfg.motion.carry_through_gaps) \
            else None
        gyro = turned_while_lost(m)
        if travel is None and not gyro:
            self.integrator.hold(rec.frame)
            return
        # Without the gyro the camera does not turn: carrying the last windows' turn rate
        # as well was worse on straight roads than it gained in curves (KITTI blackouts)
        R = m.R if gyro else np.eye(3)
        if travel is None:
            self.integrator.add_motion(R, np.zeros(3), 0.0, rec.frame)
        else:
            self.integrator.add_motion(R, travel, distance, rec.frame)

    def _pitch_from_motion(self, direction: np.ndarray) -> None:
        """Tell the speed source the camera's pitch once the first estimates agree on the
        direction of travel: a camera tilted down by theta sees the road ahead run at
        atan2(-t_y, t_z) = theta above its optical axis."""
        cfg = self.cfg.speed
        if self._pitch_done or self.speed is None or not cfg.pitch_from_motion:
            return
        self._directions.append(direction)
        if len(self._directions) < cfg.pitch_estimates:
            return
        d = np.median(np.array(self._directions), axis=0)
        pitch = float(np.degrees(np.arctan2(-d[1], d[2])))
        self._pitch_done = True
        if abs(pitch) < 30.0:
            self.speed.set_pitch(pitch, f"the first {cfg.pitch_estimates} motion estimates")
            self.pitch_from_motion_deg = pitch

    def _end_gap(self, rec: PoseRecord) -> None:
        if self._lost_since is not None:
            s = self._lost_since
            self.gaps.append(Gap(s.frame, rec.frame, s.time, rec.time))
            self._lost_since = None

    def close(self) -> None:
        """Stop the worker threads (done by `finish`; call it after an error)."""
        for ex in (self._executor, self._speed_executor):
            if ex is not None:
                _stop_worker(ex)
        self._executor = self._speed_executor = None

    def finish(self) -> list[PoseRecord]:
        """Poses for every frame processed, in order. A last, shorter window is closed with
        its own estimate so that the final frames do not hold a stale pose."""
        end = self.integrator.open_window_end
        if self._frames_in_window > 0 and end is not None:
            self._keyframe(end)
        self._resolve()
        self.close()
        last = self.integrator.last_frame
        if self._lost_since is not None and last is not None:
            self.gaps.append(Gap(self._lost_since.frame, last.frame, self._lost_since.time,
                                 last.time))
            self._lost_since = None
        records = self.integrator.finish()
        if self.speed is not None:
            self.speed_samples = self.speed.finish()
            if len(self.speed_samples) == len(records):
                records = self.integrator.reintegrate(
                    np.array([s.smoothed for s in self.speed_samples]))
        if self.scale is not None and records:
            self.speed_samples = self.scale.finish(np.array([r.time for r in records]),
                                                   np.array([r.window for r in records]))
            speeds = np.array([s.smoothed for s in self.speed_samples])
            # no length in any window: nothing to scale by, integrate at unit speed
            records = self.integrator.reintegrate(
                speeds if np.isfinite(speeds).all() else np.ones(len(records)))
        if self.repeated:
            records, self.speed_samples = _with_repeats(records, self.speed_samples,
                                                        self.repeated)
        return records


def _with_repeats(records: list[PoseRecord], samples: list[SpeedSample] | None,
                  repeated: list[tuple[int, float]]
                  ) -> tuple[list[PoseRecord], list[SpeedSample] | None]:
    """The records (and per-frame speed samples, when there is one a record) with a record
    for each repeated frame (index, time shown) after the frame it repeats: that frame's
    pose and speed, state "repeat", at its own index and time. The frames kept may be timed
    as taken (a conversion): a repeat shown outside the span between its twin and the next
    frame kept is placed evenly within it, so that times keep increasing."""
    per_frame = samples is not None and len(samples) == len(records)
    out: list[PoseRecord] = []
    out_samples: list[SpeedSample] = []
    k = 0
    for i, rec in enumerate(records):
        out.append(rec)
        if per_frame:
            out_samples.append(samples[i])  # type: ignore[index]
        nxt = records[i + 1] if i + 1 < len(records) else None
        mine = []
        while k < len(repeated) and (nxt is None or repeated[k][0] < nxt.frame):
            mine.append(repeated[k])
            k += 1
        end = nxt.time if nxt is not None else math.inf
        if any(not rec.time < t < end for _, t in mine) and math.isfinite(end):
            step = (end - rec.time) / (len(mine) + 1)
            mine = [(index, rec.time + (j + 1) * step) for j, (index, _) in enumerate(mine)]
        for index, t in mine:
            t = max(t, math.nextafter(rec.time, math.inf))
            out.append(replace(rec, frame=index, time=t, pose=rec.pose.copy(),
                               state=FrameState.REPEAT, inlier_ratio=None))
            if per_frame:
                out_samples.append(replace(samples[i], time=t))  # type: ignore[index]
    return out, (out_samples if per_frame else samples)
