"""Tracking gaps on real footage: frames that show nothing (black) in the middle of a KITTI
drive. The VO loses those windows; with `motion.carry_through_gaps` (default) the camera
moves on along its last direction at the held speed, without it the pose stands still.

Measured (snippet_a, frames 20-29 black, metric at 1.65 m): path +0.1 % and rigid ATE
0.09 m carried, against -23.8 % and 6.61 m standing; seq00_200 frames 30-49: -0.4 % and
0.65 m against -14.4 % and 7.81 m (`tests/test_gaps.py`, README "Tracking gaps")."""

from __future__ import annotations

import numpy as np
import pytest

import dashvo
import dashvo.runner as runner
from dashvo.config import load_config
from dashvo.evaluation.alignment import fit_alignment
from dashvo.input.frames import Frame
from dashvo.options import RunOptions

DARK = range(20, 30)


class Blackout:
    """A frame source whose frames in DARK are black."""

    def __init__(self, source):
        self.source = source

    def __getattr__(self, name):
        return getattr(self.source, name)

    def __iter__(self):
        for f in self.source:
            yield Frame(f.index, f.time, np.zeros_like(f.image)) if f.index in DARK else f


@pytest.fixture(scope="module")
def runs(data_dir):
    """{carry: (RunResult, trajectory (N, 3), ground truth (N, 3))} on snippet_a with DARK."""
    open_source = runner.open_source
    runner.open_source = lambda *a, **k: Blackout(open_source(*a, **k))
    try:
        d = data_dir / "kitti" / "snippet_a"
        gt = np.loadtxt(d / "poses.txt").reshape(-1, 3, 4)[:, :, 3]
        out = {}
        for carry in (True, False):
            cfg = load_config()
            cfg.motion.carry_through_gaps = carry
            r = dashvo.run(d, options=RunOptions(camera_height=1.65, config=cfg))
            est = r.positions
            out[carry] = (r, est, gt[:len(est)])
        return out
    finally:
        runner.open_source = open_source


def _path_error(est, gt) -> float:
    length = lambda p: np.linalg.norm(np.diff(p, axis=0), axis=1).sum()  # noqa: E731
    return length(est) / length(gt) - 1


def _se3_ate(est, gt) -> float:
    al = fit_alignment(gt, est, "se3")
    return float(np.sqrt(np.mean(np.sum((al.apply(est) - gt) ** 2, axis=1))))


def test_the_black_frames_are_a_reported_tracking_gap(runs):
    for r, _, _ in runs.values():
        s = r.summary()
        assert s["motion_estimates"].get("few", 0) >= 3
        assert len(s["tracking_gaps"]) == 1


def test_the_camera_moves_on_through_the_gap(runs):
    _, est, gt = runs[True]
    assert abs(_path_error(est, gt)) < 0.03 and _se3_ate(est, gt) < 0.5
    _, est, gt = runs[False]  # standing still through it: the gap's 12 m are missing
    assert _path_error(est, gt) < -0.15 and _se3_ate(est, gt) > 3.0
