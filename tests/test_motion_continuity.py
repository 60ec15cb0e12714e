"""A window's motion checked against the windows before (motion.continuity_*), and the VO's
features kept off what moves with the camera (detect.skip_still): unit cases and synthetic
drives with a wiper and with a hood."""

from __future__ import annotations

import json
import math
import shutil

import cv2
import numpy as np
import pytest

from dashvo.cli.main import main
from dashvo.config import Config
from dashvo.features.detect import detect_in_cell, make_grid
from dashvo.features.track import FeatureTracker
from dashvo.motion.essential import MotionContext, _continue_from
from dashvo.trajectory.poses import quat_to_rot, rotation_angle_deg, rotvec_to_rot, yaw_deg

K = np.array([[450.0, 0.0, 320.0], [0.0, 450.0, 180.0], [0.0, 0.0, 1.0]])


def _project(X: np.ndarray) -> np.ndarray:
    x = X @ K.T
    return x[:, :2] / x[:, 2:3]


def _two_views(R: np.ndarray, c: np.ndarray, n: int = 80, seed: int = 0,
               noise_px: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """Pixel pairs (n, 2) of a street (points 5-60 m ahead) seen from view 0 and from view 1,
    which is view 0 moved to centre c (view 0's frame) and turned so that X1 = R (X0 - c)."""
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(-12, 12, n), rng.uniform(-4, 1.5, n), rng.uniform(5, 60, n)]
    X1 = (X - c) @ R.T
    return (_project(X) + rng.normal(0, noise_px, (n, 2)),
            _project(X1) + rng.normal(0, noise_px, (n, 2)))


def _yaw(deg: float) -> np.ndarray:
    """OpenCV's R (view 0 -> view 1) of a camera that turned by `deg` about its y axis."""
    return rotvec_to_rot(np.array([0.0, math.radians(deg), 0.0])).T


def test_a_jump_away_from_the_windows_before_is_solved_again_from_them():
    """The answer turned 12 deg more than the window before and moved sideways; the points
    say the camera turned 3.5 deg going straight on: the answer from the context."""
    R_true, c_true = _yaw(-3.5), np.array([0.0, 0.0, 1.2])
    p0, p1 = _two_views(R_true, c_true)
    context = MotionContext(_yaw(-2.1).T, np.array([0.0, 0.0, 1.0]))
    wrong_R, wrong_c = _yaw(-16.0), np.array([0.84, 0.0, 0.54])
    got = _continue_from(context, wrong_R, wrong_c, p0, p1, K, Config().motion)
    assert got is not None
    R, c, ratio = got
    assert rotation_angle_deg(R @ R_true.T) < 0.3
    assert np.degrees(np.arccos(c @ c_true / (np.linalg.norm(c) * 1.2))) < 3.0
    assert ratio > 0.8


def test_an_answer_like_the_windows_before_or_a_real_turn_is_kept():
    cfg = Config().motion
    R_true, c_true = _yaw(-3.5), np.array([0.0, 0.0, 1.0])
    p0, p1 = _two_views(R_true, c_true, seed=1)
    near = MotionContext(_yaw(-2.5).T, np.array([0.02, 0.0, 1.0]))
    assert _continue_from(near, R_true, c_true, p0, p1, K, cfg) is None  # no jump
    # a turn begun sharply (15 deg a window after 0): the points contradict the context's
    # motion; whatever is solved from it cannot be worse than the answer
    sudden = MotionContext(np.eye(3), np.array([0.0, 0.0, 1.0]))
    R_turn = _yaw(-15.0)
    p0, p1 = _two_views(R_turn, c_true, seed=2)
    got = _continue_from(sudden, R_turn, c_true, p0, p1, K, cfg)
    assert got is None or rotation_angle_deg(got[0] @ R_turn.T) < 0.3
    # a wrong sideways answer to that turn is mended even so (refined from its own rotation
    # with the context's direction), unless switched off
    wrong_R, wrong_c = _yaw(-16.0), np.array([0.84, 0.0, 0.54])
    mended = _continue_from(sudden, wrong_R, wrong_c, p0, p1, K, cfg)
    assert mended is not None and rotation_angle_deg(mended[0] @ R_turn.T) < 0.3
    off = Config().motion
    off.continuity_error_ratio = 0.0
    assert _continue_from(sudden, wrong_R, wrong_c, p0, p1, K, off) is None


