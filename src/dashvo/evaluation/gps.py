"""A VO path against a GPS track: similarity alignment, distances, path lengths, speed. Pure.

Frames. VO positions are in the first camera's frame (x right, y down, z forward). Its
ground plane is x-z; (x, z) is a right-handed pair under "up" = -y, like (east, north)
under up, so a proper 2D rotation (no mirror) maps one onto the other. 3D alignment uses
(x, z, -y) against (east, north, up). GPS positions are local ENU metres around the track's
first point (`dashvo.telemetry.gps.track_enu`); times are seconds on the video clock.
"""

from __future__ import annotations

import math

import numpy as np

from dashvo.errors import InputError
from dashvo.evaluation.association import interpolate_at, interpolation_mask
from dashvo.evaluation.speed_lag import speed_lag
from dashvo.evaluation.stats import error_stats, spread
from dashvo.telemetry.gps import GpsTrack, track_enu
from dashvo.trajectory.align import Alignment, umeyama
from dashvo.trajectory.poses import path_length

MIN_GPS_SPREAD_M = 0.5  # below this the GPS track is noise around one place (camera standing)

SUMMARY_KEYS = ("align", "n_associated", "n_vo", "n_gps", "rms_m", "max_m", "mean_m", "final_m",
                "scale", "rotation_deg", "camera_azimuth_deg", "vo_path_length",
                "gps_path_length_m", "path_length_ratio", "speed_corr", "speed_factor", "n_speed",
                "speed_source", "speed_lag_s", "speed_corr_at_lag")


def vo_ground(positions: np.ndarray, align: str = "2d") -> np.ndarray:
    """Camera-frame world positions (N, 3) -> (N, 2) (x, z) or (N, 3) (x, z, -y)."""
    p = np.asarray(positions, dtype=np.float64)
    if align == "2d":
        return p[:, [0, 2]]
    return np.column_stack([p[:, 0], p[:, 2], -p[:, 1]])


def verify_trajectory(times: np.ndarray, positions: np.ndarray, gps: GpsTrack,
                      visual_speed: np.ndarray | None = None, align: str = "2d",
                      max_gap_s: float = 2.0) -> dict:
    """Align the VO path to GPS by a similarity (Umeyama) and measure the distance.

    times (N,) s on the video clock; positions (N, 3) camera-frame world positions (any
    scale); visual_speed (N,) relative or metric speed, or None. `align` "2d" (ground plane,
    default) or "3d". VO frames are paired with the GPS interpolated at their times, where
    the GPS has no gap over `max_gap_s` s (`dashvo.evaluation.association`). Returns summary
    keys (see `SUMMARY_KEYS`; distances in m) plus arrays: `aligned_path` (N, 2|3) every VO
    position in GPS ENU metres, `gps_enu` (M, 3), `associated` (N,) mask, `gps_at_vo`
    (K, 2|3), `errors_m` (K,), `alignment` (Alignment), `origin` (lat, lon, alt).
    """
    if align not in ("2d", "3d"):
        raise InputError(f"align must be '2d' or '3d', not {align!r}")
    t = np.asarray(times, dtype=np.float64)
    pos = np.asarray(positions, dtype=np.float64)
    if pos.shape != (len(t), 3):
        raise InputError(f"positions must be (N, 3) for N={len(t)} times, got {pos.shape}")
    good = np.isfinite(gps.t)
    g = gps.subset(good) if not np.all(good) else gps
    if len(g) < 2:
        raise InputError("GPS track has fewer than 2 points with video times")
    enu = track_enu(g)
    mask, tgt = _pair_with_gps(t, pos, g, enu[:, :2] if align == "2d" else enu, max_gap_s)
    src = vo_ground(pos, align)
    A = umeyama(src[mask], tgt, with_scale=True)
    aligned = A.apply(src)
    err = np.linalg.norm(aligned[mask] - tgt, axis=1)
    stats = error_stats(err)
    vo_len = path_length(src[mask])
    gps_len = path_length(tgt)
    res: dict = {
        "align": align,
        "associated": mask,
        "n_associated": int(mask.sum()),
        "n_vo": len(t),
        "n_gps": len(g),
        "rms_m": stats.rmse,
        "max_m": stats.max,
        "mean_m": stats.mean,
        "final_m": float(err[-1]),
        "scale": float(A.s),
        "rotation_deg": _ground_rotation_deg(A.R),
        "camera_azimuth_deg": _azimuth_deg(A.R),
        "vo_path_length": vo_len,
        "gps_path_length_m": gps_len,
        "path_length_ratio": float(A.s * vo_len / gps_len) if gps_len > 0 else float("nan"),
        "aligned_path": aligned,
        "gps_enu": enu,
        "gps_at_vo": tgt,
        "errors_m": err,
        "times": t,
        "alignment": A,
        "origin": (float(g.lat[0]), float(g.lon[0]), float(g.alt[0])),
    }
    res.update(_speed_check(t[mask], None if visual_speed is None
                            else np.asarray(visual_speed, float)[mask], g, enu))
    return res


