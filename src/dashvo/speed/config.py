"""Settings of the visual speedometry stage (METHOD.md stage 6)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TypeVar

from dashvo.enums import StrEnum
from dashvo.errors import ConfigError

# Typical camera heights above the road (m). Used only when asked for by name
# (`height_preset`), and the summary then says the height is an assumption.
HEIGHT_PRESETS: dict[str, float] = {
    "kitti": 1.65,  # KITTI recording car, left grey camera
    "car-dashcam": 1.3,  # windscreen-mounted dashcam in a saloon car
    "suv-dashcam": 1.6,  # windscreen-mounted dashcam in an SUV / van
    "gopro-hood": 1.0,  # action camera on a car bonnet
    "gopro-chest": 1.3,  # chest mount, walking
    "gopro-head": 1.7,  # helmet / head mount, walking or cycling
    "handheld": 1.5,  # held in front of a walking person
}



class SpeedMethod(StrEnum):
    """`speed.method`: where the trajectory's scale comes from."""

    PLANE = "plane"  # every motion window's length from the road plane
    KCF = "kcf"  # the paper's visual speedometry


class CombineMethod(StrEnum):
    """`speed.combine`: one KCF speed per frame from its road points' speeds."""

    MEDIAN = "median"
    MAX = "max"  # the paper's
    TRIMMED = "trimmed"  # mean after cutting `trim` at each end
    QUANTILE = "quantile"  # the `quantile` quantile
    FIT = "fit"  # one rate for all points with a common row shift fitted out


class HorizonSource(StrEnum):
    """`speed.horizon`: where the KCF speedometry's horizon row comes from."""

    AUTO = "auto"
    PRINCIPAL = "principal"
    PITCH = "pitch"
    ROW = "row"
    ESTIMATE = "estimate"
    FOE = "foe"


NORMAL_SOURCES = ("motion", "travel", "road")
LENGTH_SOURCES = ("auto", "direction", "translation")
CORRIDORS = ("path", "straight")  # speed.plane.corridor
LK_RETRIES = ("auto", "on", "off")  # speed.plane.lk_retry
REGION_KINDS = ("trapezoid", "mask")


@dataclass
class PlaneScaleConfig:
    """The road-plane scale (`speed.method = "plane"`): every motion window's length from the
    road points it saw, under the plane-induced homography (METHOD.md, last section)."""

    # Road points: the VO's own features in the corridor, and extra corners taken in the road
    # region only and followed by pyramidal Lucas-Kanade (the VO's FAST corners are few on
    # asphalt).
    vo_features: bool = True
    road_flow: bool = True
    max_points: int = 120  # extra road points at most
    min_distance: float = 8.0  # px between extra road points
    quality: float = 0.01  # Shi-Tomasi quality, relative to the strongest corner of the region
    # Share of a road point's strongest texture that must lie along its own motion: points
    # on an edge that runs along it (a solid lane line, which points at the focus of
    # expansion) slide along the edge and read the road as standing still.
    min_texture_along: float = 0.2
    lk_window: int = 15  # px
    lk_levels: int = 3  # 2 (preset "fast"): cheaper pyramids; figures move within their seed spread
    fb_threshold: float = 0.5  # px, forward-backward error allowed (0: no backward check)
    predict: bool = True  # look for road points where the road's last motion puts them
    # follow them on the frame before warped by that motion: near road grows and shears from
    # frame to frame, which Lucas-Kanade's shifted window does not model (more and better
    # points at 2-3 m a frame; off by default: snippet_a reads longer, README)
    lk_warp: bool = False
    # Only the points the shifted window loses looked for again on the warped frame: "auto"
    # = once the road has had no length in half of the last ten windows (a highway
    # at 20 fps, where most near points are lost: what the default measures well, it keeps
    # measuring as it did), "on", "off"
    lk_retry: str = "auto"
    # A road point lost before the window's end still measures it, over the share of the
    # window it was followed (the camera's motion within a window taken as steady): at
    # highway speeds or several frames a window, most road points do not last a window.
    partial_tracks: bool = True
    # The corridor ahead in which points count as road, in camera heights (scale-free):
    # half its width, and how far it reaches.
    corridor_width: float = 1.8
    corridor_length: float = 25.0
    # Its centre line: "path" = bent as the path bends, by the yaw about the road normal per
    # length driven over the last travel_seconds (on a curve the straight corridor reaches
    # onto the kerb and pavement on its outside, which stand above the road); "straight" =
    # the line of sight laid on the road.
    corridor: str = "path"
    # Reprojection error within which a point agrees with a length: this many px, plus this
    # share of how far the point moved (tracking errors grow with the motion and its blur).
    threshold_px: float = 1.0
    threshold_share: float = 0.06
    min_inliers: int = 5  # points that must agree for a window to have a length
    min_motion_px: float = 0.3  # points that moved less carry no length (and may be the hood)
    # lengths are chosen by the points whose motion beyond the window's rotation is at least
    # this, where there are min_inliers of them (far road and a still hood fit a length of
    # zero as well as the true one)
    hypothesis_motion_px: float = 1.0
    # Nothing lies below the road: where min_inliers points that the best length leaves out
    # agree on a shorter one, 0.5-0.9 of it, and its least squares stay there (a lower
    # surface: a footpath between textured bushes), the shorter one is taken
    # (`plane.LowerSurface`).
    lower_surface: bool = True
    # A window's length: "direction" = along the essential matrix's direction of travel;
    # "translation" = the whole translation fitted to the road points given the window's
    # rotation; "auto" = along the direction of travel, unless the road's own translation
    # points more than max_direction_error_deg away from it (or it has none: a sideways
    # answer), where the essential matrix got the direction wrong.
    length: str = "auto"
    max_direction_error_deg: float = 5.0
    # The road normal of each window: the filtered normal turned perpendicular to the
    # direction of travel (the camera moves along its road; the pitch follows the essential
    # matrix, the roll the road points): "travel" = the mean direction of the last
    # travel_seconds (a walker's camera bobs up and down with every step), "motion" = the
    # window's own direction; "road" = the filtered normal as it is.
    normal: str = "travel"
    travel_seconds: float = 1.0
    normal_sigma_deg: float = 2.0  # prior uncertainty of the first normal
    normal_drift_deg: float = 0.3  # random walk of the normal, deg per sqrt(s)
    normal_gate: float = 3.0  # observations further off (standard deviations) are not used
    # How far (deg, one standard deviation) the road a window sees ahead may pitch away from
    # the normal above, before its length is taken: each window's road points pitch its
    # normal within this. The road ahead need not run along the direction of travel (a
    # vertical curve of 2 % over 50 m tilts the road 10 m ahead by ~0.25 deg), and that
    # direction comes from the essential matrix, with its own error (0: the normal above).
    road_tilt_deg: float = 0.25
    # Image regions that stay still while the road flows past (the own hood, dashboard, a
    # timestamp) stop giving road points once they are seen to (speed.mask_path overrides).
    still_mask: bool = True
    still_cell: int = 16  # px, grid on which stillness is counted


