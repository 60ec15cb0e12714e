"""Shared fixtures and scenes.

- `data_dir`: the real data folder from DASHVO_DATA (tests that need it skip without it).
- Rendered chessboard views with a known camera (test_calibrate, test_calibrate_cli):
  BOARD, BOARD_SIZE, BOARD_K, BOARD_DIST, `board_rays`, `render_board`, `board_poses`.
- A textured box room seen along a 90 degree turn with a known focal length
  (test_refine_focal, test_refine_focal_cli): ROOM, ROOM_SIZE, ROOM_F, ROOM_K, `turn_path`,
  `room_texture`, `render_room`.
- `write_video`: grayscale frames as an MPEG-4 file.
- `blackout_frames`: the pipeline's frame sources with some frames black (tracking gaps on
  real footage; test_gaps, test_imu_real).
- `load_bench`: a script of bench/ as a module (test_bench_accuracy; test_motion uses the
  dense-cluster scenes of bench/motion.py).

Test modules import these from here (`from conftest import ...`), never from each other.
"""

from __future__ import annotations

import contextlib
import importlib.util
import math
import os
import signal
import sys
import threading
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np
import pytest

from dashvo.calibration.board import Board


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The shared real-data folder; tests that need it skip when DASHVO_DATA is unset."""
    value = os.environ.get("DASHVO_DATA")
    if not value:
        pytest.skip("DASHVO_DATA is not set: real-data tests need ../shared/data")
    path = Path(value).resolve()
    if not path.is_dir():
        pytest.fail(f"DASHVO_DATA={value} is not a folder")
    return path


# ---- rendered chessboard views with a known camera
BOARD_SIZE = (640, 480)
BOARD_K = np.array([[610.0, 0, 327.0], [0, 606.0, 243.0], [0, 0, 1]])
BOARD_DIST = np.array([-0.22, 0.09, 0.0015, -0.001, -0.02])
BOARD = Board(9, 6, 0.03)


def board_rays(K: np.ndarray, dist: np.ndarray, fisheye: bool, ss: int = 2,
          size: tuple[int, int] = BOARD_SIZE) -> np.ndarray:
    """(h*ss, w*ss, 2) normalized undistorted coordinates of supersampled pixel positions.

    Undistorted exactly on a 4 px lattice and interpolated in between (distortion is smooth).
    """
    step = 4
    w, h = size
    uc = np.arange(-step, w + 2 * step, step, dtype=np.float64)
    vc = np.arange(-step, h + 2 * step, step, dtype=np.float64)
    uu, vv = np.meshgrid(uc, vc)
    pix = np.stack([uu, vv], -1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
    if fisheye:
        n = cv2.fisheye.undistortPoints(pix, K, dist, criteria=crit)
    else:
        try:  # OpenCV 5 takes the criteria here; 4.x has undistortPointsIter
            n = cv2.undistortPoints(pix, K, dist, criteria=crit)
        except (cv2.error, TypeError):
            n = cv2.undistortPointsIter(pix, K, dist, None, None, crit)
    coarse = n.reshape(len(vc), len(uc), 2).astype(np.float32)
    u = (np.arange(w * ss) + 0.5) / ss - 0.5
    v = (np.arange(h * ss) + 0.5) / ss - 0.5
    mu, mv = np.meshgrid((u + step) / step, (v + step) / step)
    return cv2.remap(coarse, mu.astype(np.float32), mv.astype(np.float32),
                     cv2.INTER_LINEAR).astype(np.float64)


def render_board(rays: np.ndarray, R: np.ndarray, t: np.ndarray, board: Board,
            rng: np.random.Generator, ss: int = 2) -> np.ndarray:
    """Grayscale uint8 image of `board` (board-to-camera R, t) seen along `rays`."""
    Hm = np.column_stack([R[:, 0], R[:, 1], t])
    x = np.concatenate([rays, np.ones(rays.shape[:2] + (1,))], -1) @ np.linalg.inv(Hm).T
    bx, by = x[..., 0] / x[..., 2] / board.square, x[..., 1] / x[..., 2] / board.square
    check = (np.floor(bx) + np.floor(by)) % 2
    inside = (bx >= -1) & (bx <= board.cols) & (by >= -1) & (by <= board.rows)
    margin = (bx >= -2) & (bx <= board.cols + 1) & (by >= -2) & (by <= board.rows + 1)
    img = np.full(bx.shape, 110.0)
    img[margin] = 215.0
    img[inside] = np.where(check[inside] > 0, 215.0, 35.0)
    img = img.reshape(rays.shape[0] // ss, ss, rays.shape[1] // ss, ss).mean(axis=(1, 3))
    img = cv2.GaussianBlur(img, (0, 0), 0.6) + rng.normal(0, 2.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def board_poses(n: int, rng: np.random.Generator,
                K: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """`n` board poses that keep the whole board (and its margin) in view, spread over the image."""
    w, h = BOARD_SIZE
    obj = BOARD.object_points().astype(np.float64)
    centre = obj.mean(axis=0)
    out = []
    while len(out) < n:
        rvec = np.radians(rng.uniform([-35, -35, -25], [35, 35, 25]))
        R = cv2.Rodrigues(rvec)[0]
        z = rng.uniform(0.35, 0.7)
        # aim the board centre at a random point of the image
        u, v = rng.uniform([0.1 * w, 0.1 * h], [0.9 * w, 0.9 * h])
        ray = np.linalg.inv(K) @ np.array([u, v, 1.0])
        t = ray * z - R @ centre
        cam = obj @ R.T + t
        if cam[:, 2].min() < 0.15:
            continue
        p = cam[:, :2] / cam[:, 2:]
        pix = p @ K[:2, :2].T + K[:2, 2]
        pad = 2.5 * BOARD.square / z * K[0, 0]
        if (pix.min(axis=0) > pad).all() and (pix.max(axis=0) < [w - pad, h - pad]).all():
            out.append((R, t))
    return out


# ---- a textured box room seen along a 90 degree turn, known focal length
ROOM_SIZE = (320, 240)
ROOM_F = 300.0
ROOM_K = np.array([[ROOM_F, 0, 161.0], [0, ROOM_F, 118.0], [0, 0, 1]])
ROOM = (np.array([-12.0, -4.5, -12.0]), np.array([20.0, 1.5, 20.0]))  # y down, floor at +1.5


def turn_path(n: int, turn_deg: float = 90.0, radius: float = 6.0
              ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Camera-to-world (R, p) along an arc: forward (+z) while yawing right by `turn_deg`."""
    out = []
    for k in range(n):
        psi = math.radians(turn_deg) * k / (n - 1)
        R = np.array([[math.cos(psi), 0, math.sin(psi)], [0, 1, 0],
                      [-math.sin(psi), 0, math.cos(psi)]])
        p = np.array([radius * (1 - math.cos(psi)), 0.0, radius * math.sin(psi)])
        out.append((R, p))
    return out


