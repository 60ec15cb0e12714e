"""All tunables of the pipeline in one dataclass tree, loadable from TOML.

The default preset is the paper's (see ../shared/docs/METHOD.md); every value can be overridden
from a TOML file whose tables mirror the dataclass names (`[detect]`, `[track]`, ...).
"""

from __future__ import annotations

import dataclasses
import os
import sys
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dashvo.enums import StrEnum
from dashvo.errors import ConfigError
from dashvo.speed.config import SpeedConfig, one_of
from dashvo.validate import check_config

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass
class InputConfig:
    """How frames are read and resized before processing."""

    process_width: int = 800  # frames wider than this are downscaled (paper: 800 px)
    max_frames: int = 0  # 0: all frames
    min_frames: int = 3  # fewer frames than this is an error
    # live sources (capture devices, stream URLs; a video file then plays as if live): drop
    # the frames the pipeline has no time for, rather than make the stream wait
    realtime: bool = False
    # turn a video's frames upright by the display rotation its container gives (a phone
    # held upright or upside down records sideways frames and a rotation to show them by)
    autorotate: bool = True
    # scale a video's frames to square pixels by its sample aspect ratio, as players show
    # them (anamorphic 1440x1080 is shown 1920x1080)
    square_pixels: bool = True
    # a frame that repeats the one before (footage converted to a higher frame rate, a
    # dropped frame filled in) is not tracked: it holds its twin's pose (input/repeats.py)
    skip_repeats: bool = True


@dataclass
class DetectConfig:
    """FAST corners on a grid; a cell is refilled only when it runs short of features."""

    grid_rows: int = 2  # paper: 2x2 quadrants
    grid_cols: int = 2
    # One value per grid row, top to bottom (a single value applies to all rows).
    fast_threshold: list[int] = field(default_factory=lambda: [30, 15])
    cell_target: list[int] = field(default_factory=lambda: [60, 140])
    refill_ratio: float = 0.7  # refill a cell when it holds fewer than ratio * target
    min_distance: float = 10.0  # px between a new corner and any live feature
    max_features: int = 200
    border: int = 12  # px kept clear at the image edges
    # No features taken or kept where the road-plane scale sees the image stand still while
    # the road flows past (the own hood, a timestamp: speed.plane.still_mask): they told the
    # essential matrix the camera did not turn (FeatureTracker.exclude).
    skip_still: bool = True


@dataclass
class TrackConfig:
    """Per-feature correlation-filter trackers with strikes."""

    # "mosse": dashvo's batched MOSSE bank (predicts, sub-pixel, PSR); "opencv-mosse": one
    # cv2.legacy.TrackerMOSSE per feature, as in the paper (no prediction, integer pixels)
    tracker: str = "mosse"
    fallback: str = "medianflow"  # "medianflow" (forward-backward LK) or "none"
    patch_size: int = 32  # px, square correlation window (power of two is fastest)
    learning_rate: float = 0.125  # MOSSE filter update rate (Bolme et al.: 0.125)
    mosse_iterations: int = 2  # correlations per frame, each re-centred on the last peak
    psr_threshold: float = 8.0  # peak-to-sidelobe ratio below which MOSSE has failed
    predict: bool = True  # predict each feature from its own recent motion before tracking
    min_movement: float = 0.05  # px/frame; less counts as "no movement"
    max_strikes: int = 5
    history: int = 32  # positions kept per feature (must exceed motion.interval)
    fb_threshold: float = 1.0  # px, forward-backward error allowed for the fallback


