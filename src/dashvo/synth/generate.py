"""`synthesize`: build a drive and its world, render every frame, write the sequence."""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from dashvo.camera.model import CameraModel
from dashvo.errors import ConfigError
from dashvo.outputs import open_output
from dashvo.trajectory.poses import path_length

if TYPE_CHECKING:  # the renderer's modules load when a drive is built
    from dashvo.synth.path import Drive
    from dashvo.synth.render import Renderer
    from dashvo.synth.scene import Scene
    from dashvo.synth.tilt import TiltedRenderer

_WORKER: dict = {}  # scene and renderer handed to forked workers
# what synthesize writes: an --overwrite replaces these only where an earlier synth wrote them
SYNTH_OUTPUTS = ("image_0", "drive.mp4", "poses.txt", "groundtruth.tum", "times.txt",
                 "calib.txt", "camera.yaml", "metadata.json")


@dataclass
class SynthResult:
    """What `synthesize` wrote, with timings (seconds) and drive figures."""

    out_dir: Path
    frames: int
    fps: float
    path_length_m: float
    scene_seconds: float
    render_seconds: float
    files: dict = field(default_factory=dict)

    @property
    def camera_file(self) -> Path:
        return Path(self.files["camera"])


def _check(duration: float, fps: float, width: int, height: int, video: bool) -> None:
    if not (duration > 0 and math.isfinite(duration)):
        raise ConfigError("--duration must be a positive number of seconds")
    if duration * fps < 3:
        raise ConfigError("a drive needs at least 3 frames: raise --duration or --fps")
    if duration > 3600:
        raise ConfigError("--duration is limited to 3600 s")
    if not (0 < fps <= 240):
        raise ConfigError("--fps must be between 0 and 240")
    if width < 64 or height < 48 or width > 4096 or height > 4096:
        raise ConfigError("--width/--height must be between 64x48 and 4096x4096")
    if video and (width % 2 or height % 2):
        raise ConfigError("--video needs an even width and height")


def _render_chunk(args: tuple[int, int, str | None]) -> list[np.ndarray] | int:
    start, stop, folder = args
    r, poses, tilts = _WORKER["renderer"], _WORKER["poses"], _WORKER["tilts"]
    out = []
    for i in range(start, stop):
        if tilts is None:
            img = r.render(poses[i], frame_seed=i)
        else:
            img = r.render(poses[i], tilts[i], frame_seed=i)
        if folder is None:
            out.append(img)
        elif not cv2.imwrite(os.path.join(folder, f"{i:06d}.png"), img,
                             [cv2.IMWRITE_PNG_COMPRESSION, 1,
                              cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY]):
            raise OSError(f"cannot write frame {i} into {folder}")
    return out if folder is None else stop - start


def synthesize(out_dir: str | os.PathLike, seed: int = 0, duration: float = 60.0,
               fps: float = 20.0, width: int = 640, height: int = 360, video: bool = False,
               overwrite: bool = False, hfov_deg: float = 70.0, cam_height: float = 1.5,
               workers: int | None = None, noise_sigma: float = 1.0,
               pitch_deg: float = 0.0, shake_deg: float = 0.0, speed_scale: float = 1.0,
               progress: Callable[[int, int], None] | None = None) -> SynthResult:
    """Render a drive of `duration` s at `fps` into `out_dir`.

    Writes image_0/NNNNNN.png (or drive.mp4 with `video`), poses.txt (KITTI, T_wc of the
    camera, world = first camera frame), groundtruth.tum, times.txt, calib.txt, camera.yaml
    and metadata.json. The same `seed` gives the same files. `pitch_deg` tilts the camera
    down (constant), `shake_deg` adds smooth bumps in pitch (and half of it in roll).
    `speed_scale` multiplies the speeds (about 6-13 m/s) and the road's straights and radii:
    a faster road with the same turn rates (2.5: a highway drive).
    """
    _check(duration, fps, width, height, video)
    if not (-20 <= pitch_deg <= 20 and 0 <= shake_deg <= 5):
        raise ConfigError("pitch must be within +-20 degrees and shake within 0..5 degrees")
    if not (0.25 <= speed_scale <= 4 and math.isfinite(speed_scale)):
        raise ConfigError("the speed scale must be between 0.25 and 4")
    if not 0 <= seed < 2**32:
        raise ConfigError(f"the seed must be an integer in [0, 2^32), not {seed}")
    # Everything is written into a staging folder and replaces the earlier drive at the end.
    with open_output(out_dir, overwrite, names=SYNTH_OUTPUTS) as stage:
        res = _synthesize(stage, seed, duration, fps, width, height, video, hfov_deg,
                          cam_height, workers, noise_sigma, pitch_deg, shake_deg, speed_scale,
                          progress)
    final = Path(out_dir)
    res.files = {k: str(final / Path(v).relative_to(stage)) for k, v in res.files.items()}
    res.out_dir = final
    return res


