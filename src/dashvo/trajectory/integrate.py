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
        self.windows += 1
        for rec in window:
            rec.window = self.windows - 1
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


def rescale_by_speed(records: list[PoseRecord], speeds: np.ndarray) -> None:
    """Give each window the length its frames' new `speeds` (N,) say, in place.

    The pipeline integrates with the speed known at the time (causal); a speed source that
    knows better once the video has ended (centred smoothing, a settled horizon) rescales every
    window's translation by new distance / old distance. Rotations do not change.
    """
    if len(records) != len(speeds):
        raise ValueError(f"{len(speeds)} speeds for {len(records)} frames")
    times = np.array([r.time for r in records])
    dt = np.diff(times, prepend=times[0])
    old = np.array([r.speed for r in records]) * dt
    new = np.asarray(speeds, dtype=np.float64) * dt
    win = np.array([r.window for r in records])
    n = int(win.max()) + 1 if len(win) else 0
    ok = win >= 0
    d_old = np.bincount(win[ok], old[ok], minlength=n)
    d_new = np.bincount(win[ok], new[ok], minlength=n)
    ratio = np.where(d_old > 1e-12, d_new / np.where(d_old > 1e-12, d_old, 1.0), 1.0)
    prev_old = records[0].pose[:3, 3].copy()
    prev_new = prev_old.copy()
    for rec, s in zip(records, speeds):
        cur_old = rec.pose[:3, 3].copy()
        r = ratio[rec.window] if rec.window >= 0 else 1.0
        rec.pose[:3, 3] = prev_new + r * (cur_old - prev_old)
        prev_old, prev_new = cur_old, rec.pose[:3, 3].copy()
        rec.speed = float(s)
