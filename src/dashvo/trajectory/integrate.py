"""Chain relative motions into camera-to-world poses, one per frame (METHOD.md stage 7)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dashvo.trajectory.poses import interpolate_pose, make_pose


@dataclass
class PoseRecord:
    """The output for one frame."""

    frame: int
    time: float
    pose: np.ndarray  # 4x4 camera-to-world
    tracked: int = 0
    inlier_ratio: float | None = None
    speed: float = 1.0
    state: str = "ok"


@dataclass
class PoseIntegrator:
    """Keeps the current keyframe pose and fills the frames between keyframes.

    Frames arrive with `add_frame`; a keyframe's motion with `add_motion(R_rel, direction,
    distance)` turns the pending frames into poses interpolated between the two keyframes.
    """

    pose: np.ndarray = field(default_factory=lambda: np.eye(4))
    records: list[PoseRecord] = field(default_factory=list)
    _pending: list[PoseRecord] = field(default_factory=list)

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
        self._close(start, end, end_frame)

    def hold(self, end_frame: int | None = None) -> None:
        """Close the window ending at `end_frame` without motion (lost or still)."""
        self._close(self.pose, self.pose, end_frame)

    def _close(self, start: np.ndarray, end: np.ndarray, end_frame: int | None) -> None:
        if end_frame is None:
            window, self._pending = self._pending, []
        else:
            k = next((i for i, r in enumerate(self._pending) if r.frame > end_frame),
                     len(self._pending))
            window, self._pending = self._pending[:k], self._pending[k:]
        if not window:
            return
        t0 = self.records[-1].time if self.records else window[0].time
        span = window[-1].time - t0
        for rec in window:
            a = 1.0 if span <= 0 else (rec.time - t0) / span
            rec.pose = interpolate_pose(start, end, a) if a < 1.0 else end.copy()
        self.records.extend(window)
        self.pose = end

    def finish(self) -> list[PoseRecord]:
        """All records; frames after the last keyframe hold the last pose."""
        for rec in self._pending:
            rec.pose = self.pose.copy()
        self.records.extend(self._pending)
        self._pending = []
        return self.records