@dataclass
class _World:
    """A drive with its scene and camera, ready to render."""

    drive: Drive
    scene: Scene
    cam: CameraModel
    renderer: Renderer | TiltedRenderer
    tilts: np.ndarray | None  # (N, 3, 3) camera tilt per frame, or None for a level camera
    out_poses: np.ndarray  # (N, 4, 4) T_wc written out, world = first camera frame
    world_from_level: np.ndarray  # (4, 4) the level frame in which the road is y = height


def _synthesize(out: Path, seed: int, duration: float, fps: float, width: int, height: int,
                video: bool, hfov_deg: float, cam_height: float, workers: int | None,
                noise_sigma: float, pitch_deg: float, shake_deg: float, speed_scale: float,
                progress: Callable[[int, int], None] | None) -> SynthResult:
    from dashvo.synth.writer import write_side_files

    t0 = time.perf_counter()
    w = _build_world(seed, duration, fps, width, height, hfov_deg, cam_height, noise_sigma,
                     pitch_deg, shake_deg, speed_scale)
    t1 = time.perf_counter()
    n = len(w.out_poses)
    n_workers = max(1, min(workers or (os.cpu_count() or 1), 8))
    folder = _render_all(out, w, n, fps, width, height, video, n_workers, progress)
    t2 = time.perf_counter()
    length = path_length(w.out_poses[:, :3, 3])
    meta = {
        "generator": "dashvo synth",
        "seed": seed,
        "frames": n,
        "fps": fps,
        "duration_s": float(w.drive.times[-1]),
        "width": width,
        "height": height,
        "hfov_deg": hfov_deg,
        "camera_height_m": cam_height,
        "camera_pitch_deg": pitch_deg,
        "camera_shake_deg": shake_deg,
        "speed_scale": speed_scale,
        **_drive_figures(w, cam_height, length),
        "output": "drive.mp4" if video else "image_0/",
        "scene_seconds": round(t1 - t0, 3),
        "render_seconds": round(t2 - t1, 3),
        "workers": n_workers,
    }
    files = write_side_files(out, w.drive.times, w.out_poses, w.cam, meta)
    files["video" if video else "images"] = str(out / "drive.mp4") if video else str(folder)
    return SynthResult(out, n, fps, length, t1 - t0, t2 - t1, files)


