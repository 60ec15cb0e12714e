"""Seed inputs for the fuzz targets: small built-in examples, plus files from the data folder."""

from __future__ import annotations

import os
import struct
from pathlib import Path

MAX_SEED_BYTES = 32768

BUILTIN: dict[str, list[bytes]] = {
    "trajectory": [
        b"0.0 0 0 0 0 0 0 1\n0.1 0.1 0 0.5 0 0 0 1\n0.2 0.2 0 1.0 0 0.01 0 1\n",
        b"1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0.1 0 1 0 0 0 0 1 1\n",
        b"0 1 0 0 0 0 1 0 0 0 0 1 0\n1 1 0 0 0 0 1 0 0 0 0 1 1\n",
        b"#timestamp,p_RS_R_x,p_RS_R_y,p_RS_R_z,q_RS_w,q_RS_x,q_RS_y,q_RS_z\n"
        b"1000000000,0,0,0,1,0,0,0\n1100000000,0.1,0,0,1,0,0,0\n",
        b"frame,time,x,y,z,qx,qy,qz,qw,tracked\n0,0.0,0,0,0,0,0,0,1,10\n1,0.1,0,0,1,0,0,0,1,9\n",
    ],
    "gps": [
        b"t_s,lat,lon,alt_m,speed2d_mps\n0.0,48.1,11.5,520,1.0\n1.0,48.10001,11.50001,520,1.1\n",
        b"time,latitude,longitude\n2020-01-01T00:00:00Z,10,20\n2020-01-01T00:00:01Z,10.00001,20\n",
        b'<?xml version="1.0"?><gpx version="1.1" xmlns="http://www.topografix.com/GPX/1/1">'
        b'<trk><trkseg><trkpt lat="48.1" lon="11.5"><ele>500</ele>'
        b"<time>2020-01-01T00:00:00Z</time></trkpt>"
        b'<trkpt lat="48.10001" lon="11.5"><time>2020-01-01T00:00:01Z</time></trkpt>'
        b"</trkseg></trk></gpx>\n",
    ],
    "camera": [
        b"%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n"
        b"   rows: 3\n   cols: 3\n   dt: d\n"
        b"   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]\n"
        b"distortion_coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n"
        b"   data: [ 0.1, -0.2, 0., 0., 0. ]\n",
        b"image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
        b"  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\ndistortion_model: plumb_bob\n"
        b"distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0, 0, 0, 0, 0]\n",
        b'{"image_width": 640, "image_height": 480, "camera_matrix": {"type_id": "opencv-matrix",'
        b' "rows": 3, "cols": 3, "dt": "d", "data": [500, 0, 320, 0, 500, 240, 0, 0, 1]}}\n',
        b"P0: 500 0 320 0 0 500 240 0 0 0 1 0\nP1: 500 0 320 -100 0 500 240 0 0 0 1 0\n",
    ],
    "gpmf": [],
    "mp4settings": [],
}

# files of the shared data folder used as seeds (those present), per target
DATA_FILES: dict[str, list[str]] = {
    "gpmf": ["gopro/hero5.raw", "gopro/hero6.raw", "gopro/hero6+ble.raw", "gopro/Fusion.raw",
             "gopro/karma.raw", "gpmf_streams/hero11.bin", "gpmf_streams/hero13.bin"],
    "trajectory": ["trajectories/evo/freiburg1_xyz-ORB_kf_mono.txt",
                   "trajectories/evo/fr2_desk_ORB.txt", "trajectories/evo/KITTI_00_gt.txt",
                   "trajectories/evo/V102_groundtruth.csv"],
    "gps": ["gpmf_streams/hero05.csv", "gpmf_streams/hero05.gpx"],
    "camera": ["kitti/snippet_a/calib.txt"],
    "mp4settings": ["gopro/telemetry_raw/mp4header.raw"],
}


def _box(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I4s", 8 + len(body), kind) + body


def _settings_mp4(gpmf: bytes) -> bytes:
    """A small MP4 whose moov holds `gpmf` as its udta/GPMF box, after an mdat."""
    return (_box(b"ftyp", b"isom\0\0\0\0") + _box(b"mdat", b"\0" * 64)
            + _box(b"moov", _box(b"mvhd", b"\0" * 100) + _box(b"udta", _box(b"GPMF", gpmf))))


_ZFOV = b"ZFOVf\x04\x00\x01" + struct.pack(">f", 137.4)
_SETTINGS = (b"DEVC\0\x01\x00\x44" + b"DVNMc\x01\x00\x0fGlobal Settings\0"
             + b"MINFc\x01\x00\x09GoPro Max\0\0\0" + b"VFOVc\x01\x00\x01W\0\0\0" + _ZFOV)
BUILTIN["mp4settings"] = [_settings_mp4(_SETTINGS), _SETTINGS]


def data_folder() -> Path | None:
    """DASHVO_DATA, else ../shared/data beside the repository, if it exists."""
    env = os.environ.get("DASHVO_DATA")
    here = Path(__file__).resolve().parents[3] / "shared" / "data"
    for p in (Path(env) if env else None, here):
        if p is not None and p.is_dir():
            return p
    return None


def seeds(target: str) -> list[bytes]:
    """The built-in seeds of `target` and the first MAX_SEED_BYTES of its data files."""
    out = list(BUILTIN[target])
    root = data_folder()
    if root is not None:
        for rel in DATA_FILES[target]:
            p = root / rel
            if p.is_file():
                with p.open("rb") as f:
                    out.append(f.read(MAX_SEED_BYTES))
                if target == "mp4settings":  # a settings box's contents: also in an MP4
                    out.append(_settings_mp4(out[-1]))
    return out
