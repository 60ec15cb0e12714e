"""Stream grayscale frames with timestamps from videos, image folders and KITTI sequences.

Frames are decoded (or read) on a thread of their own, a few frames ahead of the pipeline
(`prefetch`), and a video's grey frame at the processing size is made by libswscale straight
from the decoder's YUV planes: the full-size RGB image never exists. Nothing here holds more
than the `prefetch` queue of frames: a one-hour video runs in bounded memory.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from dashvo.camera.io import read_kitti_calib
from dashvo.camera.model import CameraModel
from dashvo.errors import InputError
from dashvo.input.prefetch import prefetch
from dashvo.validate import check_times

VIDEO_SUFFIXES = {".mp4", ".mov", ".avi", ".mkv", ".m4v", ".webm", ".mts", ".ts", ".lrv", ".360"}
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm"}
KITTI_FPS = 10.0
# decoded frame counts may fall short of the container's by this fraction (edit lists, B-frames)
TRUNCATION_SLACK = 0.02
PREFETCH_FRAMES = 4  # frames decoded ahead of the pipeline (0: decode on the caller's thread)


def cpu_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


@dataclass
class Frame:
    """One frame: `index` in the input, `time` in seconds, `image` (H, W) uint8 grayscale."""

    index: int
    time: float
    image: np.ndarray


@dataclass(frozen=True)
class Display:
    """How a player shows a video's stored frames: turned by `turns` quarter turns
    (counter-clockwise, the container's display matrix: a phone held upright or upside down
    records its frames turned) with pixels `pixel_aspect` times as wide as they are high (the
    stream's sample aspect ratio: anamorphic 1440x1080 is shown 1920x1080)."""

    turns: int = 0  # 0-3
    pixel_aspect: Fraction = Fraction(1)


def stream_display(stream: Any, rotation_of: Any = None, square_pixels: bool = True
                   ) -> Display:
    """The `Display` of a PyAV video `stream`: its rotation read from the first frame of the
    container `rotation_of` (None: not read, the frames are not turned) and, with
    `square_pixels`, its sample aspect ratio."""
    turns = 0
    if rotation_of is not None:
        turns = quarter_turns(first_frame_rotation(rotation_of, rotation_of.streams.video[0]))
    sar = (stream.sample_aspect_ratio or stream.codec_context.sample_aspect_ratio
           if square_pixels else None)
    aspect = Fraction(sar) if sar and sar > 0 else Fraction(1)
    if not Fraction(1, 8) <= aspect <= 8:  # not a pixel shape: a broken header
        aspect = Fraction(1)
    return Display(turns, aspect)


def quarter_turns(rotation_deg: float) -> int:
    """Quarter turns (0-3, counter-clockwise as shown) nearest a display rotation in degrees,
    counter-clockwise (PyAV's `VideoFrame.rotation`, libavutil's display matrix: a phone held
    upright or upside down records its frames sideways and says so there)."""
    return int(round(rotation_deg / 90.0)) % 4


def upright_axes(turns: int) -> np.ndarray:
    """(3, 3) rotation from the stored frames' camera axes to the upright frames' (x right,
    y down, z forward) after `turns` quarter turns counter-clockwise (`np.rot90`): a point X
    of the stored camera is `M @ X` to the upright one (a quarter turn: x' = y, y' = -x)."""
    quarter = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    return np.linalg.matrix_power(quarter, turns % 4)


def processing_size(width: int, height: int, max_width: int) -> tuple[int, int]:
    """The (width, height) frames are processed at: downscaled to `max_width`, never upscaled."""
    if width <= max_width:
        return width, height
    scale = max_width / width
    return max_width, max(2, int(round(height * scale / 2)) * 2)


class FrameSource:
    """Base of the frame sources. Iterate it for `Frame`s at the processing size."""

    kind = "frames"

    def __init__(self, path: Path, width: int, height: int, max_width: int,
                 prefetch_frames: int = PREFETCH_FRAMES, display: Display = Display()):
        self.path = path
        self.prefetch_frames = prefetch_frames
        # frames of the stored (width, height) are shown as `display` says: width and height
        # are the frame as shown (upright, square pixels), what a camera file refers to
        self.display = display
        self.stored_size = (width, height)
        if display.pixel_aspect != 1:
            width = max(2, int(round(width * display.pixel_aspect / 2)) * 2)
        if self.turns % 2:
            width, height = height, width
        self.width, self.height = width, height
        self.out_width, self.out_height = processing_size(width, height, max_width)
        # a decoder scales the frame as stored (libswscale); `upright` turns it after
        self.decode_size = ((self.out_height, self.out_width) if self.turns % 2
                            else (self.out_width, self.out_height))
        self.camera: CameraModel | None = None  # a camera that comes with the input (KITTI)
        self.ground_truth: Path | None = None  # poses.txt that comes with a KITTI sequence
        self.truncated = False  # set when decoding stopped early at damaged data
        self.decoded: int | None = None  # frames decoded, once the whole input was read

    @property
    def frame_count(self) -> int | None:
        """Number of frames if known in advance (for progress bars), else None."""
        return None

    @property
    def fps(self) -> float | None:
        return None

    def __iter__(self) -> Iterator[Frame]:
        """The frames, read `prefetch_frames` ahead on their own thread (when > 0)."""
        if self.prefetch_frames > 0:
            return prefetch(self._read, self.prefetch_frames)
        return self._read()

    def _read(self) -> Iterator[Frame]:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def turns(self) -> int:
        """Quarter turns (0-3, counter-clockwise) that bring the stored frames upright."""
        return self.display.turns

    def upright(self, image: np.ndarray) -> np.ndarray:
        """A decoded (H, W) frame as stored, turned upright and contiguous."""
        return np.ascontiguousarray(np.rot90(image, self.turns) if self.turns else image)

    @property
    def duration_s(self) -> float | None:
        """The duration the container announces, if it does."""
        return None

    def truncation_note(self) -> str | None:
        """A warning when fewer frames were decoded than the container announced."""
        if not self.truncated:
            return None
        n, total = self.decoded, self.frame_count
        of = f" of the {total} it announces" if total else ""
        dur = f" ({self.duration_s:.1f} s)" if self.duration_s else ""
        return (f"{self.path} is truncated or damaged: decoded {n} frames{of}{dur}; the "
                "trajectory covers only those")

    def describe(self) -> dict:
        d = {
            "path": str(self.path),
            "kind": self.kind,
            "width": self.width,
            "height": self.height,
            "processed_width": self.out_width,
            "processed_height": self.out_height,
            "fps": self.fps,
            "frame_count": self.frame_count,
        }
        if self.turns or self.display.pixel_aspect != 1:
            d |= {"stored_width": self.stored_size[0], "stored_height": self.stored_size[1]}
        if self.turns:
            d["rotation_deg"] = 90 * self.turns
        if self.display.pixel_aspect != 1:
            d["pixel_aspect"] = str(self.display.pixel_aspect)
        if self.truncated:
            d |= {"truncated": True, "decoded_frames": self.decoded,
                  "announced_duration_s": self.duration_s}
        return d


class VideoSource(FrameSource):
    """A video file decoded by PyAV; times are the container's presentation times. As a
    player shows them: with `autorotate` the frames are turned upright by the rotation the
    container's display matrix gives, to the nearest quarter turn (its flips are not
    applied), and with `square_pixels` scaled to square pixels by the stream's sample aspect
    ratio; `width` and `height` are then the frame as shown, the size a camera file made from
    the same video refers to."""

    kind = "video"

    def __init__(self, path: Path, max_width: int, prefetch_frames: int = PREFETCH_FRAMES,
                 codec_threads: int = 0, autorotate: bool = True, square_pixels: bool = True):
        import av

        self._av = av
        try:
            container = av.open(str(path))
        except (av.error.InvalidDataError, av.error.FFmpegError, UnicodeDecodeError) as exc:
            raise InputError(f"{path} is not a readable video file") from exc
        with container:
            if not container.streams.video:
                raise InputError(f"{path} has no video stream")
            stream = container.streams.video[0]
            width, height = stream.codec_context.width, stream.codec_context.height
            self._frames = int(stream.frames) or None
            rate = stream.average_rate or stream.guessed_rate
            self._fps = float(rate) if rate else None
            self._duration = None
            if stream.duration and stream.time_base:
                self._duration = float(stream.duration * stream.time_base)
            elif container.duration:
                self._duration = container.duration / 1e6  # av.time_base: microseconds
            if not self._frames and self._duration and self._fps:
                self._frames = int(round(self._duration * self._fps))
            display = stream_display(stream, container if autorotate else None,
                                     square_pixels)
        if not width or not height:
            raise InputError(f"{path}: the video stream has no frame size")
        super().__init__(path, width, height, max_width, prefetch_frames, display)
        # libav's own decoding threads (frame and slice threading): one per core. FFmpeg's
        # default, one more, held 38 MB more decoding 4K HEVC here and was no faster with the
        # pipeline busy on the same cores (bench/decode.py, bench/throughput.py).
        self.codec_threads = codec_threads or cpu_cores()
        self.codec_thread_type = "AUTO"  # frame and slice threading, as the codec allows

    @property
    def frame_count(self) -> int | None:
        return self._frames

    @property
    def fps(self) -> float | None:
        return self._fps

    @property
    def duration_s(self) -> float | None:
        return self._duration

    def _read(self) -> Iterator[Frame]:
        av = self._av
        try:
            container = av.open(str(self.path))
        except av.error.FFmpegError as exc:
            raise InputError(f"{self.path} is not a readable video file") from exc
        with container:
            stream = container.streams.video[0]
            stream.thread_type = self.codec_thread_type
            stream.thread_count = self.codec_threads
            t0 = None
            index = 0
            try:
                for frame in container.decode(stream):
                    t = frame.time
                    if t is None:
                        t = index / (self._fps or 30.0)
                    if t0 is None:
                        t0 = t
                    # libswscale: grey at the processing size in one pass, from the YUV planes
                    image = frame.to_ndarray(
                        format="gray", width=self.decode_size[0],
                        height=self.decode_size[1], interpolation="AREA",
                    )
                    yield Frame(index, float(t - t0), self.upright(image))
                    index += 1
            except av.error.FFmpegError as exc:
                if index == 0:
                    raise InputError(f"{self.path}: no frame could be decoded ({exc})") from exc
                self.truncated = True  # a damaged tail: stop at the last good frame
            self.decoded = index
            if self._frames and index < self._frames - max(2, TRUNCATION_SLACK * self._frames):
                self.truncated = True  # the data ends before the frames the index announces


def first_frame_rotation(container: Any, stream: Any) -> float:
    """The display rotation (deg, counter-clockwise) of the first frame of `stream` that
    decodes; 0 when none does here (the frames' own reading then says why)."""
    import av

    try:
        for frame in container.decode(stream):
            return float(getattr(frame, "rotation", 0.0))  # an older PyAV has none
    except (av.error.FFmpegError, ValueError):
        pass
    return 0.0


def _read_times(path: Path, n: int) -> np.ndarray:
    try:
        times = np.loadtxt(path, ndmin=1, usecols=0)
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: timestamps must be one number per line") from exc
    if len(times) < n:
        raise InputError(f"{path} has {len(times)} timestamps for {n} images")
    check_times(str(path), times[:n], InputError)
    # Kept as given, so trajectories carry the dataset's own clock (TUM/EuRoC ground truth).
    return times[:n]


def _natural_key(p: Path) -> list:
    return [int(s) if s.isdigit() else s for s in re.split(r"(\d+)", p.name)]


class ImageFolderSource(FrameSource):
    """Images in a folder, in name order, timed by `times.txt` or a frame rate."""

    kind = "images"

    def __init__(self, folder: Path, max_width: int, fps: float | None = None,
                 times_file: Path | None = None, default_fps: float | None = None,
                 prefetch_frames: int = PREFETCH_FRAMES):
        files = sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES),
                       key=_natural_key)
        if not files:
            raise InputError(f"{folder} holds no images ({', '.join(sorted(IMAGE_SUFFIXES))})")
        first = cv2.imread(str(files[0]), cv2.IMREAD_GRAYSCALE)
        if first is None:
            raise InputError(f"{files[0]} is not a readable image")
        super().__init__(folder, first.shape[1], first.shape[0], max_width, prefetch_frames)
        self.files = files
        if times_file is None and (folder / "times.txt").is_file():
            times_file = folder / "times.txt"
        if times_file is not None and fps is None:
            self.times = _read_times(times_file, len(files))
            self.time_source = str(times_file)
            self._fps = (len(files) - 1) / self.times[-1] if len(files) > 1 else None
        else:
            rate = fps or default_fps
            if rate is None:
                raise InputError(f"{folder}: give the frame rate with --fps or a times.txt")
            if rate <= 0:
                raise InputError("--fps must be positive")
            self.times = np.arange(len(files)) / rate
            self.time_source = f"{rate:g} fps"
            self._fps = rate

    @property
    def frame_count(self) -> int:
        return len(self.files)

    @property
    def fps(self) -> float | None:
        return self._fps

    def _read(self) -> Iterator[Frame]:
        size = (self.out_width, self.out_height)
        for i, f in enumerate(self.files):
            img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise InputError(f"{f} is not a readable image")
            if (img.shape[1], img.shape[0]) != (self.width, self.height):
                raise InputError(
                    f"{f} is {img.shape[1]}x{img.shape[0]}, the first image is "
                    f"{self.width}x{self.height}"
                )
            if size != (self.width, self.height):
                img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
            yield Frame(i, float(self.times[i]), img)


class KittiSource(ImageFolderSource):
    """A KITTI odometry sequence: image_0/ (or image_2/), calib.txt, times.txt, poses.txt."""

    kind = "kitti"

    def __init__(self, folder: Path, max_width: int, fps: float | None = None,
                 prefetch_frames: int = PREFETCH_FRAMES):
        images = next((folder / d for d in ("image_0", "image_2") if (folder / d).is_dir()), None)
        if images is None:
            raise InputError(f"{folder} is not a KITTI sequence (no image_0/ or image_2/)")
        times = folder / "times.txt" if (folder / "times.txt").is_file() else None
        super().__init__(images, max_width, fps=fps, times_file=times, default_fps=KITTI_FPS,
                         prefetch_frames=prefetch_frames)
        self.path = folder
        if times is None and fps is None:
            self.time_source = f"KITTI default {KITTI_FPS:g} Hz (no times.txt)"
        calib = folder / "calib.txt"
        if calib.is_file():
            cam_key = "P0" if images.name == "image_0" else "P2"
            self.camera = read_kitti_calib(calib, (self.width, self.height), cam_key)
        poses = folder / "poses.txt"
        if poses.is_file():
            self.ground_truth = poses