def _textured(h: int = 240, w: int = 320, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.integers(0, 255, (h, w)).astype(np.uint8), (3, 3), 0)
    for _ in range(80):
        cv2.rectangle(img, tuple(rng.integers(0, (w, h))), tuple(rng.integers(0, (w, h))),
                      int(rng.integers(0, 255)), 2)
    return img


def test_no_features_are_taken_or_kept_where_the_image_stands_still():
    img = _textured()
    cfg = Config()
    tracker = FeatureTracker(img.shape[1], img.shape[0], cfg.detect, cfg.track)
    tracker.process(img, 0)
    pos = tracker.pos[tracker.alive]
    assert (pos[:, 1] >= 160).sum() > 20  # corners in the bottom third to begin with
    hood = np.zeros(img.shape, bool)
    hood[160:] = True
    tracker.exclude(hood)
    assert (tracker.pos[tracker.alive][:, 1] < 160).all()  # let go
    for k in range(1, 4):  # the bottom cells run short and are refilled: not in the hood
        tracker.process(img, k)
        assert (tracker.pos[tracker.alive][:, 1] < 160).all()
    tracker.exclude(None)
    tracker.process(img, 4)
    assert (tracker.pos[tracker.alive][:, 1] >= 160).any()  # everywhere again
    # the detector itself, per cell
    cell = make_grid(320, 240, 2, 2, [15], [100], 12)[3]
    free = detect_in_cell(img, cell, 100, np.zeros((0, 2)), 5.0)
    masked = detect_in_cell(img, cell, 100, np.zeros((0, 2)), 5.0,
                            (~hood).astype(np.uint8) * 255)
    assert (free[:, 1] >= 160).sum() > 10
    assert len(masked) and (masked[:, 1] < 160).all()


def _run(out, seq, *args) -> dict:
    assert main(["run", str(seq), "--camera-height", "1.5", "--out", str(out), "-q",
                 *map(str, args)]) == 0
    return json.loads((out / "summary.json").read_text())


def _yaw_error_deg(out, seq) -> tuple[float, float]:
    """(final, largest) |heading error| of the run in `out` against `seq`'s ground truth."""
    est = np.loadtxt(out / "trajectory.tum")
    ref = np.loadtxt(seq / "groundtruth.tum")
    R = [quat_to_rot(r[4:8]) for r in est]
    G = [quat_to_rot(r[4:8]) for r in ref]
    err = [abs(yaw_deg(R[0].T @ R[k]) - yaw_deg(G[0].T @ G[k])) for k in range(len(R))]
    return err[-1], max(err)


def _with_overlay(src, dst, draw) -> None:
    """A copy of a synthetic sequence with `draw(image, time)` applied to every frame."""
    (dst / "image_0").mkdir(parents=True)
    times = np.loadtxt(src / "times.txt")
    for f, t in zip(sorted((src / "image_0").glob("*.png")), times):
        im = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        draw(im, float(t))
        cv2.imwrite(str(dst / "image_0" / f.name), im)
    for p in src.iterdir():
        if p.is_file():
            shutil.copy(p, dst / p.name)