def room_texture(rng: np.random.Generator, size: int = 512) -> np.ndarray:
    """Two-octave blurred noise, seamless when tiled (blurred on a wrapped copy)."""
    pad = 32
    noise = np.pad(rng.random((size, size)).astype(np.float32), pad, mode="wrap")
    tex = (cv2.GaussianBlur(noise, (0, 0), 2.0) * 2.0
           + cv2.GaussianBlur(noise, (0, 0), 6.0) * 4.0)[pad:-pad, pad:-pad]
    tex -= tex.mean()
    return (128 + 60 * tex / tex.std()).astype(np.float32)


def render_room(R: np.ndarray, p: np.ndarray, tex: np.ndarray, K: np.ndarray = ROOM_K,
                ss: int = 2, texel: float = 0.025) -> np.ndarray:
    """Grayscale uint8 (H, W) view from inside a textured box room (ray cast, supersampled)."""
    W, H = ROOM_SIZE
    u = (np.arange(W * ss) + 0.5) / ss - 0.5
    v = (np.arange(H * ss) + 0.5) / ss - 0.5
    uu, vv = np.meshgrid(u, v)
    rays = np.stack([(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones_like(uu)], -1)
    d = rays @ R.T
    lo, hi = ROOM
    with np.errstate(divide="ignore"):
        t_axis = np.where(d > 0, (hi - p) / d, (lo - p) / d)
    t_axis[~np.isfinite(t_axis)] = np.inf
    axis = np.argmin(t_axis, axis=-1)
    t = np.take_along_axis(t_axis, axis[..., None], -1)
    q = p + t * d
    # texture coordinates on the face hit: the two other axes, offset per face
    uv_by_axis = {0: (2, 1), 1: (0, 2), 2: (0, 1)}
    tu = np.zeros(axis.shape, np.float32)
    tv = np.zeros(axis.shape, np.float32)
    for a, (i, j) in uv_by_axis.items():
        m = axis == a
        tu[m] = q[..., i][m] / texel + 97 * a
        tv[m] = q[..., j][m] / texel + 53 * a
    img = cv2.remap(tex, tu, tv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    img = img.reshape(H, ss, W, ss).mean(axis=(1, 3))
    return np.clip(img, 0, 255).astype(np.uint8)


def write_video(path: Path, frames: list[np.ndarray], fps: int = 10) -> None:
    """Encode grayscale uint8 frames as an MPEG-4 video (PyAV)."""
    import av

    with av.open(str(path), "w") as container:
        stream = container.add_stream("mpeg4", rate=fps)
        stream.height, stream.width = frames[0].shape[:2]
        stream.pix_fmt = "yuv420p"
        stream.bit_rate = 8_000_000
        for img in frames:
            rgb = np.repeat(img[:, :, None], 3, axis=2)
            frame = av.VideoFrame.from_ndarray(rgb, format="rgb24").reformat(format="yuv420p")
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


# ---- tracking gaps on real footage
class _Blackout:
    """A frame source whose frames with an index in `dark` are black."""

    def __init__(self, source, dark):
        self.source, self.dark = source, dark

    def __getattr__(self, name):
        return getattr(self.source, name)

    def __iter__(self):
        from dashvo.input.frames import Frame

        for f in self.source:
            yield Frame(f.index, f.time, np.zeros_like(f.image)) if f.index in self.dark else f


@contextlib.contextmanager
def blackout_frames(dark):
    """Within it, every source `dashvo.run` opens shows black frames at the indices in
    `dark` (a range or set)."""
    import dashvo.runner as runner

    open_source = runner.open_source
    runner.open_source = lambda *a, **k: _Blackout(open_source(*a, **k), dark)
    try:
        yield
    finally:
        runner.open_source = open_source


BENCH = Path(__file__).resolve().parents[1] / "bench"


def load_bench(name: str):
    """bench/<name>.py as a module (the bench scripts are not a package)."""
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def sigint_as_in_a_terminal() -> None:
    """preexec_fn for a child sent Ctrl-C's SIGINT by a test: the default action, as a
    terminal's foreground process has it (a shell's background job, and so a test run started
    as one, inherits SIGINT ignored, and Python then installs no KeyboardInterrupt)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture
def ctrl_c_raises():
    """SIGINT raises KeyboardInterrupt in this test (a test run started as a shell's
    background job inherits it ignored)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def ctrl_c_to_main_thread() -> None:
    """A real SIGINT to the main thread: it interrupts a blocking wait there, as Ctrl-C does
    (`_thread.interrupt_main` only sets a flag that a blocked lock never looks at)."""
    signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)


def write_grey_clip(path: Path, frames: list[np.ndarray], rotation_deg: float | None = None,
                    pixel_aspect: Fraction | None = None, rate: Fraction | int = 10,
                    options: dict[str, str] | None = None) -> None:
    """A lossless H.264 clip of grey `frames` at `rate` frames/s (x264 at qp 0: the luma
    plane exactly; `options` replace that, e.g. {"crf": "35"} for a lossy one), with a
    display rotation (deg, counter-clockwise) in its container and a sample aspect ratio
    (pixel width / height) in its stream when given."""
    import av

    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=rate)
        s.height, s.width = frames[0].shape
        s.pix_fmt = "yuv420p"
        s.options = options or {"qp": "0", "preset": "ultrafast"}
        if rotation_deg is not None:
            s.set_display_rotation(rotation_deg)
        if pixel_aspect is not None:
            s.codec_context.sample_aspect_ratio = pixel_aspect
        for f in frames:
            c.mux(s.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f), format="gray")))
        c.mux(s.encode())

