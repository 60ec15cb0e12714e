"""VO rotations against the camera's IMU: heading and rotation figures. Pure.

The IMU is read in camera axes by `dashvo.telemetry.imu` (gyro rates, or GoPro's own
orientation CORI x IORI); here the VO's camera-to-world rotations (world = first camera) are
compared with it over the frames both cover (`dashvo.evaluation.association`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from dashvo.errors import InputError
from dashvo.evaluation.association import interpolation_mask
from dashvo.evaluation.stats import error_stats
from dashvo.telemetry.imu import (  # noqa: F401 - fit_axis_mapping, relative_rotvecs: here too
    GOPRO_TO_CAMERA,
    Orientation,
    fit_axis_mapping,
    gyro_axis_order,
    gyro_to_camera,
    integrate_gyro,
    relative_rotvecs,
)
from dashvo.telemetry.streams import Stream
from dashvo.trajectory.poses import (
    interpolate_rotations,
    rotation_angle_deg,
    yaw_track_deg,
)

# what `gyro_heading_check` compares with: a GYRO stream, (t (M,) s, omega (M, 3) rad/s in
# camera axes), or an orientation ("orientation", t (M,) s, R (M, 3, 3))
ImuReference = Stream | tuple[np.ndarray, np.ndarray] | Orientation


def gyro_heading_check(times: np.ndarray, rotations: np.ndarray, gyro: ImuReference, *,
                       order: str | None = None, body_to_camera: np.ndarray = GOPRO_TO_CAMERA,
                       time_offset: float = 0.0) -> dict:
    """Compare VO rotations with the integrated gyro (or a given IMU orientation).

    times (N,) s video clock; rotations (N, 3, 3) camera-to-world (world = first camera);
    gyro: a GYRO `Stream` (times, values, orin/name), a tuple (t (M,), omega (M, 3) rad/s
    in camera axes), or an orientation ("orientation", t (M,), R (M, 3, 3) camera-to-world
    in camera axes) such as `imu_orientation(tel, "image")` for stabilised footage.
    `time_offset` s is added to the IMU times; the VO frames inside the IMU's span are
    compared. Returns heading error figures (deg): `heading_error_final_deg`,
    `heading_error_rms_deg`, `heading_error_max_deg`, `vo_heading_change_deg`,
    `imu_heading_change_deg`, `vo_rotation_total_deg` and `imu_rotation_total_deg` (sums of
    frame-to-frame angles), `rotation_ratio`, `rel_rotation_error_median_deg`,
    `final_rotation_error_deg`, `n_frames`; arrays (K,) `heading_vo_deg`,
    `heading_gyro_deg`, `times`.
    """
    t = np.asarray(times, float)
    Rv = np.asarray(rotations, float)
    if Rv.shape != (len(t), 3, 3):
        raise InputError(f"rotations must be (N, 3, 3) for N={len(t)} times, got {Rv.shape}")
    gt, orientation_at = _imu_reference(gyro, order, body_to_camera, time_offset)
    inside = interpolation_mask(t, gt, max_gap_s=math.inf)
    if inside.sum() < 2:
        raise InputError(f"VO times {t.min():.1f}..{t.max():.1f} s are outside the gyro's "
                         f"{gt[0]:.1f}..{gt[-1]:.1f} s")
    t, Rv = t[inside], Rv[inside]
    Rv = np.einsum("ji,kjl->kil", Rv[0], Rv)  # relative to the first kept frame
    Rg = orientation_at(t)
    Rg = np.einsum("ji,kjl->kil", Rg[0], Rg)
    hv, hg = yaw_track_deg(Rv), yaw_track_deg(Rg)
    he = error_stats(np.abs(hv - hg))
    return {
        "n_frames": int(len(t)),
        "heading_error_final_deg": float(hv[-1] - hg[-1]),
        "heading_error_rms_deg": he.rmse,
        "heading_error_max_deg": he.max,
        "vo_heading_change_deg": float(hv[-1]),
        "imu_heading_change_deg": float(hg[-1]),
        **_rotation_figures(Rv, Rg),
        "heading_vo_deg": hv,
        "heading_gyro_deg": hg,
        "times": t,
    }


def _imu_reference(gyro: ImuReference, order: str | None, body_to_camera: np.ndarray,
                   time_offset: float
                   ) -> tuple[np.ndarray, Callable[[np.ndarray], np.ndarray]]:
    """The IMU's sample times (M,) s on the video clock, and its orientation (K, 3, 3) at
    any K times inside them: the given orientations interpolated, or the rates integrated."""
    if isinstance(gyro, tuple) and len(gyro) == 3 and gyro[0] == "orientation":
        gt, R = np.asarray(gyro[1], float) + time_offset, np.asarray(gyro[2], float)
        return gt, lambda t: interpolate_rotations(gt, R, t)
    if isinstance(gyro, tuple):
        gt, w = np.asarray(gyro[0], float), np.asarray(gyro[1], float)
    else:
        if gyro.values is None or gyro.times is None:
            raise InputError("the GYRO stream was not decoded")
        w = gyro_to_camera(gyro.values, order or gyro_axis_order(gyro), body_to_camera)
        gt = np.asarray(gyro.times, float)
    gt = gt + time_offset
    return gt, lambda t: integrate_gyro(gt, w, t)


def _rotation_figures(Rv: np.ndarray, Rg: np.ndarray) -> dict:
    """Totals of frame-to-frame rotation angles (deg) of VO and IMU (K, 3, 3), their ratio,
    the median angle between their frame-to-frame rotations and the final rotation error."""
    rel_v = np.einsum("kji,kjl->kil", Rv[:-1], Rv[1:])
    rel_g = np.einsum("kji,kjl->kil", Rg[:-1], Rg[1:])
    ang_v = np.array([rotation_angle_deg(r) for r in rel_v])
    ang_g = np.array([rotation_angle_deg(r) for r in rel_g])
    rel_err = np.array([rotation_angle_deg(a.T @ b) for a, b in zip(rel_v, rel_g)])
    tot_v, tot_g = float(ang_v.sum()), float(ang_g.sum())
    return {
        "vo_rotation_total_deg": tot_v,
        "imu_rotation_total_deg": tot_g,
        "rotation_ratio": tot_v / tot_g if tot_g > 0 else float("nan"),
        "rel_rotation_error_median_deg": float(np.median(rel_err)) if len(rel_err) else 0.0,
        "final_rotation_error_deg": float(rotation_angle_deg(Rv[-1].T @ Rg[-1])),
    }


def heading_summary(result: dict) -> dict:
    """The scalar part of a `gyro_heading_check` result, rounded."""
    return {k: (round(v, 3) if isinstance(v, float) and math.isfinite(v) else v)
            for k, v in result.items() if not isinstance(v, np.ndarray)}