def _wiper(im: np.ndarray, t: float, period: float = 2.0, sweep: float = 0.8) -> None:
    """A dark wiper blade sweeping from the left, 140 deg there and back in `sweep` s,
    every `period` s."""
    h, w = im.shape
    phase = t % period
    if phase >= sweep:
        return
    u = phase / sweep
    a = math.radians(170 - 140 * (1 - abs(2 * u - 1)))
    pivot = (int(0.3 * w), int(1.05 * h))
    end = (int(pivot[0] + 1.1 * h * math.cos(a)), int(pivot[1] - 1.1 * h * math.sin(a)))
    cv2.line(im, pivot, end, 20, max(6, w // 60))


def test_a_wiper_does_not_turn_the_trajectory(tmp_path):
    """`dashvo synth --speed-scale 2.5 --seed 3 --duration 6` with a wiper sweeping every
    2 s: in a sharp turn with the wiper gone by, a wall fills the right of the frame and two
    windows fit a sideways move with no turn better than the true 5.6 deg turn (measured:
    their median Sampson errors 0.23 and 0.07 px against 0.49 and 0.25 px). Solved again from
    the windows before, the heading ends within 1.5 deg by the median of seeds 0-2 (seeds
    0-4: 3.38, 0.32, 0.50, 1.05, 1.41 deg with NumPy's and OpenCV's AVX-512 code; 0.50,
    11.76, 0.08, 0.45, 0.03 without); without that, 11.9 deg off."""
    clean = tmp_path / "clean"
    assert main(["synth", "--out", str(clean), "--duration", "6", "--fps", "20",
                 "--speed-scale", "2.5", "--seed", "3", "--quiet"]) == 0
    seq = tmp_path / "wiper"
    _with_overlay(clean, seq, _wiper)
    final = []
    for seed in (0, 1, 2):
        cfg = tmp_path / f"seed{seed}.toml"
        cfg.write_text(f"[speed]\nseed = {seed}\n[motion]\nseed = {seed}\n")
        s = _run(tmp_path / f"o{seed}", seq, "--config", cfg)
        assert s["motion_continued"] >= 1
        final.append(_yaw_error_deg(tmp_path / f"o{seed}", seq)[0])
    assert np.median(final) < 1.5
    off = tmp_path / "off.toml"
    off.write_text("[motion]\ncontinuity_error_ratio = 0\n")
    s_off = _run(tmp_path / "x", seq, "--config", off)
    assert _yaw_error_deg(tmp_path / "x", seq)[0] > 8.0 and s_off["motion_continued"] == 0


def _hood(im: np.ndarray, t: float) -> None:
    """A still, textured hood over the bottom fifth (as tests/test_road_scale_real.py's)."""
    h, w = im.shape
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:h, 0:w]
    top = int(0.8 * h)
    mask = yy >= top + (0.6 * ((xx - w / 2) / (w / 2)) ** 2 * (h - top)).astype(int)
    noise = cv2.GaussianBlur(rng.integers(0, 255, (h, w)).astype(np.uint8), (5, 5), 0)
    hood = (40 + 0.4 * noise).astype(np.uint8)
    for _ in range(25):
        cv2.circle(hood, (int(rng.uniform(0, w)), int(rng.uniform(top, h))),
                   int(rng.uniform(2, 6)), 255, -1)
    im[mask] = hood[mask]


@pytest.mark.parametrize("skip", [True, False])
def test_the_hood_gives_no_features_to_the_essential_matrix(tmp_path, skip):
    """The 640x480 highway (seed 5) with a hood over its bottom fifth: once the road-plane
    scale sees the hood stand still, the VO takes no features there. With them the hood's
    still corners tell every window that the camera did not turn, and the curve is missed
    (sim3 ATE 6.5 m; 0.77 m without them, 0.43 m on the drive without a hood)."""
    clean = tmp_path / "clean"
    assert main(["synth", "--out", str(clean), "--duration", "10", "--fps", "20", "--height",
                 "480", "--speed-scale", "2.5", "--seed", "5", "--quiet"]) == 0
    seq = tmp_path / "hood"
    _with_overlay(clean, seq, _hood)
    cfg = tmp_path / "c.toml"
    cfg.write_text(f"[detect]\nskip_still = {'true' if skip else 'false'}\n")
    s = _run(tmp_path / "o", seq, "--config", cfg)
    assert s["speed"]["still_cells"] > 40
    assert main(["evaluate", str(tmp_path / "o/trajectory.tum"), str(seq / "groundtruth.tum"),
                 "--align", "sim3", "--json", str(tmp_path / "e.json")]) == 0
    ate = json.loads((tmp_path / "e.json").read_text())["ate_m"]["rmse"]
    if skip:
        assert ate < 1.5
    else:
        assert ate > 4.0