def _pair_with_gps(t: np.ndarray, pos: np.ndarray, g: GpsTrack, gps_xy: np.ndarray,
                   max_gap_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The VO frames (N,) mask that have a GPS position, and that position (K, 2|3) ENU m.
    InputError when fewer than 3 frames overlap or the GPS hardly moves over them."""
    mask = interpolation_mask(t, g.t, max_gap_s) & np.all(np.isfinite(pos), axis=1)
    k = int(mask.sum())
    if k < 3:
        raise InputError(f"VO and GPS times hardly overlap ({k} associated frames; VO "
                         f"{t.min():.1f}..{t.max():.1f} s, GPS {g.t[0]:.1f}..{g.t[-1]:.1f} s): "
                         "check the GPS time offset")
    tgt = interpolate_at(g.t, gps_xy, t[mask])
    moved = spread(tgt)
    if moved < MIN_GPS_SPREAD_M:
        raise InputError(f"the GPS track hardly moves over the run ({moved:.2f} m RMS from its "
                         "mean): there is no path to align the trajectory to")
    return mask, tgt


def _forward_en(R: np.ndarray) -> np.ndarray:
    """The VO forward axis (camera z at the first frame) in east-north after rotation R."""
    f = R @ (np.array([0.0, 1.0]) if R.shape == (2, 2) else np.array([0.0, 1.0, 0.0]))
    return f[:2]


def _ground_rotation_deg(R: np.ndarray) -> float:
    """Rotation (deg, counter-clockwise seen from above) taking VO (x, z) onto (east, north);
    for 3D, that of the forward axis projected on the ground."""
    f = _forward_en(R)
    return float((math.degrees(math.atan2(f[1], f[0])) - 90.0 + 180.0) % 360.0 - 180.0)


def _azimuth_deg(R: np.ndarray) -> float:
    """Compass azimuth (deg from north, clockwise) of the first camera's optical axis."""
    f = _forward_en(R)
    return float(math.degrees(math.atan2(f[0], f[1])) % 360.0)


def verification_summary(result: dict) -> dict:
    """The JSON-friendly scalar part of a `verify_trajectory` result (rounded)."""
    out = {}
    for k in SUMMARY_KEYS:
        if k in result:
            v = result[k]
            out[k] = round(v, 4) if isinstance(v, float) and math.isfinite(v) else \
                (None if isinstance(v, float) else v)
    return out


def _speed_check(t: np.ndarray, vis: np.ndarray | None, g: GpsTrack, enu: np.ndarray) -> dict:
    """Pearson correlation of visual speed with GPS speed, and the factor gps ~ k * visual;
    the GPS speed's delay (`speed_lag`) and the correlation once it is taken off."""
    out: dict = {"speed_corr": None, "speed_factor": None, "n_speed": 0, "speed_source": None,
                 "speed_lag_s": None, "speed_corr_at_lag": None}
    if vis is None:
        return out
    if g.speed2d is not None and np.any(np.isfinite(g.speed2d)):
        gs, src = g.speed2d, "GPS speed2d"
    else:
        dt = np.gradient(g.t)
        gs = np.linalg.norm(np.gradient(enu[:, :2], axis=0), axis=1) / np.where(dt > 0, dt, np.nan)
        src = "GPS positions"
    ok = np.isfinite(gs)
    if ok.sum() < 2:
        return out
    gt, gv = g.t[ok], gs[ok]
    gps_speed = interpolate_at(gt, gv, t)
    m = np.isfinite(vis) & np.isfinite(gps_speed)
    out["n_speed"] = int(m.sum())
    out["speed_source"] = src
    out["speed_corr"] = _pearson(vis[m], gps_speed[m])
    if m.sum() >= 1 and np.dot(vis[m], vis[m]) > 0:
        out["speed_factor"] = float(np.dot(vis[m], gps_speed[m]) / np.dot(vis[m], vis[m]))
    lag = speed_lag(t, vis, gt, gv)
    if lag is not None:
        later = t + lag.lag_s
        m &= (later >= gt[0]) & (later <= gt[-1])
        out["speed_lag_s"] = lag.lag_s
        out["speed_corr_at_lag"] = _pearson(vis[m], interpolate_at(gt, gv, later[m]))
    return out


def _pearson(a: np.ndarray, b: np.ndarray) -> float | None:
    """Pearson r of two (K,) series; None for fewer than 3 samples or a constant one."""
    if len(a) < 3 or np.std(a) == 0 or np.std(b) == 0:
        return None
    return float(np.corrcoef(a, b)[0, 1])


__all__ = ["Alignment", "MIN_GPS_SPREAD_M", "SUMMARY_KEYS", "verification_summary",
           "verify_trajectory", "vo_ground"]
