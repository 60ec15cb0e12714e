"""The gyro's rotation of the image between two video times: the rotation prior of
`--imu auto` (dashvo.motion.prior_motion uses it for each motion window).

Camera axes as everywhere (x right, y down, z forward); a window's rotation R (3, 3) takes
view 1's axes to view 0's, like `MotionEstimate.R`.

- Body (footage that is not stabilised, e.g. HERO5): R = W, the integrated gyro between the
  two times (GYRO in camera axes, `dashvo.telemetry.imu.gyro_to_camera`).
- Image (electronically stabilised footage with IORI, e.g. the MAX in HERO mode): the image
  turns by the body's rotation and the change of the image's orientation against the body.
  GoPro's own image orientation is CORI x IORI (`imu_orientation(tel, "image")`); with the
  body's rotation from the gyro instead of CORI, R = A W with
  A = Qc(t0) Qi(t0) Qi(t1)^T Qc(t0)^T (Qc, Qi the rotations of the CORI and IORI quaternions
  as read there: CORI only gives the frame in which the IORI change acts, the turn is the
  gyro's). The gyro's clock runs `gyro_lag` s behind CORI/IORI's (found from the telemetry:
  -16 ms on max-heromode.mp4).

The time offset of the telemetry against the video, the axis mapping (GoPro's known one,
verified against the VO's own first windows) and the gyro bias come from the footage
itself (`dashvo.motion.prior_motion.GyroPriorSession`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from dashvo.enums import StrEnum
from dashvo.errors import InputError
from dashvo.telemetry.imu import gyro_axis_order, gyro_to_camera, rate_integral, sample_edges
from dashvo.telemetry.streams import Telemetry


class PriorFrame(StrEnum):
    """Whose rotation the prior is: the camera body's (the gyro alone) or the stabilised
    image's (gyro and IORI)."""

    BODY = "body"
    IMAGE = "image"


@dataclass(frozen=True)
class GyroSamples:
    """Gyro rates: `t` (M,) s on the telemetry clock, increasing; `omega` (M, 3) rad/s in
    camera axes."""

    t: np.ndarray
    omega: np.ndarray

    def __post_init__(self) -> None:
        if len(self.t) < 2 or self.omega.shape != (len(self.t), 3):
            raise InputError(f"the gyro needs at least 2 samples (M,) and rates (M, 3), got "
                             f"{np.shape(self.t)} and {np.shape(self.omega)}")

    @property
    def edges(self) -> np.ndarray:
        """(M + 1,) s: the span each sample's rate holds over (`sample_edges`)."""
        return sample_edges(self.t)

    def shifted(self, dt: float) -> GyroSamples:
        return GyroSamples(self.t + dt, self.omega)


@dataclass(frozen=True)
class ImageOrientation:
    """CORI and IORI as rotations: `t` (K,) s, `Qc`, `Qi` (K, 3, 3) (see the module text)."""

    t: np.ndarray
    Qc: np.ndarray
    Qi: np.ndarray

    def correction(self, tau0: np.ndarray, tau1: np.ndarray) -> np.ndarray:
        """A (H, 3, 3) for windows from tau0 (H,) to tau1 (H,) s (telemetry clock)."""
        t = self.t
        a, b = np.clip(tau0, t[0], t[-1]), np.clip(tau1, t[0], t[-1])
        c0 = self._slerp_c(a).as_matrix()
        i0, i1 = self._slerp_i(a).as_matrix(), self._slerp_i(b).as_matrix()
        return c0 @ i0 @ np.transpose(i1, (0, 2, 1)) @ np.transpose(c0, (0, 2, 1))

    @cached_property
    def _slerp_c(self) -> Slerp:
        return Slerp(self.t, Rotation.from_matrix(self.Qc))

    @cached_property
    def _slerp_i(self) -> Slerp:
        return Slerp(self.t, Rotation.from_matrix(self.Qi))


