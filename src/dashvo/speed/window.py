"""One motion window of the road-plane scale: what the road gave (RoadCorrespondences), what
was known before (WindowPrior), what was measured (WindowScale) and how it ended (WindowFlag)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from dashvo.enums import StrEnum


class WindowFlag(StrEnum):
    """What became of one window's road measurement."""

    OK = "ok"
    STILL = "still"  # the camera did not move (the VO saw no parallax): speed zero
    NO_MOTION = "no-motion"  # the VO lost the motion or zeroed the translation
    NO_ROAD = "no-road"  # too few road points in the corridor
    NO_FIT = "no-fit"  # the road points agree on no length
    REJECTED = "rejected"  # a length the speed filter rejected as an outlier


@dataclass(frozen=True)
class RoadCorrespondences:
    """The extra road points of one window: pixel positions (distorted) at its first frame
    and at the last frame each was followed to, (M, 2) each, their structure tensors (M, 3)
    and the share of the window each spans (M,) (1: to its end; less: lost before, see
    `plane.point_motions`); the structure tensors (N, 3) of the VO's features at the window's
    last frame."""

    start: np.ndarray
    end: np.ndarray
    tensor: np.ndarray
    vo_tensor: np.ndarray
    fraction: np.ndarray
    # where each point was taken (M, 2) px and when (M,) s: None when not known
    origin: np.ndarray | None = None
    taken: np.ndarray | None = None
    # since when corners had been taken again and again at each point's origin (M,) s, NaN
    # for the others (see `still_mask.RetakenSpots`): None when not known
    retaken: np.ndarray | None = None


@dataclass(frozen=True)
class WindowPrior:
    """What is known of the road before a window's motion: its normal (3,) in the window's
    first camera (None before the first estimate), that camera's orientation (3, 3), and the
    path's recent curvature the road corridor bends by (1 / unit of the height, positive
    turning right; 0 for a straight corridor)."""

    normal: np.ndarray | None
    R_wc: np.ndarray
    curvature: float = 0.0


@dataclass
class WindowScale:
    """One window's measurement. `length` in the unit of the camera height (NaN when there is
    none), `sigma` its standard error; road points considered and agreeing; the normal used
    (pitch, roll in degrees, in the window's first camera)."""

    t0: float
    t1: float
    length: float
    sigma: float
    points: int
    inliers: int
    flag: WindowFlag
    pitch_deg: float = math.nan
    roll_deg: float = math.nan
    rms_px: float = math.nan
    # for accept(): the normal the road points suggest, and where points were seen still
    normal_obs: tuple | None = None
    still_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    moving_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    # near road points that have not moved since they were taken (K, 2) px, and when (K,) s
    held_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    held_since: np.ndarray = field(default_factory=lambda: np.zeros(0))
    direction: np.ndarray | None = None  # the window's direction of travel (camera 1)
    motion: tuple | None = None  # (R, T, n): camera 1 -> 2 as X2 = R X1 + T, road normal
    speed: float = math.nan  # fused, causal (set by accept)
    fused_sigma: float = math.nan
    lower_surface: bool = False  # the length is a lower surface's (plane.LowerSurface)

    @property
    def duration(self) -> float:
        return self.t1 - self.t0

    def slim(self) -> WindowScale:
        """This window without the per-point arrays and the geometry only the window's own
        acceptance reads (still_xy, moving_xy, held_xy, normal_obs, motion): what a run keeps
        of every window, so that the windows of an hour of video do not hold their road
        points."""
        return replace(self, still_xy=np.zeros((0, 2)), moving_xy=np.zeros((0, 2)),
                       held_xy=np.zeros((0, 2)), held_since=np.zeros(0),
                       normal_obs=None, motion=None)

    @property
    def measured_speed(self) -> float:
        return self.length / self.duration if self.duration > 0 else math.nan
