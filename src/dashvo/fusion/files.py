"""One call for `dashvo run --fuse gps`: load the GPS, fuse, write the fused files, summarise.

Files (next to the VO-only ones): `trajectory_fused.tum` and `.kitti` (the fused path in the
VO's own frame, the first camera's, metric), `trajectory_fused_geo.gpx` and `.geojson`
(latitude, longitude, height) and `speed_fused.csv`. A run whose GPS cannot be used (none,
too little, or not this run's) gets a warning and no fused files, never an error.
"""

from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dashvo.errors import DashvoError
from dashvo.fusion import FUSION_OUTPUTS
from dashvo.fusion.gps import FusionOptions, GpsFusion, enu_to_vo_world, fuse_gps, gps_sigmas
from dashvo.outputs import json_text, write_text_atomic
from dashvo.telemetry.gps import GpsTrack, enu_to_geodetic, track_enu
from dashvo.telemetry.gpx import gpx_text, load_gps_track
from dashvo.trajectory.poses import make_pose, path_length
from dashvo.trajectory.writers import write_kitti, write_tum

__all__ = ["FUSION_OUTPUTS", "FusionRun", "run_gps_fusion", "write_fusion_outputs"]


@dataclass
class FusionRun:
    """What `run_gps_fusion` did: the summary section, the files written, warnings."""

    summary: dict
    files: dict[str, Path] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    fusion: GpsFusion | None = None


def run_gps_fusion(gps_source: str | os.PathLike, times: np.ndarray, positions: np.ndarray,
                   rotations: np.ndarray, *, metric: bool, speed: np.ndarray | None = None,
                   lost: np.ndarray | None = None, out_dir: str | os.PathLike | None = None,
                   time_offset: float = 0.0, options: FusionOptions | None = None,
                   track: GpsTrack | None = None, scale_known: bool = False) -> FusionRun:
    """Fuse a VO run (times (N,) s, positions (N, 3), rotations (N, 3, 3) camera-to-world,
    metres when `metric`; speed (N,) per s or None; lost (N,) bool where the VO lost track)
    with the GPS of `gps_source` (a GoPro video, raw GPMF, GPX or CSV; see
    `dashvo.telemetry.gpx.load_gps_track`), and write the fused files into `out_dir` when
    given. `scale_known`: the metric VO's camera and height are known, not guessed (its scale
    is trusted more: `FusionOptions.for_scale`). Never raises DashvoError for the GPS
    itself."""
    o = (options or FusionOptions()).for_scale(scale_known and metric)
    try:
        gps = track if track is not None else load_gps_track(gps_source,
                                                             time_offset=time_offset)
    except DashvoError as exc:
        return FusionRun({"status": "no-gps", "reason": str(exc), "source": str(gps_source)},
                         warnings=[f"GPS fusion skipped, the result is the VO alone: {exc}"])
    good = np.isfinite(gps.t)
    gps = gps.subset(good) if not good.all() else gps
    enu = track_enu(gps)
    fus = fuse_gps(times, positions, rotations, gps.t, enu,
                   gps_sigmas(len(gps), gps.dop, o), metric=metric, speed=speed, lost=lost,
                   options=o)
    summ = fusion_summary(fus, gps, gps_source)
    if metric:
        summ["scale_prior_sigma"] = o.metric_scale_sigma
    if not fus.fused:
        return FusionRun(summ, warnings=[f"GPS not fused ({fus.status.value}), the result is "
                                         f"the VO alone: {fus.reason}"], fusion=fus)
    warnings = []
    gaps = [g for g in fus.gps_gaps_s if g[1] - g[0] > 0]
    if gaps:
        longest = max(b - a for a, b in gaps)
        warnings.append(f"GPS fusion: {len(gaps)} stretch(es) without GPS (longest "
                        f"{longest:.1f} s), carried by the VO at the fused scale")
    files = write_fusion_outputs(out_dir, fus, gps) if out_dir is not None else {}
    return FusionRun(summ, files, warnings, fus)


def _origin(gps: GpsTrack) -> tuple[float, float, float]:
    alt = np.asarray(gps.alt, float)
    a0 = float(alt[0]) if np.isfinite(alt[0]) else (
        float(np.median(alt[np.isfinite(alt)])) if np.any(np.isfinite(alt)) else 0.0)
    return float(gps.lat[0]), float(gps.lon[0]), a0


def fused_geo_track(fus: GpsFusion, gps: GpsTrack) -> GpsTrack:
    """The fused path as latitude, longitude, height, with UTC from the GPS clock where the
    GPS has it (a straight fit of its UTC against the video clock)."""
    assert fus.times is not None and fus.positions is not None
    lat, lon, alt = enu_to_geodetic(fus.positions, *_origin(gps))
    utc = None
    if gps.utc is not None and len(gps) >= 2 and np.all(np.isfinite(gps.utc)):
        slope, icpt = np.polyfit(gps.t, gps.utc, 1)
        utc = icpt + slope * fus.times
    return GpsTrack(fus.times, lat, lon, alt, speed2d=fus.speed, utc=utc,
                    source="dashvo VO fused with GPS")