@dataclass
class MotionConfig:
    """Relative motion from the essential matrix every `interval` frames."""

    interval: int = 0  # n: frames between essential-matrix estimates; 0 = from interval_s
    interval_s: float = 0.15  # with interval = 0: n = round(fps * interval_s), at least 1
    # "lmeds" (paper): cv2.findEssentialMat's LMedS (134 samples), its answer bit for bit
    # for less than half its CPU (dashvo.motion.opencv_lmeds); "usac-lmeds": least median of
    # squares over `lmeds_hypotheses` samples of USAC's five-point solver
    # (dashvo.motion.lmeds: a sixth of the time of OpenCV's own; end to
    # end over ten seeds better in 10 of the README's 18 figures, worse in 8, the GoPro
    # walk's speed r most: README); "ransac", "magsac"
    estimator: str = "lmeds"
    # usac-lmeds's five-point samples; 0: as many as OpenCV's LMedS draws at `confidence`
    # (134 at 0.999). The gyro's two-point translation fit draws 300 of its own.
    lmeds_hypotheses: int = 0
    # The robust fit's samples, the same every run with one seed: usac-lmeds's generator
    # state; for OpenCV's estimators (their generator is fixed) the order the points are
    # given in, 0 = as tracked. End-to-end figures move with it (bench/accuracy.py --seeds).
    seed: int = 0
    ransac_threshold: float = 1.0  # px, for ransac / magsac
    confidence: float = 0.999
    refine: bool = True  # least-squares refinement of (R, t) on the inliers (not in the paper)
    selection: str = "heuristic"  # "heuristic" (paper) or "cheirality" (recoverPose)
    min_features: int = 12  # fewer features alive over the window: the pose holds
    min_parallax: float = 0.5  # px median displacement below which the camera is still
    sideways_ratio: float = 2.0  # |tx| > ratio * |tz|: sideways, translation set to zero
    allow_reverse: bool = False  # accept backward translation (else flipped to forward)
    max_rotation_deg: float = 30.0  # rotation larger than this between estimates: rejected
    # A window whose rotation turns more than `continuity_rotation_deg` away from the last
    # measured window's, or whose direction of travel swings more than
    # `continuity_direction_deg` from the recent windows' (neither a car nor a walker's camera
    # changes its motion that much in one window), is solved again from that motion; that
    # answer is taken where it explains the window's points nearly as well (its median
    # squared Sampson error within `continuity_error_ratio` times the essential matrix's) or
    # within the trackers' noise (median Sampson error within `continuity_fit_px`). A scene
    # dominated by one plane (a wall beside the road, the rest hidden by a wiper) can fit a
    # sideways move with a compensating turn better than the true motion: 12 deg of yaw too
    # much in one window of a synthetic drive with a wiper (README).
    # continuity_error_ratio = 0: off.
    continuity_rotation_deg: float = 5.0
    continuity_direction_deg: float = 30.0
    continuity_error_ratio: float = 2.0
    continuity_fit_px: float = 0.5
    # Which of the window's features the robust fit sees. "bucket": at most `bucket_max` per
    # square bucket, the bucket's side the spacing the window's N features would have if they
    # were spread evenly over their bounding box (sqrt(area / N)), so a dense cluster on one
    # object (a cyclist or car ahead, tracked for long) cannot outvote the static scene: on
    # kitti/raw_0005 such clusters tipped 16 of 90 windows into a sideways translation with a
    # compensating yaw of 0.3-1.6 deg. "all": every feature alive over the window (paper).
    spread: str = "bucket"
    bucket_max: int = 2  # features kept per bucket with spread = "bucket"
    threaded: bool = True  # estimate on a worker thread while the next window is tracked
    # Through a window the VO loses (too few features, no essential matrix) the camera keeps
    # the last direction of travel at the speed known then (dead reckoning: the speed is held
    # through it as well), instead of standing still; the window stays a tracking gap.
    carry_through_gaps: bool = True


class PriorUse(StrEnum):
    """How a window uses the gyro's rotation (`--imu auto`). ORIENTATION: the trajectory
    turns by the gyro's rotation, the window's own geometry (translation direction, road
    lengths) stays the essential matrix's; PRIOR: the gyro's rotation, and the translation
    direction solved for it; FUSED: the essential matrix's rotation and the gyro's averaged
    when they agree (inverse variances), the gyro's when they do not, the translation
    direction solved for it. ORIENTATION is the default: on max-heromode.mp4 solving the
    translation for the gyro's rotation made the GPS RMS and the speed correlation worse
    (README, "How well it works")."""

    ORIENTATION = "orientation"
    PRIOR = "prior"
    FUSED = "fused"


