"""Spans of a reference trajectory that repeat one motion exactly: filled in, not measured.

KITTI odometry's ground truth begins some sequences with poses that advance by one constant
motion: in sequence 00 the first 13 steps turn by the same rotation to 0.004 mrad, where the
steps after them differ by 0.3 to 4.5 mrad from one to the next (the car's bounce, which the
VO follows within about 0.3 mrad); `snippet_a` has 11 such steps. The GPS/INS solution looks
filled in at a constant velocity before its first measurement there. A vehicle's measured
motion is never that steady (bumps, steering, the sensor's own noise), so a run of moving
steps whose rotations repeat within FILL_ROTATION_TOL_RAD is taken as a fill. Only the
rotation is compared: a fill's step lengths follow the frame times, which jitter by a percent
or so. A trajectory that repeats its steps for the most part is a planned or synthetic path
(pieces of constant turn), not a measurement with fills: no spans are reported for it.
An estimate is judged against what was measured: the evaluation reports the spans and can
leave those at the ends out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dashvo.trajectory.poses import rot_to_rotvec

# Largest change (rad) between two steps' rotations for the steps to repeat. The fills seen
# change by under 1.2e-5 rad a step (the jitter of their times); measured 10 Hz car motion
# by 1.4e-4 rad at the least.
FILL_ROTATION_TOL_RAD = 5e-5
FILL_MIN_STEPS = 5  # repeated steps in a row before they count as a fill
# A fill stands out from the measured steps around it: their median change is at least this
# many times the fill's largest (KITTI 00: 2.8e-3 against 5.3e-6). A smooth and precise
# measurement (motion capture at 100 Hz) can change by less than the tolerance a step too,
# but not by an order of magnitude less than it does elsewhere.
FILL_CONTRAST = 10.0


@dataclass(frozen=True)
class FilledSpan:
    """Poses `first`..`last` (inclusive, indices into the trajectory given) advance by one
    repeated motion; `max_change_rad` the largest change of rotation between its steps."""

    first: int
    last: int
    max_change_rad: float

    @property
    def steps(self) -> int:
        return self.last - self.first

    def to_dict(self) -> dict:
        return {"first": self.first, "last": self.last, "steps": self.steps,
                "max_change_rad": self.max_change_rad}


def _steps(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each step's rotation vector (N-1, 3) rad and translation (N-1, 3), in the frame of the
    pose it starts from."""
    R = poses[:, :3, :3]
    rel = np.einsum("nji,njk->nik", R[:-1], R[1:])
    rot = np.array([rot_to_rotvec(m) for m in rel]).reshape(-1, 3)
    trans = np.einsum("nji,nj->ni", R[:-1], poses[1:, :3, 3] - poses[:-1, :3, 3])
    return rot, trans


def filled_spans(poses: np.ndarray, rotation_tol: float = FILL_ROTATION_TOL_RAD,
                 min_steps: int = FILL_MIN_STEPS) -> list[FilledSpan]:
    """The spans of `poses` (N, 4, 4) camera-to-world where at least `min_steps` moving
    steps in a row turn by one rotation (each within `rotation_tol` rad of the step before).
    Standing still (no translation) is not a fill: it is measured as such. Empty when the
    spans hold half of the steps or more (a planned path, not a measurement); a span is
    kept only where the other steps change FILL_CONTRAST times more (their median)."""
    P = np.asarray(poses, dtype=np.float64)
    if len(P) < min_steps + 1:
        return []
    rot, trans = _steps(P)
    moving = np.linalg.norm(trans, axis=1) > 0
    d_rot = np.linalg.norm(np.diff(rot, axis=0), axis=1)
    same = (d_rot <= rotation_tol) & moving[:-1] & moving[1:]
    # same[k]: step k + 1 repeats step k; a run of m Trues is m + 1 repeated steps
    spans = []
    k = 0
    while k < len(same):
        if not same[k]:
            k += 1
            continue
        j = k
        while j < len(same) and same[j]:
            j += 1
        if j - k + 1 >= min_steps:  # steps k..j, poses k..j + 1
            spans.append(FilledSpan(k, j + 1, float(d_rot[k:j].max())))
        k = j
    if 2 * sum(sp.steps for sp in spans) >= len(rot):
        return []
    inside = np.zeros(len(d_rot), bool)
    for sp in spans:  # the changes between the span's steps and at its two ends
        inside[max(sp.first - 1, 0):sp.last] = True
    rest = d_rot[~inside]
    if not len(rest):
        return []
    elsewhere = float(np.median(rest))
    return [sp for sp in spans if sp.max_change_rad * FILL_CONTRAST <= elsewhere]


def measured_range(n: int, spans: list[FilledSpan]) -> tuple[int, int]:
    """The poses `[start, stop)` of a trajectory of `n` poses left when the spans at its
    ends are cut off. The step between a fill and the first measurement is a blend of both,
    so the measured part begins one pose after a fill at the start, and ends one pose before
    a fill at the end."""
    start, stop = 0, n
    for s in spans:
        if s.first == 0:
            start = min(n, s.last + 1)
        if s.last == n - 1:
            stop = max(start, s.first)
    return start, stop


def spans_text(spans: list[dict]) -> str:
    """"0-13, 40-50": the spans of `FilledSpan.to_dict()`, for a report line."""
    return ", ".join(f"{sp['first']}-{sp['last']}" for sp in spans)