def _geojson(fused: GpsTrack, gps: GpsTrack, props: dict) -> str:
    def line(tr: GpsTrack) -> list:
        return [[round(float(lo), 8), round(float(la), 8), round(float(al), 3)]
                for la, lo, al in zip(tr.lat, tr.lon, tr.alt)]

    feats = [{"type": "Feature", "properties": {"name": "VO fused with GPS",
                                                "times_s": [round(float(x), 4) for x in fused.t],
                                                **props},
              "geometry": {"type": "LineString", "coordinates": line(fused)}},
             {"type": "Feature", "properties": {"name": f"GPS ({gps.source})"},
              "geometry": {"type": "LineString", "coordinates": line(gps)}}]
    return json_text({"type": "FeatureCollection", "features": feats}, indent=None)


def _speed_csv(fus: GpsFusion) -> str:
    assert fus.times is not None and fus.speed is not None and fus.scale is not None
    assert fus.positions is not None and fus.heading_correction_deg is not None
    buf = io.StringIO()
    buf.write("time_s,speed_mps,scale_m_per_unit,heading_correction_deg,east_m,north_m,up_m\n")
    for k in range(len(fus.times)):
        sp = fus.speed[k]
        e, n, u = fus.positions[k]
        buf.write(f"{fus.times[k]:.6f},{'' if not np.isfinite(sp) else f'{sp:.4f}'},"
                  f"{fus.scale[k]:.6f},{fus.heading_correction_deg[k]:.4f},"
                  f"{e:.4f},{n:.4f},{u:.4f}\n")
    return buf.getvalue()


def write_fusion_outputs(out_dir: str | os.PathLike, fus: GpsFusion,
                         gps: GpsTrack) -> dict[str, Path]:
    """Write the fused files (FUSION_OUTPUTS) into `out_dir`, each whole or not at all."""
    assert fus.times is not None and fus.scale is not None
    out = Path(out_dir)
    pos, rot = enu_to_vo_world(fus)
    poses = [make_pose(r, p) for r, p in zip(rot, pos)]
    geo = fused_geo_track(fus, gps)
    props = {"scale_m_per_unit": round(float(np.median(fus.scale)), 6)}
    return {
        "fused_tum": write_tum(out / "trajectory_fused.tum", fus.times, poses),
        "fused_kitti": write_kitti(out / "trajectory_fused.kitti", poses),
        "fused_geo_gpx": write_text_atomic(out / "trajectory_fused_geo.gpx",
                                           gpx_text(geo, "dashvo VO fused with GPS")),
        "fused_geo_geojson": write_text_atomic(out / "trajectory_fused_geo.geojson",
                                               _geojson(geo, gps, props)),
        "fused_speed_csv": write_text_atomic(out / "speed_fused.csv", _speed_csv(fus)),
    }


def _r(x: float | None, nd: int = 4) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), nd)


def fusion_summary(fus: GpsFusion, gps: GpsTrack, source: str | os.PathLike) -> dict:
    """The `fusion` section of summary.json."""
    out: dict = {"status": fus.status.value, "reason": fus.reason or None,
                 "gps": {"source": str(source), "stream": gps.source, "points": len(gps),
                         "points_in_run": 0 if fus.gps_times is None else len(fus.gps_times)}}
    sim = fus.similarity
    if sim is not None:
        out["similarity"] = {"scale": _r(sim.s), "rotation_deg": _r(math.degrees(sim.theta), 3),
                             "median_m": _r(sim.median_m, 3),
                             "inlier_share": _r(float(sim.inliers.mean()), 3)}
    scan = fus.offset_scan
    out["time_offset_check"] = None if scan is None or not scan.usable else {
        "best_offset_s": _r(scan.best_s, 2), "rms_at_best_m": _r(scan.best_m, 3),
        "rms_unshifted_m": _r(scan.at(0.0), 3)}
    if not fus.fused:
        return out
    assert fus.scale is not None and fus.positions is not None and fus.speed is not None
    assert fus.gps_residual_m is not None and fus.gps_inlier is not None
    assert fus.heading_correction_deg is not None and fus.rotations is not None
    r = fus.gps_residual_m
    sp = fus.speed[np.isfinite(fus.speed)]
    out.update({
        "scale_m_per_unit": {"median": _r(float(np.median(fus.scale)), 6),
                             "min": _r(float(fus.scale.min()), 6),
                             "max": _r(float(fus.scale.max()), 6)},
        "heading_correction_deg": {"start": _r(float(fus.heading_correction_deg[0]), 3),
                                   "end": _r(float(fus.heading_correction_deg[-1]), 3)},
        "tilt_deg": [_r(fus.tilt_deg[0], 3), _r(fus.tilt_deg[1], 3)],
        "gps_residual_m": {"rms": _r(float(np.sqrt(np.mean(r**2))), 3),
                           "median": _r(float(np.median(r)), 3), "max": _r(float(r.max()), 3)},
        "gps_outliers": int((~fus.gps_inlier).sum()),
        "gps_noise_factor": _r(fus.noise_factor, 3),
        "gps_gaps": [{"start_s": _r(a, 3), "end_s": _r(b, 3), "duration_s": _r(b - a, 3)}
                     for a, b in fus.gps_gaps_s],
        "path_length_m": _r(path_length(fus.positions), 3),
        "mean_speed_mps": _r(float(sp.mean()) if len(sp) else None, 3),
        "max_speed_mps": _r(float(sp.max()) if len(sp) else None, 3),
        "origin": dict(zip(("lat", "lon", "alt"), _origin(gps))),
        "first_camera_to_enu": np.round(fus.rotations[0], 6).tolist(),
        "nodes": fus.nodes, "iterations": fus.iterations,
    })
    return out