@dataclass
class ImuConfig:
    """The gyro prior of `--imu auto` (dashvo.telemetry.imu_prior, dashvo.motion.prior_motion)."""

    use: PriorUse = PriorUse.ORIENTATION
    # the essential matrix's and the gyro's rotation over a window, one standard deviation
    # (deg), for FUSED; they agree when within `fusion_gate` combined deviations
    vo_sigma_deg: float = 0.1
    gyro_sigma_deg: float = 0.02
    fusion_gate: float = 3.0
    # Checks against the VO's own windows, each time the VO's summed window rotation passes
    # check_rotation_deg, then twice that, four times...: the axis mapping must explain the
    # VO's rotations (cosine of the stacked rotation vectors at least min_mapping_cos, else
    # another signed permutation that does, else the prior is dropped); the time offset is
    # the peak of the correlation r of rotation magnitudes within +-offset_search_s, taken
    # when it reaches min_offset_corr and cuts the unexplained share 1 - r^2 of the offset
    # in force by min_offset_gain (on max-heromode.mp4 the top is flat over +-0.1 s)
    check_rotation_deg: float = 5.0
    min_check_windows: int = 10
    min_mapping_cos: float = 0.5
    offset_search_s: float = 0.5
    offset_step_s: float = 0.005
    min_offset_corr: float = 0.8
    min_offset_gain: float = 0.5
    # Gyro bias on the fly: per axis, VO - gyro window rotation = k * gyro + c * dt by least
    # squares over the windows whose rotations agree within bias_gate_deg (k takes the VO's
    # own scale error), c shrunk towards 0 by a prior of bias_sigma_deg_s, windows weighed
    # exp(-age / bias_memory_s). The bias -c is taken out of the gyro only where it stands
    # out of its own uncertainty (the residuals' scatter) by bias_significance deviations.
    bias: bool = True
    bias_sigma_deg_s: float = 0.1
    bias_gate_deg: float = 1.0
    bias_memory_s: float = 60.0
    bias_significance: float = 3.0


class ScalePrior(StrEnum):
    """How far `--fuse gps` trusts a metric VO's own scale against the GPS. AUTO: as KNOWN with
    a calibrated camera (a camera file, a sequence's own calibration) and a height in metres,
    as GUESSED with a field-of-view guess or a height preset; KNOWN: 5 % over the run
    (`FusionOptions.known_scale_sigma`); GUESSED: 15 % (`metric_scale_sigma`)."""

    AUTO = "auto"
    KNOWN = "known"
    GUESSED = "guessed"


@dataclass
class GpsFusionConfig:
    """`--fuse gps` (dashvo.fusion.gps)."""

    scale_prior: ScalePrior = ScalePrior.AUTO


