"""Settings of the visual speedometry stage (METHOD.md stage 6)."""

from __future__ import annotations

from dataclasses import dataclass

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

COMBINE_METHODS = ("median", "max", "trimmed", "quantile", "fit")
HORIZON_SOURCES = ("auto", "principal", "pitch", "row", "estimate", "foe")
REGION_KINDS = ("trapezoid", "mask")


@dataclass
class SpeedConfig:
    """Visual speedometry. Disabled: the pipeline integrates with unit speed."""

    enabled: bool = False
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
    horizon: str = "auto"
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
    combine: str = "median"
    trim: float = 0.2  # fraction cut at each end for "trimmed"
    quantile: float = 0.75  # for "quantile"
    smooth_seconds: float = 0.5  # moving-average window (causal in update(), centred in finish())
    max_speed: float = 60.0  # camera heights per second; faster point speeds are rejected
    allow_reverse: bool = False  # False: combined speeds below zero are clipped to zero, and
    max_rise: float = 1.0  # a point whose row rises more than this (px/frame) is dropped
    threaded: bool = True  # measure each frame on a worker thread while its features are tracked
    seed: int = 0  # random sampling is reproducible

    def validate(self) -> SpeedConfig:
        """Raise ConfigError for values the stage cannot run with."""
        if self.combine not in COMBINE_METHODS:
            raise ConfigError(f"speed.combine must be one of {', '.join(COMBINE_METHODS)}, "
                              f"not {self.combine!r}")
        if self.horizon not in HORIZON_SOURCES:
            raise ConfigError(f"speed.horizon must be one of {', '.join(HORIZON_SOURCES)}, "
                              f"not {self.horizon!r}")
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
