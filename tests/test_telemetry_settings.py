"""The lens settings a GoPro writes into its MP4, and the camera a run guesses from them."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from dashvo.camera.model import CameraModel
from dashvo.telemetry.settings import LensMode, parse_settings, read_gopro_settings

MAX = "gopro/max-heromode.mp4"


def _klv(key: bytes, typ: bytes, data: bytes, size: int | None = None) -> bytes:
    size = len(data) if size is None else size
    body = data + b"\0" * (-len(data) % 4)
    return key + typ + bytes([size]) + struct.pack(">H", len(data) // size) + body


def _device(*items: bytes) -> bytes:
    inner = b"".join(items)
    return b"DEVC" + b"\0\x01" + struct.pack(">H", len(inner)) + inner


def _box(kind: bytes, body: bytes, large: bool = False) -> bytes:
    if large:
        return struct.pack(">I4sQ", 1, kind, 16 + len(body)) + body
    return struct.pack(">I4s", 8 + len(body), kind) + body


def _settings(lens: bytes = b"L", fov: float | None = 92.5, name: bytes = b"Global Settings"
              ) -> bytes:
    items = [_klv(b"DVNM", b"c", name, 1), _klv(b"MINF", b"c", b"HERO12 Black\0\0", 1),
             _klv(b"VFOV", b"c", lens, 1), _klv(b"EISE", b"c", b"N", 1)]
    if fov is not None:
        items.append(_klv(b"ZFOV", b"f", struct.pack(">f", fov)))
    return _device(*items) + b" " * 64  # GoPro pads the box with spaces


def _mp4(tmp_path, gpmf: bytes, name="clip.mp4", large_mdat=True):
    moov = _box(b"moov", _box(b"mvhd", b"\0" * 100) + _box(b"udta", _box(b"FIRM", b"H22")
                                                             + _box(b"GPMF", gpmf)))
    path = tmp_path / name
    path.write_bytes(_box(b"ftyp", b"isom\0\0\0\0") + _box(b"mdat", b"\0" * 5000, large_mdat)
                     + moov)
    return path


def test_reads_the_gopro_max_settings(data_dir):
    s = read_gopro_settings(data_dir / MAX)
    assert s is not None
    assert (s.model, s.lens, s.stabilised) == ("GoPro Max", LensMode.WIDE, True)
    assert s.diagonal_fov_deg == pytest.approx(137.39, abs=0.01)
    assert s.describe() == "GoPro Max, wide lens, 137.4 deg diagonal"


def test_reads_hero7_settings_kept_in_a_stream(data_dir):
    """HERO7 names the device "Video Global Settings" and records no ZFOV."""
    s = parse_settings((data_dir / "gopro/telemetry_raw/mp4header.raw").read_bytes())
    assert s is not None
    assert (s.model, s.lens, s.diagonal_fov_deg) == ("HERO7 Black", LensMode.WIDE, None)


def test_finds_the_box_behind_a_64_bit_mdat(tmp_path):
    s = read_gopro_settings(_mp4(tmp_path, _settings()))
    assert s is not None
    assert (s.model, s.lens, s.stabilised) == ("HERO12 Black", LensMode.LINEAR, False)
    assert s.diagonal_fov_deg == pytest.approx(92.5)
    assert not s.lens.fisheye and LensMode.SUPERVIEW.fisheye
    assert LensMode.HYPERVIEW.stretched and not LensMode.WIDE.stretched


def test_files_without_settings_give_none(tmp_path, data_dir):
    assert read_gopro_settings(data_dir / "dashcam/solidWhiteRight.mp4") is None
    assert read_gopro_settings(data_dir / "gopro/karma.mp4") is None  # HERO5: no GPMF box
    assert read_gopro_settings(tmp_path / "missing.mp4") is None
    assert read_gopro_settings(tmp_path) is None
    other = _mp4(tmp_path, _settings(name=b"Highlights"), "other.mp4")
    assert read_gopro_settings(other) is None
    bad = _mp4(tmp_path, b"DEVC\0\x01\xff\xffshort", "bad.mp4")
    assert read_gopro_settings(bad) is None
    good = _mp4(tmp_path, _settings(), "cut.mp4").read_bytes()
    cut = tmp_path / "truncated.mp4"
    cut.write_bytes(good[: len(good) - 40])  # the moov box runs past the end
    assert read_gopro_settings(cut) is None


def _run_camera(tmp_path, video, *args):
    from dashvo.cli.main import main

    out = tmp_path / "out"
    assert main(["run", str(video), "--out", str(out), "-q", "--max-frames", "40", *args]) == 0
    return json.loads((out / "summary.json").read_text())["camera"]


def test_a_run_of_gopro_footage_takes_the_camera_from_its_lens(tmp_path, data_dir):
    cam = _run_camera(tmp_path, data_dir / MAX)
    assert cam["model"] == "fisheye" and cam["is_guess"]
    assert "GoPro Max, wide lens, 137.4 deg diagonal" in cam["source"]
    expected = CameraModel.from_diagonal_fov(848, 480, 137.388, True, "")
    scale = cam["width"] / 848
    assert cam["fx"] == pytest.approx(expected.fx * scale, rel=1e-4)
    assert np.allclose(cam["distortion"], 0.0)
    given = _run_camera(tmp_path / "fov", data_dir / MAX, "--fov", "90")
    assert given["model"] == "pinhole" and given["hfov_deg"] == pytest.approx(90.0, abs=0.01)
    # the run writes the camera it assumed; given back, it is the same camera and run
    from dashvo.camera.io import read_camera

    written = read_camera(tmp_path / "out" / "camera.yaml")
    assert written.model == "fisheye" and written.fx == pytest.approx(cam["fx"])
    again = _run_camera(tmp_path / "again", data_dir / MAX, "--camera",
                        str(tmp_path / "out" / "camera.yaml"))
    assert again["fx"] == pytest.approx(cam["fx"]) and again["model"] == "fisheye"
    assert again["source"].endswith("camera.yaml") and not again["is_guess"]
    assert ((tmp_path / "again" / "out" / "trajectory.tum").read_bytes()
            == (tmp_path / "out" / "trajectory.tum").read_bytes())


def test_the_lens_camera_turns_the_walk_as_the_camera_did(data_dir, tmp_path):
    """The equidistant fisheye of the MAX's 137.4 deg diagonal keeps the heading within
    0.2 deg RMS of the camera's own orientation (CORI x IORI), where the 90 deg pinhole
    guess is 1.1 deg off: a pinhole misplaces the wide lens's edges, and with them the
    rotations. The path stays near the GPS track; the speed follows the GPS speed weakly
    (r 0.25-0.48 over seeds 0-4: README)."""
    from dashvo.cli.main import main

    runs = {}
    for name, extra in (("lens", []), ("pinhole", ["--fov", "90"])):
        out = tmp_path / name
        assert main(["run", str(data_dir / MAX), "--out", str(out), "-q", "--gps", "auto",
                     *extra]) == 0
        runs[name] = json.loads((out / "summary.json").read_text())
    heading = {k: s["rotation_check"]["heading_error_rms_deg"] for k, s in runs.items()}
    assert heading["lens"] < 0.2 and heading["pinhole"] > 0.8, heading
    gps = runs["lens"]["gps"]
    assert gps["rms_m"] < 0.3 and gps["speed_corr"] > 0.3 and gps["n_speed"] > 250


def _with_settings(video, gpmf: bytes) -> None:
    """Put a `udta/GPMF` box at the end of `video`'s moov (which must come after its mdat, as
    PyAV writes it, so no sample offset moves)."""
    data = bytearray(video.read_bytes())
    off = 0
    while off < len(data):
        size, kind = struct.unpack(">I4s", data[off:off + 8])
        if kind == b"moov":
            break
        off += size
    assert kind == b"moov" and off + size == len(data)
    extra = _box(b"udta", _box(b"GPMF", gpmf))
    data[off:off + 4] = struct.pack(">I", size + len(extra))
    video.write_bytes(bytes(data) + extra)


@pytest.fixture
def clip(tmp_path, data_dir):
    import cv2
    from conftest import write_grey_clip

    files = sorted((data_dir / "kitti/snippet_a/image_0").glob("*.png"))[:12]
    frames = [cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)[:, :1200] for f in files]
    path = tmp_path / "clip.mp4"
    write_grey_clip(path, frames)
    return path


def _camera_of(tmp_path, video, name):
    from dashvo.cli.main import main

    out = tmp_path / name
    assert main(["run", str(video), "--out", str(out), "-q"]) == 0
    return json.loads((out / "summary.json").read_text())["camera"]


def test_a_linear_lens_is_a_pinhole_of_its_diagonal(tmp_path, clip):
    plain = _camera_of(tmp_path, clip, "plain")
    assert plain["model"] == "pinhole" and plain["hfov_deg"] == pytest.approx(70.0, abs=0.01)
    _with_settings(clip, _settings(lens=b"L", fov=92.5))
    assert read_gopro_settings(clip).lens is LensMode.LINEAR
    cam = _camera_of(tmp_path, clip, "linear")
    assert cam["model"] == "pinhole" and "HERO12 Black, linear lens, 92.5 deg" in cam["source"]
    w, h = cam["width"], cam["height"]
    half = np.degrees(np.arctan(np.hypot(w, h) / 2 / cam["fx"]))
    assert 2 * half == pytest.approx(92.5, abs=0.3)  # the processing size's pixel centres


def test_a_wide_lens_without_a_field_of_view_keeps_the_guess_and_says_why(tmp_path, clip):
    _with_settings(clip, _settings(lens=b"W", fov=None))
    cam = _camera_of(tmp_path, clip, "wide")
    assert cam["model"] == "pinhole" and cam["hfov_deg"] == pytest.approx(70.0, abs=0.01)
    assert "wide lens but no field of view" in cam["source"]
    assert "dashvo calibrate --model fisheye" in cam["source"]


def test_a_superview_lens_is_a_fisheye_that_says_its_sides_are_stretched(tmp_path, clip):
    _with_settings(clip, _settings(lens=b"S", fov=150.0))
    cam = _camera_of(tmp_path, clip, "superview")
    assert cam["model"] == "fisheye" and "superview lens, 150.0 deg" in cam["source"]
    assert "stretches the sides" in cam["source"]
