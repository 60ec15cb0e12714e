"""The options every run takes, as flags: `dashvo run` and `dashvo batch` (for each of its
runs) share them, with the ranges of dashvo.options (checked once, the same everywhere)."""

from __future__ import annotations

import argparse

from dashvo.options import OPTION_RANGES, FuseMode, ImuMode, Speedometry
from dashvo.validate import flag_of


def add_run_options(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """--camera, --fov, --fps, --config, --preset, --max-frames, --camera-height,
    --camera-pitch, --speedometry, --gps, --fuse and --imu (the fields of RunOptions they
    fill)."""
    p.add_argument("--camera", metavar="FILE",
                   help="camera file: OpenCV YAML/JSON, ROS camera_info YAML or KITTI calib.txt")
    p.add_argument("--fov", type=flag_of(OPTION_RANGES["fov"]), metavar="DEG",
                   help="horizontal field of view for a guessed camera when there is no camera "
                        "file (default 70)")
    p.add_argument("--fps", type=flag_of(OPTION_RANGES["fps"]),
                   help="frame rate of an image folder without times.txt")
    p.add_argument("--config", metavar="FILE", help="TOML file overriding the preset")
    p.add_argument("--preset", default="paper", help="base configuration preset (default paper)")
    p.add_argument("--max-frames", type=flag_of(OPTION_RANGES["max_frames"]), metavar="N",
                   help="process at most N frames")
    p.add_argument("--camera-height", type=flag_of(OPTION_RANGES["camera_height"]),
                   metavar="METRES",
                   help="camera height above the road: makes speed, trajectory and path "
                        "length metric")
    p.add_argument("--camera-pitch", type=flag_of(OPTION_RANGES["camera_pitch"]), metavar="DEG",
                   help="camera pitch (down positive): the first guess of the road plane "
                        "(kcf: the horizon)")
    p.add_argument("--speedometry", choices=[s.value for s in Speedometry], default="auto",
                   help="scale from the road (auto: always with speed.method plane, the "
                        "default; with --camera-height for kcf); off: unit speed")
    p.add_argument("--gps", metavar="auto|FILE",
                   help="verify against GPS: 'auto' for the video's own GoPro GPS, or a .gpx/.csv")
    p.add_argument("--fuse", choices=[m.value for m in FuseMode], default="none",
                   help="gps: fuse the VO with the GPS of --gps (default auto) into "
                        "trajectory_fused.* (metric, georeferenced)")
    p.add_argument("--imu", choices=[m.value for m in ImuMode], default="off",
                   help="auto: each motion window's rotation from the video's gyro (GoPro GYRO; "
                        "the time offset, axis mapping and bias found from the footage); "
                        "without a gyro, a warning and the VO alone")