@dataclass
class RotationPrior:
    """The image's rotation between video times from the gyro.

    gyro: rates in camera axes, times on the telemetry clock; image: CORI/IORI for
    stabilised footage (None: the body's rotation); mapping (3, 3): signed axis permutation
    applied to the result (R -> P R P^T; identity = GoPro's known mapping); offset s: added to
    the telemetry's times to give video times; gyro_lag s: added to the gyro's times to put
    them on CORI/IORI's clock; bias (3,) rad/s in the prior's axes, taken out of every window
    (R exp(-bias dt)).
    """

    gyro: GyroSamples
    image: ImageOrientation | None = None
    mapping: np.ndarray = field(default_factory=lambda: np.eye(3))
    offset: float = 0.0
    gyro_lag: float = 0.0
    bias: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def frame(self) -> PriorFrame:
        return PriorFrame.BODY if self.image is None else PriorFrame.IMAGE

    def turned(self, M: np.ndarray) -> RotationPrior:
        """The same prior in camera axes turned by M (3, 3) (a video turned upright,
        `dashvo.input.frames.upright_axes`): every rotation R becomes M R M^T."""
        image = self.image
        if image is not None:
            image = ImageOrientation(image.t, M @ image.Qc @ M.T, M @ image.Qi @ M.T)
        return replace(self, gyro=GyroSamples(self.gyro.t, self.gyro.omega @ M.T), image=image)

    @property
    def span(self) -> tuple[float, float]:
        """Video times (s) the gyro covers."""
        lo, hi = self.gyro.t[0] + self.gyro_lag, self.gyro.t[-1] + self.gyro_lag
        return lo + self.offset, hi + self.offset

    def covers(self, t0: float, t1: float) -> bool:
        lo, hi = self.span
        return lo <= t0 and t1 <= hi

    def rotation(self, t0: float, t1: float, *, offset: float | None = None,
                 with_bias: bool = True) -> np.ndarray:
        """R (3, 3) from video time t0 to t1 (s): the gyro's samples chained exactly."""
        off = self.offset if offset is None else offset
        tau0, tau1 = t0 - off, t1 - off
        W = _chained(self.gyro, tau0 - self.gyro_lag, tau1 - self.gyro_lag)
        R = W if self.image is None else self.image.correction(
            np.array([tau0]), np.array([tau1]))[0] @ W
        P = self.mapping
        R = P @ R @ P.T
        if with_bias and np.any(self.bias):
            R = R @ Rotation.from_rotvec(-self.bias * (t1 - t0)).as_matrix()
        return R

    def rotvecs(self, t0: np.ndarray, t1: np.ndarray, offset: float | None = None
                ) -> np.ndarray:
        """Rotation vectors (H, 3) rad of H windows t0 -> t1 (video s), without the mapping
        and the bias: the gyro integrated to first order within each window (for the offset
        search; `rotation` chains exactly)."""
        off = self.offset if offset is None else offset
        tau0, tau1 = np.asarray(t0, float) - off, np.asarray(t1, float) - off
        w = _first_order(self.gyro, tau0 - self.gyro_lag, tau1 - self.gyro_lag)
        if self.image is None:
            return w
        A = Rotation.from_matrix(self.image.correction(tau0, tau1))
        return (A * Rotation.from_rotvec(w)).as_rotvec()


def _first_order(g: GyroSamples, tau0: np.ndarray, tau1: np.ndarray) -> np.ndarray:
    """(H, 3): the integral of the rates over each window (clipped to the samples)."""
    edges, cum = rate_integral(g.t, g.omega)
    out = np.empty((len(tau0), 3))
    for d in range(3):
        out[:, d] = np.interp(tau1, edges, cum[:, d]) - np.interp(tau0, edges, cum[:, d])
    return out


