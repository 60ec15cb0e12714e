"""Fuzz targets: bytes in, and either a result or a DashvoError out; anything else is a crash.

Each target takes the raw bytes a user could hand dashvo (a raw GPMF file, a trajectory file,
a GPS track, a camera file) and runs the reader on them. Used by bench/fuzz.py (atheris,
coverage-guided) and by tests/test_fuzz_targets.py (a bounded random-mutation run).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from dashvo.errors import DashvoError

# a tmpfs where there is one: the file readers take paths, and a write per input is cheap there
_TMP = Path("/dev/shm") if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None


def _with_file(data: bytes, suffix: str, read: Callable[[Path], object]) -> None:
    fd, name = tempfile.mkstemp(suffix=suffix, dir=_TMP)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        read(Path(name))
    except DashvoError:
        pass
    finally:
        os.unlink(name)


def gpmf(data: bytes) -> None:
    """A raw GPMF file: payloads, every stream decoded, the GPS track, the summary."""
    from dashvo.telemetry.gps import track_from_telemetry
    from dashvo.telemetry.report import telemetry_summary
    from dashvo.telemetry.source import read_raw_payloads
    from dashvo.telemetry.streams import assemble

    try:
        payloads = read_raw_payloads(data, [], "fuzz")
        if not payloads:
            return
        tel = assemble(payloads, "fuzz", keys="all")
        try:
            track = track_from_telemetry(tel)
        except DashvoError:
            track = None
        telemetry_summary(tel, track, None)
    except DashvoError:
        pass


def trajectory(data: bytes) -> None:
    """A trajectory file in every format dashvo reads, and a times file."""
    from dashvo.trajectory.readers import FORMATS, read_times, read_trajectory

    def read(p: Path) -> None:
        for fmt in (None, *FORMATS):
            try:
                read_trajectory(p, fmt, fps=10.0)
            except DashvoError:
                pass
        read_times(p)

    _with_file(data, ".txt", read)


def gps(data: bytes) -> None:
    """A GPS track as CSV and as GPX."""
    from dashvo.telemetry.gpx import load_gps_track

    _with_file(data, ".csv", load_gps_track)
    _with_file(data, ".gpx", load_gps_track)


def camera(data: bytes) -> None:
    """A camera file (OpenCV YAML/JSON, ROS YAML, KITTI calib.txt)."""
    from dashvo.camera.io import read_camera

    _with_file(data, ".yaml", lambda p: read_camera(p, (640, 480)))


def mp4settings(data: bytes) -> None:
    """An MP4's boxes, for the recording settings in moov/udta/GPMF (`dashvo run`'s camera
    guess, `dashvo telemetry`): None or settings, never an exception; and the box's contents
    parsed on their own (settings, None or a FormatError)."""
    from dashvo.telemetry.settings import parse_settings, read_gopro_settings

    _with_file(data, ".mp4", read_gopro_settings)
    try:
        parse_settings(data)
    except DashvoError:
        pass


TARGETS: dict[str, Callable[[bytes], None]] = {
    "gpmf": gpmf, "trajectory": trajectory, "gps": gps, "camera": camera,
    "mp4settings": mp4settings,
}
