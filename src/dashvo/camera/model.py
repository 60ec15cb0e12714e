"""Pinhole or fisheye camera with its distortion, scaled with the frames it describes."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from dashvo.errors import CameraError

DEFAULT_HFOV_DEG = 70.0
GRID_MAX_ANGLE_DEG = 85.0  # ideal_grid: rays further off a fisheye's axis have no position


@dataclass
class CameraModel:
    """Intrinsics `K` (3x3, pixels) and distortion `dist` for images of `width` x `height`
    pixels. `model` "pinhole": OpenCV's k1 k2 p1 p2 [k3 ...]; "fisheye": cv2.fisheye's
    equidistant k1..k4. `source` says where they came from."""

    K: np.ndarray
    width: int
    height: int
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    source: str = "given"
    is_guess: bool = False
    model: str = "pinhole"
    # ideal_grid's grids by step, made on first use
    _ideal_grids: dict[int, np.ndarray] = field(default_factory=dict, init=False, repr=False,
                                                compare=False)

    def __post_init__(self) -> None:
        if self.model not in ("pinhole", "fisheye"):
            raise CameraError(f"camera model must be pinhole or fisheye, not {self.model!r}")
        self.K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        self.dist = np.asarray(self.dist, dtype=np.float64).ravel()
        if self.model == "fisheye" and self.dist.size != 4:
            raise CameraError(f"a fisheye camera has 4 distortion values, not {self.dist.size}")
        if self.width <= 0 or self.height <= 0:
            raise CameraError(f"camera image size {self.width}x{self.height} is not valid")
        if not np.all(np.isfinite(self.K)) or self.K[0, 0] <= 0 or self.K[1, 1] <= 0:
            raise CameraError("camera matrix must have positive, finite focal lengths")
        if abs(self.K[2, 2] - 1.0) > 1e-9 or abs(self.K[2, 0]) + abs(self.K[2, 1]) > 1e-9:
            raise CameraError("camera matrix must have last row [0 0 1]")

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def has_distortion(self) -> bool:
        """Whether pixel positions differ from a pinhole's: a fisheye always does (its
        equidistant projection, k1..k4 = 0, is not a pinhole)."""
        return self.model == "fisheye" or bool(np.any(np.abs(self.dist) > 1e-12))

    @property
    def hfov_deg(self) -> float:
        """Horizontal field of view (deg) through the principal row's ends (a fisheye's
        angle, not its pinhole-equivalent)."""
        if self.model == "fisheye":
            return math.degrees(2 * float(self._fisheye_angle(self.width / (2 * self.fx))))
        return math.degrees(2 * math.atan(self.width / (2 * self.fx)))

    def _fisheye_angle(self, theta_d: np.ndarray | float) -> np.ndarray:
        """The rays' angles (rad) from the axis whose distorted angles are `theta_d`:
        theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8), by Newton
        (a step is not taken where the polynomial stops rising)."""
        k = self.dist[:4]
        target = np.asarray(theta_d, dtype=np.float64)
        theta = target.copy()
        for _ in range(20):
            t2 = theta * theta
            f = theta * (1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3])))) - target
            df = 1 + t2 * (3 * k[0] + t2 * (5 * k[1] + t2 * (7 * k[2] + t2 * 9 * k[3])))
            theta = np.where(df > 0, theta - f / np.where(df > 0, df, 1.0), theta)
        return theta

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float = DEFAULT_HFOV_DEG) -> CameraModel:
        """A guess for footage without a camera file: square pixels, centred principal point."""
        if not 1.0 < hfov_deg < 179.0:
            raise CameraError(f"field of view must be between 1 and 179 degrees, not {hfov_deg}")
        f = width / (2 * math.tan(math.radians(hfov_deg) / 2))
        K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]])
        return cls(K, width, height, source=f"guess: {hfov_deg:g} deg horizontal field of view",
                   is_guess=True)

    @classmethod
    def from_diagonal_fov(cls, width: int, height: int, dfov_deg: float, fisheye: bool,
                          source: str) -> CameraModel:
        """A guess from the field of view across the image's diagonal: an equidistant
        fisheye (r = f theta, k1..k4 = 0: the barrel of a wide action-camera lens, to first
        order) or a pinhole; square pixels, centred principal point."""
        if not 1.0 < dfov_deg < (250.0 if fisheye else 179.0):
            raise CameraError(f"diagonal field of view of {dfov_deg} degrees is not a lens's")
        half = math.radians(dfov_deg) / 2
        r = math.hypot(width, height) / 2
        f = r / half if fisheye else r / math.tan(half)
        K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]])
        if fisheye:
            return cls(K, width, height, np.zeros(4), source=source, is_guess=True,
                       model="fisheye")
        return cls(K, width, height, source=source, is_guess=True)

    def scaled(self, width: int, height: int) -> CameraModel:
        """The same camera for images resized to `width` x `height`."""
        sx, sy = width / self.width, height / self.height
        if abs(sx - sy) > 0.02:
            raise CameraError(
                f"camera file is for {self.width}x{self.height} images, which cannot be scaled to "
                f"{width}x{height} (aspect ratio differs)"
            )
        S = np.diag([sx, sy, 1.0])
        K = S @ self.K
        # pixel centres: x' + 0.5 = s (x + 0.5)
        K[0, 2] = sx * (self.K[0, 2] + 0.5) - 0.5
        K[1, 2] = sy * (self.K[1, 2] + 0.5) - 0.5
        return CameraModel(K, width, height, self.dist.copy(), self.source, self.is_guess,
                           self.model)

    def with_focal_scale(self, scale: float) -> CameraModel:
        """The same camera with fx, fy (and the skew) multiplied by `scale` > 0.

        Principal point, distortion, lens model (pinhole or fisheye), source and guess flag are
        kept: what a focal-length refinement changes and nothing else.

        >>> cam = CameraModel.from_fov(640, 480, 90.0)
        >>> longer = cam.with_focal_scale(1.1)
        >>> round(longer.fx / cam.fx, 6), longer.cx == cam.cx, longer.model
        (1.1, True, 'pinhole')
        """
        if not (math.isfinite(scale) and scale > 0):
            raise CameraError(f"focal scale must be a positive number, not {scale}")
        K = self.K.copy()
        K[0, 0] *= scale
        K[1, 1] *= scale
        K[0, 1] *= scale
        return CameraModel(K, self.width, self.height, self.dist.copy(), self.source,
                           self.is_guess, self.model)

    def check_frame_size(self, width: int, height: int) -> None:
        """Raise CameraError when frames of this size cannot come from this camera."""
        if (width, height) == (self.width, self.height):
            return
        self.scaled(width, height)

    def undistort_points(self, pts: np.ndarray) -> np.ndarray:
        """(N, 2) distorted pixel positions -> (N, 2) ideal pixel positions (same K)."""
        if not self.has_distortion or len(pts) == 0:
            return np.asarray(pts, dtype=np.float64)
        p = np.asarray(pts, dtype=np.float64).reshape(-1, 1, 2)
        if self.model == "fisheye":
            return cv2.fisheye.undistortPoints(p, self.K, self.dist, P=self.K).reshape(-1, 2)
        return cv2.undistortPoints(p, self.K, self.dist, P=self.K).reshape(-1, 2)

    def distort_points(self, pts: np.ndarray) -> np.ndarray:
        """(N, 2) ideal pixel positions (same K) -> (N, 2) distorted pixel positions: the
        inverse of `undistort_points` (NaN stays NaN)."""
        p = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        if not self.has_distortion or len(p) == 0:
            return p.copy()
        xn = (p - [self.cx, self.cy]) / [self.fx, self.fy]
        xn[:, 0] -= self.K[0, 1] / self.fx * xn[:, 1]
        if self.model == "fisheye":
            out = cv2.fisheye.distortPoints(xn.reshape(-1, 1, 2), self.K, self.dist)
        else:
            obj = np.c_[xn, np.ones(len(xn))].reshape(-1, 1, 3)
            out, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), self.K, self.dist)
        return out.reshape(-1, 2)

    def ideal_grid(self, step: int) -> np.ndarray:
        """(ceil(H / step), ceil(W / step), 2) ideal pixel positions of the distorted pixels
        (x, y) = step * (col, row): where each part of the image looks on a pinhole's image
        plane (cached per step). NaN where a fisheye's ray is GRID_MAX_ANGLE_DEG or more off
        the axis: a pinhole has no such position (at 90 deg it is at infinity)."""
        if step not in self._ideal_grids:
            ys, xs = np.mgrid[0:self.height:step, 0:self.width:step]
            xy = np.stack([xs, ys], axis=-1).reshape(-1, 2).astype(np.float64)
            ideal = self.undistort_points(xy)
            if self.model == "fisheye":
                r = np.hypot((xy[:, 0] - self.cx) / self.fx, (xy[:, 1] - self.cy) / self.fy)
                limit = math.radians(GRID_MAX_ANGLE_DEG)
                ideal[self._fisheye_angle(r) >= limit] = np.nan
            self._ideal_grids[step] = ideal.reshape(*xs.shape, 2)
        return self._ideal_grids[step]

    def to_dict(self) -> dict:
        return {
            "source": self.source,
            "is_guess": self.is_guess,
            "model": self.model,
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "distortion": self.dist.tolist(),
            "hfov_deg": round(self.hfov_deg, 2),
        }
