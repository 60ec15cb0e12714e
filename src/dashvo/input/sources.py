"""One entry for every kind of input: files, folders, capture devices and stream URLs."""

from __future__ import annotations

from pathlib import Path

from dashvo.errors import InputError
from dashvo.input.frames import (
    IMAGE_SUFFIXES,
    PREFETCH_FRAMES,
    FrameSource,
    ImageFolderSource,
    KittiSource,
    VideoSource,
)
from dashvo.input.live import LiveKind, LiveSource, live_kind


def open_source(path: str | Path, max_width: int = 800, fps: float | None = None,
                prefetch_frames: int = PREFETCH_FRAMES, realtime: bool = False,
                autorotate: bool = True, square_pixels: bool = True) -> FrameSource:
    """Open a video file, image folder, KITTI sequence folder, capture device or stream URL
    for streaming; frames are read `prefetch_frames` ahead on a thread of their own (0: on the
    caller's thread). `realtime`: a live source drops the frames the pipeline has no time for
    (see `dashvo.input.live`). `autorotate`: a video file's frames are turned upright by its
    display rotation (`VideoSource`; a capture device's or stream's are not);
    `square_pixels`: a video's frames are scaled to square pixels by its sample aspect
    ratio."""
    kind = live_kind(path)
    if kind is not None:
        return LiveSource(str(path), max_width, realtime, kind, square_pixels=square_pixels)
    p = Path(path)
    if realtime and p.is_file() and p.suffix.lower() not in IMAGE_SUFFIXES:
        return LiveSource(str(p), max_width, realtime, LiveKind.FILE, autorotate,
                          square_pixels)
    if not p.exists():
        raise InputError(f"{p} not found")
    if p.is_dir():
        if (p / "image_0").is_dir() or (p / "image_2").is_dir():
            return KittiSource(p, max_width, fps, prefetch_frames)
        return ImageFolderSource(p, max_width, fps, prefetch_frames=prefetch_frames)
    if p.suffix.lower() in IMAGE_SUFFIXES:
        raise InputError(f"{p} is a single image; give the folder that holds the sequence")
    return VideoSource(p, max_width, prefetch_frames, autorotate=autorotate,
                       square_pixels=square_pixels)
