"""Tracking gaps on real footage: frames that show nothing (black) in the middle of a KITTI
drive. The VO loses those windows; with `motion.carry_through_gaps` (default) the camera
moves on along its last direction at the held speed, without it the pose stands still.

Measured (snippet_a, frames 20-29 black, metric at 1.65 m): path +0.1 % and rigid ATE
0.07 m carried, against -24.1 % and 6.60 m standing; seq00_200 frames 30-49: -2.5 % and
0.68 m against -16.6 % and 8.11 m (README, `dashvo run`)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import blackout_frames

import dashvo
from dashvo.config import load_config
from dashvo.evaluation.alignment import fit_alignment
from dashvo.options import RunOptions
from dashvo.trajectory.poses import path_length

DARK = range(20, 30)


@pytest.fixture(scope="module")
def runs(data_dir):
    """{carry: (RunResult, trajectory (N, 3), ground truth (N, 3))} on snippet_a with DARK."""
    with blackout_frames(DARK):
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


def _path_error(est, gt) -> float:
    return path_length(est) / path_length(gt) - 1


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