@dataclass
class Config:
    """The whole pipeline's configuration."""

    input: InputConfig = field(default_factory=InputConfig)
    detect: DetectConfig = field(default_factory=DetectConfig)
    track: TrackConfig = field(default_factory=TrackConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    speed: SpeedConfig = field(default_factory=SpeedConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    gps_fusion: GpsFusionConfig = field(default_factory=GpsFusionConfig)

    # C901 (complexity) accepted: a flat list of independent checks
    def validate(self) -> Config:  # noqa: C901
        """Raise ConfigError for values the pipeline cannot run with."""
        check_config(self)
        d, t, m = self.detect, self.track, self.motion
        for name, values in (("fast_threshold", d.fast_threshold), ("cell_target", d.cell_target)):
            if len(values) not in (1, d.grid_rows):
                raise ConfigError(
                    f"detect.{name} needs 1 or grid_rows={d.grid_rows} values, got {len(values)}"
                )
        if d.grid_rows < 1 or d.grid_cols < 1:
            raise ConfigError("detect.grid_rows and grid_cols must be at least 1")
        if t.tracker not in ("mosse", "opencv-mosse"):
            raise ConfigError(f"track.tracker must be 'mosse' or 'opencv-mosse', not {t.tracker!r}")
        if t.fallback not in ("medianflow", "none"):
            raise ConfigError(f"track.fallback must be 'medianflow' or 'none', not {t.fallback!r}")
        if t.patch_size < 8:
            raise ConfigError("track.patch_size must be at least 8 px")
        if m.interval < 0 or (m.interval == 0 and m.interval_s <= 0):
            raise ConfigError("motion.interval must be >= 1, or 0 with interval_s > 0")
        if t.history <= max(m.interval, 1):
            raise ConfigError(
                f"track.history ({t.history}) must exceed motion.interval ({m.interval})"
            )
        if m.estimator not in ("lmeds", "usac-lmeds", "ransac", "magsac"):
            raise ConfigError("motion.estimator: lmeds, usac-lmeds, ransac or magsac, not "
                              f"{m.estimator!r}")
        if m.lmeds_hypotheses < 0:
            raise ConfigError("motion.lmeds_hypotheses must be 0 (OpenCV's count) or more")
        if not (0 < m.continuity_rotation_deg <= 180 and 0 < m.continuity_direction_deg <= 180
                and m.continuity_error_ratio >= 0 and m.continuity_fit_px >= 0):
            raise ConfigError("motion.continuity_rotation_deg and continuity_direction_deg "
                              "must be in (0, 180], continuity_error_ratio 0 (off) or more, "
                              "continuity_fit_px 0 or more")
        if m.seed < 0:
            raise ConfigError("motion.seed must be 0 or more")
        if m.spread not in ("bucket", "all"):
            raise ConfigError(f"motion.spread: bucket or all, not {m.spread!r}")
        if m.bucket_max < 1:
            raise ConfigError("motion.bucket_max must be at least 1")
        if m.selection not in ("heuristic", "cheirality"):
            raise ConfigError(f"motion.selection: heuristic or cheirality, not {m.selection!r}")
        if self.input.process_width < 64:
            raise ConfigError("input.process_width must be at least 64 px")
        self.imu.use = one_of("imu.use", self.imu.use, PriorUse)
        self.gps_fusion.scale_prior = one_of("gps_fusion.scale_prior",
                                             self.gps_fusion.scale_prior, ScalePrior)
        self.speed.validate()
        return self

    def motion_interval(self, fps: float | None) -> int:
        """Frames between essential-matrix estimates for footage at `fps`."""
        m = self.motion
        if m.interval > 0:
            return m.interval
        n = max(1, int(round((fps or 30.0) * m.interval_s)))
        return min(n, self.track.history - 1)


PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "paper": {},
    # A quarter less CPU a frame (x1.11-1.14 of the default's frames/s in one round):
    # USAC's five-point solver at OpenCV's sample count and road points on two pyramid
    # levels. Over seeds some accuracy figures better than the default's, some worse, the
    # GoPro walk's speed r most (README, "How far the figures move with the samples").
    "fast": {"motion": {"estimator": "usac-lmeds"}, "speed": {"plane": {"lk_levels": 2}}},
}


def _from_dict(cls: type, data: dict[str, Any], where: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"[{where}] must be a table")
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        if key not in known:
            raise ConfigError(f"unknown setting {where + '.' if where else ''}{key}")
        hint = hints[key]
        name = f"{where}.{key}" if where else key
        if isinstance(hint, type) and dataclasses.is_dataclass(hint):
            kwargs[key] = _from_dict(hint, value, name)
        else:
            kwargs[key] = _coerce(value, hint, name)
    return cls(**kwargs)


# C901 (complexity) accepted: one branch per setting type
def _coerce(value: Any, hint: Any, name: str) -> Any:  # noqa: C901
    origin = typing.get_origin(hint)
    if origin is list:
        (item,) = typing.get_args(hint)
        if not isinstance(value, list):
            value = [value]
        return [_coerce(v, item, name) for v in value]
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name} must be true or false, not {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name} must be an integer, not {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{name} must be a number, not {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name} must be a string, not {value!r}")
        return value
    if isinstance(hint, type) and issubclass(hint, StrEnum):
        return one_of(name, value, hint)
    if typing.get_origin(hint) is typing.Union:  # Optional[...]
        if value is None:
            return None
        return _coerce(value, next(a for a in typing.get_args(hint) if a is not type(None)), name)
    return value


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def load_config(path: str | os.PathLike | None = None, preset: str = "paper") -> Config:
    """The preset's configuration, overridden by the TOML file at `path` if given."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r} (known: {', '.join(PRESETS)})")
    data: dict[str, Any] = PRESETS[preset]
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"config file {p} not found")
        try:
            file_data = tomllib.loads(p.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ConfigError(f"config file {p} is not valid TOML: {exc}") from exc
        data = _merge(data, file_data)
    return _from_dict(Config, data, "").validate()


def config_to_dict(cfg: Config) -> dict[str, Any]:
    """The configuration as nested plain dicts (for summary.json)."""
    return dataclasses.asdict(cfg)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if v is None:
        return '""'
    return repr(v)


def config_to_toml(cfg: Config) -> str:
    """The configuration as a TOML document that `load_config` reads back unchanged."""
    lines: list[str] = []

    def emit(obj: Any, prefix: str) -> None:
        fields = dataclasses.fields(obj)
        scalars = [f for f in fields if not dataclasses.is_dataclass(getattr(obj, f.name))]
        tables = [f for f in fields if dataclasses.is_dataclass(getattr(obj, f.name))]
        if prefix and scalars:
            lines.append(f"[{prefix}]")
        for f in scalars:
            lines.append(f"{f.name} = {_toml_value(getattr(obj, f.name))}")
        if prefix and scalars:
            lines.append("")
        for f in tables:
            emit(getattr(obj, f.name), f"{prefix}.{f.name}" if prefix else f.name)

    emit(cfg, "")
    return "\n".join(lines).rstrip() + "\n"