def _chained(g: GyroSamples, tau0: float, tau1: float) -> np.ndarray:
    """W (3, 3): the rotations of every sample's share of [tau0, tau1] chained in order."""
    edges = g.edges
    a, b = max(tau0, edges[0]), min(tau1, edges[-1])
    if b <= a:
        return np.eye(3)
    i0 = max(int(np.searchsorted(edges, a, side="right")) - 1, 0)
    i1 = min(int(np.searchsorted(edges, b, side="left")), len(g.t))
    lo = np.maximum(edges[i0:i1], a)
    hi = np.minimum(edges[i0 + 1:i1 + 1], b)
    steps = g.omega[i0:i1] * np.clip(hi - lo, 0.0, None)[:, None]
    return _product(Rotation.from_rotvec(steps)).as_matrix()


def _product(r: Rotation) -> Rotation:
    """r[0] * r[1] * ... * r[n-1], by pairs (log2 n vectorised steps)."""
    while len(r) > 1:
        if len(r) % 2:
            r = Rotation.concatenate([r, Rotation.identity()])
        r = r[0::2] * r[1::2]
    return r[0]


def read_gyro(tel: Telemetry) -> GyroSamples:
    """The GYRO stream of `tel` in camera axes (GoPro's known mapping). Raises InputError
    when there is none."""
    g = tel.streams.get("GYRO")
    if g is None or g.values is None or g.times is None or len(g.values) < 2:
        raise InputError(f"{tel.source}: no GYRO stream")
    t = np.asarray(g.times, float)
    order = np.argsort(t, kind="stable")
    return GyroSamples(t[order], gyro_to_camera(g.values, gyro_axis_order(g))[order])


def read_image_orientation(tel: Telemetry) -> ImageOrientation | None:
    """CORI and IORI of stabilised footage (same sample count), else None."""
    from dashvo.trajectory.poses import quat_to_rot

    c, i = tel.streams.get("CORI"), tel.streams.get("IORI")
    if c is None or i is None or c.values is None or i.values is None or c.times is None:
        return None
    if len(c.values) != len(i.values) or len(c.values) < 2:
        return None
    return ImageOrientation(np.asarray(c.times, float),
                            quat_to_rot(np.asarray(c.values, float)[:, [1, 2, 3, 0]]),
                            quat_to_rot(np.asarray(i.values, float)[:, [1, 2, 3, 0]]))


def gyro_lag_to_cori(gyro: GyroSamples, image: ImageOrientation, search_s: float = 0.05,
                     step_s: float = 0.001) -> float:
    """The shift (s) of the gyro's times that makes its rotation between CORI samples agree
    best with CORI's (mean angle of the difference of the rotation vectors)."""
    Rc = Rotation.from_matrix(np.transpose(image.Qc, (0, 2, 1)))  # body to world
    rv_c = (Rc[:-1].inv() * Rc[1:]).as_rotvec()
    best, best_cost = 0.0, math.inf
    for lag in np.arange(-search_s, search_s + step_s / 2, step_s):
        rv_g = _first_order(gyro, image.t[:-1] - lag, image.t[1:] - lag)
        cost = float(np.linalg.norm(rv_g - rv_c, axis=1).mean())
        if cost < best_cost:
            best, best_cost = float(lag), cost
    return best


def load_rotation_prior(path: str | os.PathLike) -> RotationPrior:
    """The gyro prior of a GoPro video (or raw GPMF): GYRO, with CORI and IORI when the
    footage is stabilised. Raises DashvoError (InputError, FormatError) when the file has
    no GPMF or no GYRO."""
    from pathlib import Path

    from dashvo.telemetry.source import read_telemetry

    if not Path(path).is_file():
        raise InputError(f"{path} is not a video file (an image folder, a sequence or a "
                         "stream has no GPMF)")
    tel = read_telemetry(path, keys={"GYRO", "CORI", "IORI"})
    gyro = read_gyro(tel)
    image = read_image_orientation(tel)
    lag = gyro_lag_to_cori(gyro, image) if image is not None else 0.0
    return RotationPrior(gyro, image, gyro_lag=lag)
