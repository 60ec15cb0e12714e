"""The options of one run (`dashvo.run`, `dashvo run`): the command's flags as a dataclass,
checked once when it is made."""

from __future__ import annotations

import copy
import os
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

from dashvo.config import Config, load_config
from dashvo.errors import ConfigError, InputError
from dashvo.validate import Range, check_number

# The accepted range of each numeric option; the command line's flags use the same ones.
OPTION_RANGES: dict[str, Range] = {
    "fov": Range(1, 179, lo_open=True, hi_open=True),
    "fps": Range(0, 1000, lo_open=True),
    "max_frames": Range(1, 1e9, integer=True),
    "camera_height": Range(0, 100, lo_open=True),
    "camera_pitch": Range(-60, 60, lo_open=True, hi_open=True),
}

Progress = Callable[[int, "int | None"], None]  # (frames done, frames in all or None)


class Speedometry(str, Enum):
    """Whether the scale stage runs: AUTO always with `speed.method = "plane"` and with a
    camera height for KCF; ON always; OFF integrates at unit speed (the paper)."""

    AUTO = "auto"
    ON = "on"
    OFF = "off"

    def __str__(self) -> str:
        return self.value


class FuseMode(str, Enum):
    """What the trajectory is fused with: NONE (the VO alone), GPS (`gps`, default the
    video's own; dashvo.fusion)."""

    NONE = "none"
    GPS = "gps"

    def __str__(self) -> str:
        return self.value


class ImuMode(str, Enum):
    """Whether the motion windows use the video's gyro (`--imu`): AUTO when the video has a
    GoPro GYRO stream (without one: a warning and the VO alone), OFF never."""

    AUTO = "auto"
    OFF = "off"

    def __str__(self) -> str:
        return self.value


GPS_AUTO = "auto"  # `gps`: the video's own GoPro GPS


@dataclass(frozen=True)
class RunOptions:
    """Everything `dashvo run` takes besides the input and the output folder.

    camera: camera file (OpenCV YAML/JSON, ROS camera_info, KITTI calib.txt); fov: horizontal
    field of view (deg) of a guessed camera; fps: frame rate of an image folder without
    times.txt; config: a TOML file over `preset`, or a Config (copied, never changed);
    max_frames: frames at most; camera_height (m) makes the run metric; camera_pitch (deg,
    down positive) is the first guess of the road plane; gps: "auto" (the video's GoPro
    GPS) or a .gpx/.csv; ground_truth: a TUM, KITTI or EuRoC file; overwrite: replace an
    earlier run's files in `out`; realtime: drop the frames a live source has no time for;
    progress(done, total) is called after every frame; rerun: a Rerun recording (.rrd) of
    every frame, its features, the poses and the speed, rerun_spawn the same in a live
    viewer (both need dashvo[viewer]); fuse: "gps" fuses the VO with `gps` (the video's
    own when `gps` is not given) into trajectory_fused.* (dashvo.fusion); imu: "auto" takes
    each motion window's rotation from the video's gyro (`config.imu`; without a gyro a
    warning and the VO alone).

    Frozen: one RunOptions can serve any number of runs.
    """

    camera: str | os.PathLike | None = None
    fov: float | None = None
    fps: float | None = None
    config: str | os.PathLike | Config | None = None
    preset: str = "paper"
    max_frames: int | None = None
    camera_height: float | None = None
    camera_pitch: float | None = None
    speedometry: Speedometry | str = Speedometry.AUTO
    gps: str | os.PathLike | None = None
    ground_truth: str | os.PathLike | None = None
    overwrite: bool = False
    realtime: bool = False
    progress: Progress | None = None
    rerun: str | os.PathLike | None = None
    rerun_spawn: bool = False
    fuse: FuseMode | str = FuseMode.NONE
    imu: ImuMode | str = ImuMode.OFF

    def __post_init__(self) -> None:
        for name, rng in OPTION_RANGES.items():
            value = getattr(self, name)
            if value is not None:
                check_number(name, value, rng, error=ConfigError)
        try:
            object.__setattr__(self, "speedometry", Speedometry(self.speedometry))
        except ValueError:
            raise ConfigError(f"speedometry must be one of auto, on, off, not "
                              f"{self.speedometry!r}") from None
        try:
            object.__setattr__(self, "fuse", FuseMode(self.fuse))
        except ValueError:
            raise ConfigError(f"fuse must be one of none, gps, not {self.fuse!r}") from None
        try:
            object.__setattr__(self, "imu", ImuMode(self.imu))
        except ValueError:
            raise ConfigError(f"imu must be one of auto, off, not {self.imu!r}") from None
        if self.fuse == FuseMode.GPS and not self.gps:
            object.__setattr__(self, "gps", GPS_AUTO)
        for name, value in (("ground_truth", self.ground_truth), ("gps", self.gps)):
            if value is not None and value != GPS_AUTO and not Path(value).is_file():
                raise InputError(f"--{name.replace('_', '-')} file {value} not found")
        if not isinstance(self.config, Config):
            load_config(self.config, self.preset)  # fails now on a bad preset or file

    def make_config(self) -> Config:
        """A fresh configuration for one run, with max_frames and realtime applied."""
        if isinstance(self.config, Config):
            cfg = copy.deepcopy(self.config).validate()
        else:
            cfg = load_config(self.config, self.preset)
        if self.max_frames is not None:
            cfg.input.max_frames = int(self.max_frames)
        if self.realtime:
            cfg.input.realtime = True
        return cfg

    @property
    def gps_auto(self) -> bool:
        return self.gps == GPS_AUTO