def _build_world(seed: int, duration: float, fps: float, width: int, height: int,
                 hfov_deg: float, cam_height: float, noise_sigma: float, pitch_deg: float,
                 shake_deg: float, speed_scale: float = 1.0) -> _World:
    """The drive, its scene (both from `seed`, in this order), camera, renderer and the
    poses written out (tilted by the pitch and shake when asked)."""
    from dashvo.synth.path import make_drive
    from dashvo.synth.render import Renderer
    from dashvo.synth.scene import build_scene
    from dashvo.synth.tilt import TiltedRenderer, camera_tilt, tilt_rotation

    rng = np.random.default_rng(seed)
    drive = make_drive(rng, duration, fps, height=cam_height, speed_scale=speed_scale)
    scene = build_scene(rng, drive.road)
    cam = CameraModel.from_fov(width, height, hfov_deg)
    cam.source = f"dashvo synth (seed {seed})"
    renderer: Renderer | TiltedRenderer
    if not (pitch_deg or shake_deg):
        renderer = Renderer(scene, cam.K, width, height, cam_height, noise_sigma)
        out_poses = drive.poses
        return _World(drive, scene, cam, renderer, None, out_poses,
                      out_poses[0] @ np.linalg.inv(drive.poses[0]))
    pitch, roll = camera_tilt(np.random.default_rng([seed, 1]), len(drive.times), fps,
                              pitch_deg, shake_deg)
    tilts = np.array([tilt_rotation(p, r) for p, r in zip(pitch, roll)])
    renderer = TiltedRenderer(scene, cam.K, width, height, cam_height,
                              float(np.abs(pitch).max()), float(np.abs(roll).max()),
                              noise_sigma)
    actual = drive.poses.copy()
    actual[:, :3, :3] = drive.poses[:, :3, :3] @ tilts
    out_poses = np.linalg.inv(actual[0]) @ actual  # world = first camera frame
    return _World(drive, scene, cam, renderer, tilts, out_poses, np.linalg.inv(actual[0]))


def _render_all(out: Path, w: _World, n: int, fps: float, width: int, height: int,
                video: bool, n_workers: int, progress: Callable[[int, int], None] | None
                ) -> Path | None:
    """Render the n frames (forked workers when there are several) into drive.mp4 or
    image_0/; returns the image folder (None for a video)."""
    from dashvo.synth.writer import VideoWriter

    chunk = max(8, min(64, n // (4 * n_workers) + 1))
    jobs = [(s, min(n, s + chunk)) for s in range(0, n, chunk)]
    folder = None
    vw = None
    if video:
        vw = VideoWriter(out / "drive.mp4", width, height, fps)
    else:
        folder = out / "image_0"
        folder.mkdir(exist_ok=True)
    _WORKER.update(renderer=w.renderer, poses=w.drive.poses, tilts=w.tilts)
    done = 0
    ok = False
    try:
        tasks = [(a, b, None if folder is None else str(folder)) for a, b in jobs]
        if n_workers > 1 and "fork" in mp.get_all_start_methods():
            with mp.get_context("fork").Pool(n_workers, initializer=_ignore_sigint) as pool:
                for res in pool.imap(_render_chunk, tasks):
                    done = _consume(res, vw, done, n, progress)
        else:
            for task in tasks:
                done = _consume(_render_chunk(task), vw, done, n, progress)
        ok = True
    finally:
        _WORKER.clear()
        if vw is not None:
            vw.close(ok)
    return folder


def _drive_figures(w: _World, cam_height: float, length: float) -> dict:
    """The metadata that describes the drive: ground plane, world frame, length, speeds,
    lane offset and the scene's surfaces."""
    wfl = w.world_from_level
    n_ground = wfl[:3, :3] @ np.array([0.0, 1.0, 0.0])
    d_ground = cam_height + float(n_ground @ wfl[:3, 3])
    drive, scene = w.drive, w.scene
    return {
        "ground_plane_world": {"normal": n_ground.round(12).tolist(),
                               "offset": round(d_ground, 12),
                               "meaning": "normal . X = offset for ground points X (world "
                                          "frame); the normal points down"},
        "world_frame": "first camera frame (x right, y down, z forward)",
        "world_from_level": wfl.round(12).tolist(),
        "path_length_m": round(length, 3),
        "speed_mps": {"min": round(float(drive.speeds.min()), 3),
                      "max": round(float(drive.speeds.max()), 3),
                      "mean": round(float(drive.speeds.mean()), 3)},
        "lane_offset_m": drive.lane_offset,
        "surfaces": {"walls": len(scene.walls), "bands": scene.band_names},
        "ground_texel_m": scene.ground_texel,
    }


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the parent, which stops the pool (no traceback per worker)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _consume(res, vw, done: int, n: int, progress) -> int:
    if isinstance(res, int):
        done += res
    else:
        for img in res:
            vw.write(img)
        done += len(res)
    if progress is not None:
        progress(done, n)
    return done