@dataclass
class FusionConfig:
    """The speed over time from the per-window lengths (`speed.method = "plane"`)."""

    # Random walk of the speed: standard deviation of its change per sqrt(s), in camera
    # heights per second (scale-free: 1.5 is ~2.5 m/s per sqrt(s) at 1.65 m).
    accel_noise: float = 1.5
    gate: float = 3.0  # measurements further from the prediction (standard deviations) rejected
    reset_after: int = 3  # that many rejected in a row that agree restart the filter
    min_sigma: float = 0.02  # floor on each length's relative standard error (model error)
    # The final speeds (speed.csv, the trajectory) with the speed change and measurement
    # noise that fit this run best (a live run uses the settings above as they are).
    fit: bool = True
    # A window in which the VO saw the camera stand still measures speed 0 +- this (camera
    # heights per second).
    still_sigma: float = 0.05


@dataclass
class SpeedConfig:
    """Metric scale and speed. Disabled: the pipeline integrates with unit speed."""

    enabled: bool = False
    # "plane": the length of every motion window from the road plane (default); "kcf": the
    # paper's visual speedometry, random road points tracked by KCF (settings below).
    method: SpeedMethod = SpeedMethod.PLANE
    plane: PlaneScaleConfig = field(default_factory=PlaneScaleConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    # Scale. Height in metres > 0 makes the speed metric (the Speedometer's own argument wins);
    # 0 and no preset: unit-free speed in camera heights per second.
    camera_height: float = 0.0
    height_preset: str = ""  # a key of HEIGHT_PRESETS, e.g. "car-dashcam"; never applied silently
    # Horizon: "auto" = from the camera pitch when one is given, else the principal point row
    # until the focus of expansion of the road points settles (as "foe"), then that;
    # "principal"; "pitch" (camera_pitch_deg, positive = camera tilted down); "row" (horizon_row);
    # "estimate": fitted to the road points' motion (starts from the principal point, or the
    # pitch when one is given; searched within horizon_search of the image height around it);
    # "foe": the row of the focus of expansion of the road points' motion (same prior, bounds).
    horizon: HorizonSource = HorizonSource.AUTO
    # With horizon "auto" and no pitch given: take the pitch from the direction of travel of
    # the first `pitch_estimates` essential-matrix estimates (dashvo run does this).
    pitch_from_motion: bool = True
    pitch_estimates: int = 5
    camera_pitch_deg: float = 0.0
    horizon_row: float = 0.5  # fraction of the image height, for horizon = "row"
    horizon_search: float = 0.12  # for "estimate"/"foe": +- this fraction of the image height
    foe_tolerance: float = 0.03  # "foe": the last 5 estimates must agree within this x height
    # Road region: a trapezoid ahead of the vehicle, or a mask image (white = road).
    region: str = "trapezoid"
    mask_path: str = ""
    region_top: float = 0.25  # top edge: this fraction of the way from the horizon to the bottom
    region_bottom: float = 0.92  # bottom edge as a fraction of the image height (clear of the hood)
    region_top_width: float = 0.25  # width of the top edge, fraction of the image width
    region_bottom_width: float = 0.8  # width of the bottom edge, fraction of the image width
    # Monte Carlo road points tracked by KCF.
    samples_per_frame: int = 2  # new random road points per frame
    max_trackers: int = 4  # live road trackers at most (bounds the cost per frame)
    max_age: int = 15  # frames a road point is tracked at most
    patch_min: int = 24  # px, KCF patch at the top of the region
    patch_max: int = 32  # px, KCF patch at the bottom of the region (road texture is coarser)
    kcf_threshold: float = 0.5  # KCF peak response below which a point is lost (OpenCV: 0.5)
    # A random candidate is kept only if its patch has texture in every direction: smaller
    # eigenvalue of the structure tensor, grey levels^2 / px^2 (smooth asphalt ~0.5, lane line
    # edges ~1, textured road 10-100). `candidates` x the free slots are drawn per frame.
    min_texture: float = 5.0
    candidates: int = 4
    # Sub-pixel refinement: the point's patch of the frame before is matched (NCC) within this
    # many px of KCF's whole-pixel answer; 0 turns it off. Matches below min_ncc lose the point.
    refine_radius: int = 2
    min_ncc: float = 0.6
    predict: bool = True  # move each KCF search window to the row the current speed predicts
    baseline: int = 3  # frames between the two rows a point's speed is taken from (at most)
    # Combination, smoothing.
    # "median", "max" (paper), "trimmed" (trimmed mean), or "fit": one rate for all the frame's
    # points with a common row shift (camera pitching) fitted out; median when too few points.
    combine: CombineMethod = CombineMethod.MEDIAN
    trim: float = 0.2  # fraction cut at each end for "trimmed"
    quantile: float = 0.75  # for "quantile"
    smooth_seconds: float = 0.5  # moving-average window (causal in update(), centred in finish())
    max_speed: float = 60.0  # camera heights per second; faster point speeds are rejected
    allow_reverse: bool = False  # False: combined speeds below zero are clipped to zero, and
    max_rise: float = 1.0  # a point whose row rises more than this (px/frame) is dropped
    threaded: bool = True  # measure each frame on a worker thread while its features are tracked
    seed: int = 0  # random sampling is reproducible

    # C901 (complexity) accepted: a flat list of independent checks
    def validate(self) -> SpeedConfig:  # noqa: C901
        """Raise ConfigError for values the stage cannot run with."""
        self.method = one_of("speed.method", self.method, SpeedMethod)
        _validate_plane(self.plane)
        _validate_fusion(self.fusion)
        self.combine = one_of("speed.combine", self.combine, CombineMethod)
        self.horizon = one_of("speed.horizon", self.horizon, HorizonSource)
        if self.region not in REGION_KINDS:
            raise ConfigError(f"speed.region must be 'trapezoid' or 'mask', not {self.region!r}")
        if self.region == "mask" and not self.mask_path:
            raise ConfigError("speed.region = 'mask' needs speed.mask_path")
        if self.height_preset and self.height_preset not in HEIGHT_PRESETS:
            raise ConfigError(f"unknown speed.height_preset {self.height_preset!r} "
                              f"(known: {', '.join(HEIGHT_PRESETS)})")
        if self.camera_height < 0:
            raise ConfigError("speed.camera_height must be positive (or 0: unknown)")
        if not 0.0 <= self.region_top < 1.0 or not 0.0 < self.region_bottom <= 1.0:
            raise ConfigError("speed.region_top must be in [0, 1) and region_bottom in (0, 1]")
        if not (0 < self.region_top_width <= 1 and 0 < self.region_bottom_width <= 1):
            raise ConfigError("speed.region_top_width and region_bottom_width must be in (0, 1]")
        if not 0.0 < self.horizon_row < 1.0:
            raise ConfigError("speed.horizon_row must be a fraction of the image height in (0, 1)")
        if not -60.0 < self.camera_pitch_deg < 60.0:
            raise ConfigError("speed.camera_pitch_deg must be between -60 and 60 degrees")
        if self.samples_per_frame < 1 or self.max_trackers < 1 or self.candidates < 1:
            raise ConfigError(
                "speed.samples_per_frame, max_trackers and candidates must be at least 1")
        if self.max_age < 2 or self.baseline < 1:
            raise ConfigError("speed.max_age must be at least 2 and speed.baseline at least 1")
        if not 8 <= self.patch_min <= self.patch_max:
            raise ConfigError("speed.patch_min must be at least 8 px and at most patch_max")
        if self.refine_radius < 0 or not -1.0 <= self.min_ncc <= 1.0:
            raise ConfigError("speed.refine_radius must be >= 0 and speed.min_ncc in [-1, 1]")
        if not 0.0 <= self.quantile <= 1.0:
            raise ConfigError("speed.quantile must be in [0, 1]")
        if not 0.0 <= self.trim < 0.5:
            raise ConfigError("speed.trim must be in [0, 0.5)")
        if self.smooth_seconds < 0 or self.max_speed <= 0:
            raise ConfigError("speed.smooth_seconds must be >= 0 and speed.max_speed > 0")
        return self


E = TypeVar("E", bound=StrEnum)


def one_of(name: str, value: object, kind: type[E]) -> E:
    """`value` as a member of `kind`, or ConfigError naming the setting and the choices."""
    try:
        return kind(value)
    except ValueError:
        raise ConfigError(f"{name} must be one of {kind.names()}, not {value!r}") from None


def _one_of(name: str, value: str, options: tuple[str, ...]) -> None:
    if value not in options:
        raise ConfigError(f"{name} must be one of {', '.join(options)}, not {value!r}")


def _validate_plane(p: PlaneScaleConfig) -> None:
    _one_of("speed.plane.length", p.length, LENGTH_SOURCES)
    _one_of("speed.plane.normal", p.normal, NORMAL_SOURCES)
    _one_of("speed.plane.corridor", p.corridor, CORRIDORS)
    _one_of("speed.plane.lk_retry", p.lk_retry, LK_RETRIES)
    if not (1 <= p.max_points <= 2000):
        raise ConfigError("speed.plane.max_points must be between 1 and 2000")
    if not (3 <= p.lk_window <= 101 and 0 <= p.lk_levels <= 6):
        raise ConfigError("speed.plane.lk_window must be 3-101 px and lk_levels 0-6")
    if not (4 <= p.still_cell <= 256):
        raise ConfigError("speed.plane.still_cell must be between 4 and 256 px")
    if p.min_inliers < 3:
        raise ConfigError("speed.plane.min_inliers must be at least 3")
    if not 0 <= p.threshold_share < 1:
        raise ConfigError("speed.plane.threshold_share must be in [0, 1)")
    if not 0 <= p.min_texture_along < 1:
        raise ConfigError("speed.plane.min_texture_along must be in [0, 1)")
    if not 0 <= p.fb_threshold < 1e6:
        raise ConfigError("speed.plane.fb_threshold must be >= 0 px (0: no backward check)")
    positive = {"min_distance": p.min_distance, "quality": p.quality,
                "corridor_width": p.corridor_width,
                "corridor_length": p.corridor_length, "threshold_px": p.threshold_px,
                "normal_sigma_deg": p.normal_sigma_deg, "travel_seconds": p.travel_seconds}
    for name, value in positive.items():
        if not (0 < value < 1e6):
            raise ConfigError(f"speed.plane.{name} must be a positive number, not {value}")
    if not 0 <= p.hypothesis_motion_px < 100:
        raise ConfigError("speed.plane.hypothesis_motion_px must be in [0, 100) px")
    if not (0 <= p.min_motion_px < 100 and 0 <= p.normal_drift_deg < 90 and p.normal_gate >= 0):
        raise ConfigError("speed.plane.min_motion_px, normal_drift_deg and normal_gate must be "
                          ">= 0")


def _validate_fusion(f: FusionConfig) -> None:
    if not (0 < f.accel_noise < 1e6 and 0 < f.gate < 1e6):
        raise ConfigError("speed.fusion.accel_noise and gate must be positive")
    if f.reset_after < 1:
        raise ConfigError("speed.fusion.reset_after must be at least 1")
    if not (0 < f.still_sigma < 1e6):
        raise ConfigError("speed.fusion.still_sigma must be positive")
    if not (0 <= f.min_sigma < 1):
        raise ConfigError("speed.fusion.min_sigma must be in [0, 1)")


def resolve_height(cfg: SpeedConfig, camera_height: float | None) -> tuple[float | None, str]:
    """The camera height (m) a scale stage works with, and where it came from: the given one,
    the configuration's, a named preset; None (unit-free) without any."""
    if camera_height is not None:
        if not camera_height > 0:
            raise ConfigError(f"camera height must be positive, not {camera_height}")
        return float(camera_height), "given"
    if cfg.camera_height > 0:
        return float(cfg.camera_height), "config speed.camera_height"
    if cfg.height_preset:
        return HEIGHT_PRESETS[cfg.height_preset], f"preset {cfg.height_preset!r} (assumed)"
    return None, "unknown (unit-free)"
