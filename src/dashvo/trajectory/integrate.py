"""Chain relative motions into camera-to-world poses, one per frame (METHOD.md stage 7)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dashvo.enums import StrEnum
from dashvo.trajectory.poses import interpolate_pose, make_pose


class FrameState(StrEnum):
    """A frame's state in trajectory.csv: moving, standing still, moving sideways (the
    translation zeroed), lost (no motion estimate: the pose holds), or a repeat of the frame
    before (the same picture shown again: its pose)."""

    OK = "ok"
    STILL = "still"
    SIDEWAYS = "sideways"
    LOST = "lost"
    REPEAT = "repeat"


@dataclass
class PoseRecord:
    """The output for one frame."""

    frame: int
    time: float
    pose: np.ndarray  # 4x4 camera-to-world
    tracked: int = 0
    inlier_ratio: float | None = None
    speed: float = 1.0
    state: FrameState = FrameState.OK
    window: int = -1  # index of the essential-matrix window the frame's motion belongs to


@dataclass
class PoseIntegrator:
    """Keeps the current keyframe pose and fills the frames between keyframes.

    Frames arrive with `add_frame`; a keyframe's motion with `add_motion(R_rel, direction,
    distance)` turns the pending frames into poses interpolated between the two keyframes.
    """

    pose: np.ndarray = field(default_factory=lambda: np.eye(4))
    records: list[PoseRecord] = field(default_factory=list)
    _pending: list[PoseRecord] = field(default_factory=list)
    windows: int = 0
    motions: list = field(default_factory=list)  # per window: (R_rel, direction) or None (held)

    @property
    def open_window_end(self) -> PoseRecord | None:
        """The last frame of the window not closed yet (None when every frame is in one)."""
        return self._pending[-1] if self._pending else None

    @property
    def last_frame(self) -> PoseRecord | None:
        """The last frame added, in a closed window or not."""
        if self._pending:
            return self._pending[-1]
        return self.records[-1] if self.records else None

    def add_frame(self, rec: PoseRecord) -> None:
        rec.pose = self.pose.copy()
        self._pending.append(rec)

    def add_motion(self, R_rel: np.ndarray, direction: np.ndarray, distance: float,
                   end_frame: int | None = None) -> None:
        """Close the window ending at `end_frame` (default: the last added frame):
        pose <- pose . [R_rel | direction * distance]."""
        start = self.pose
        R = start[:3, :3]
        end = make_pose(R @ R_rel, start[:3, 3] + R @ (np.asarray(direction) * distance))
        if self._close(start, end, end_frame):
            self.motions.append((R_rel, np.asarray(direction, dtype=np.float64)))

    def hold(self, end_frame: int | None = None) -> None:
        """Close the window ending at `end_frame` without motion (lost or still)."""
        if self._close(self.pose, self.pose, end_frame):
            self.motions.append(None)

    def _close(self, start: np.ndarray, end: np.ndarray, end_frame: int | None) -> bool:
        if end_frame is None:
            window, self._pending = self._pending, []
        else:
            k = next((i for i, r in enumerate(self._pending) if r.frame > end_frame),
                     len(self._pending))
            window, self._pending = self._pending[:k], self._pending[k:]
        if not window:
            return False
        t0 = self.records[-1].time if self.records else window[0].time
        span = window[-1].time - t0
        self.windows += 1
        for rec in window:
            rec.window = self.windows - 1
            a = 1.0 if span <= 0 else (rec.time - t0) / span
            rec.pose = interpolate_pose(start, end, a) if a < 1.0 else end.copy()
        self.records.extend(window)
        self.pose = end
        return True

    def finish(self) -> list[PoseRecord]:
        """All records; frames after the last keyframe hold the last pose."""
        for rec in self._pending:
            rec.pose = self.pose.copy()
        self.records.extend(self._pending)
        self._pending = []
        return self.records


    def reintegrate(self, speeds: np.ndarray) -> list[PoseRecord]:
        """Chain the same windows again with new per-frame `speeds` (N,), after `finish`.

        The pipeline integrates with the speed known at the time (causal); a speed source that
        knows better once the video has ended (centred smoothing, a settled horizon) gives
        every window the length its frames' final speeds say. Rotations do not change, and a
        window that moved at zero causal speed gets its length too.
        """
        records = self.records
        if len(records) != len(speeds):
            raise ValueError(f"{len(speeds)} speeds for {len(records)} frames")
        replay = PoseIntegrator()
        i, last_time = 0, records[0].time if records else 0.0
        for w, motion in enumerate(self.motions):
            distance = 0.0
            while i < len(records) and records[i].window == w:
                rec = records[i]
                rec.speed = float(speeds[i])
                distance += rec.speed * (rec.time - last_time)
                last_time = rec.time
                replay.add_frame(rec)
                i += 1
            if motion is None:
                replay.hold()
            else:
                replay.add_motion(motion[0], motion[1], distance)
        for rec, s in zip(records[i:], speeds[i:]):
            rec.speed = float(s)
            replay.add_frame(rec)
        self.records = replay.finish()
        self.pose, self.motions, self.windows = replay.pose, replay.motions, replay.windows
        return self.records
