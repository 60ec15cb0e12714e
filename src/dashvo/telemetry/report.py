"""Summary of a telemetry file (dict for JSON) and its text form for the CLI."""

from __future__ import annotations

import numpy as np

from dashvo.telemetry.gps import GpsTrack, track_enu
from dashvo.telemetry.settings import GoProSettings
from dashvo.telemetry.streams import Telemetry
from dashvo.trajectory.poses import path_length


def telemetry_summary(tel: Telemetry, track: GpsTrack | None,
                      gps_error: str | None = None,
                      settings: GoProSettings | None = None) -> dict:
    """Streams (samples, rate, span), devices, timing, the GPS track's quality and extent,
    and the camera's recording settings when the file has them."""
    streams = {}
    for name, s in tel.streams.items():
        d = {"name": s.name, "samples": s.count, "device": s.device}
        if s.units:
            d["units"] = s.units
        if s.times is not None and len(s.times):
            d["t_first_s"] = round(float(s.times[0]), 6)
            d["t_last_s"] = round(float(s.times[-1]), 6)
        if s.rate_hz:
            d["rate_hz"] = round(s.rate_hz, 3)
        if s.orin:
            d["axis_order"] = s.orin
        if s.empty_payloads:
            d["empty_payloads"] = s.empty_payloads
        streams[name] = d
    out = {"source": tel.source, "devices": tel.devices, "payloads": tel.n_payloads,
           "duration_s": None if tel.duration_s is None else round(tel.duration_s, 3),
           "timing": tel.timing, "streams": streams, "warnings": list(tel.warnings)}
    out["gps"] = gps_summary(track) if track is not None else {"error": gps_error}
    if settings is not None:
        out["camera"] = {"model": settings.model, "lens": settings.lens_letter,
                         "lens_mode": settings.lens.name.lower() if settings.lens else None,
                         "diagonal_fov_deg": None if settings.diagonal_fov_deg is None
                         else round(settings.diagonal_fov_deg, 2),
                         "stabilised": settings.stabilised}
    return out


def gps_summary(track: GpsTrack) -> dict:
    """Points kept/dropped, fix and DOP figures, time span, path length (2D, m), speeds."""
    st = dict(track.stats)
    d: dict = {"stream": track.source, "points": len(track), **{
        k: st[k] for k in ("total", "empty", "no_fix", "poor_dop", "implausible", "min_fix",
                           "max_dop", "gpsu_retimed") if k in st}}
    if len(track) == 0:
        return d
    if track.fix is not None:
        vals, counts = np.unique(track.fix[np.isfinite(track.fix)], return_counts=True)
        d["fix_counts"] = {str(int(v)): int(c) for v, c in zip(vals, counts)}
    if track.dop is not None and np.any(np.isfinite(track.dop)):
        d["dop_median"] = round(float(np.nanmedian(track.dop)), 2)
        d["dop_max"] = round(float(np.nanmax(track.dop)), 2)
    if np.any(np.isfinite(track.t)):
        d["t_first_s"] = round(float(np.nanmin(track.t)), 3)
        d["t_last_s"] = round(float(np.nanmax(track.t)), 3)
    if track.utc is not None and np.any(np.isfinite(track.utc)):
        from dashvo.telemetry.gpx import iso_utc

        d["utc_first"] = iso_utc(np.nanmin(track.utc))
        d["utc_last"] = iso_utc(np.nanmax(track.utc))
    enu = track_enu(track)
    d["path_length_m"] = round(path_length(enu[:, :2]), 2)
    d["path_length_3d_m"] = round(path_length(enu), 2)
    if len(track) > 1 and np.ptp(track.t) > 0:
        d["rate_hz"] = round((len(track) - 1) / float(np.ptp(track.t)), 2)
    if track.speed2d is not None:
        d["speed2d_mean_mps"] = round(float(np.nanmean(track.speed2d)), 3)
        d["speed2d_max_mps"] = round(float(np.nanmax(track.speed2d)), 3)
    d["start"] = [round(float(track.lat[0]), 7), round(float(track.lon[0]), 7)]
    return d


def _camera_line(c: dict) -> str:
    lens = c["lens_mode"] or (repr(c["lens"]) if c["lens"] else "unnamed")
    fov = f", {c['diagonal_fov_deg']:.1f} deg diagonal" if c["diagonal_fov_deg"] else ""
    eis = {True: "; stabilised", False: "; not stabilised"}.get(c["stabilised"], "")
    return f"  camera: {c['model'] or 'GoPro'}, {lens.replace('_', ' ')} lens{fov}{eis}"


def summary_text(s: dict) -> str:
    """Human-readable lines of `telemetry_summary`."""
    lines = [f"{s['source']}",
             f"  devices: {', '.join(s['devices']) or '?'}; {s['payloads']} payloads"
             + (f", {s['duration_s']:.1f} s" if s.get("duration_s") else "")
             + f"; timing: {s['timing']}",
             *([_camera_line(s["camera"])] if s.get("camera") else []),
             f"  {'stream':<6} {'samples':>8} {'rate Hz':>8} {'t first..last s':>18}  name"]
    for key, d in s["streams"].items():
        rate = f"{d['rate_hz']:.2f}" if "rate_hz" in d else "-"
        span = (f"{d['t_first_s']:.2f}..{d['t_last_s']:.2f}" if "t_first_s" in d else "-")
        units = f" [{', '.join(u for u in dict.fromkeys(d['units']) if u)}]" \
            if d.get("units") and any(d["units"]) else ""
        axes = f" axes {d['axis_order']}" if "axis_order" in d else ""
        lines.append(f"  {key:<6} {d['samples']:>8} {rate:>8} {span:>18}  "
                     f"{d['name']}{units}{axes}")
    g = s["gps"]
    if "error" in g:
        lines.append(f"  GPS: {g['error']}")
        return "\n".join(lines)
    lines.append(f"  GPS ({g['stream']}): {g['points']} of {g.get('total', g['points'])} points "
                 f"kept (fix >= {g.get('min_fix')}, DOP <= {g.get('max_dop')}); dropped "
                 f"{g.get('no_fix', 0)} without fix, {g.get('poor_dop', 0)} with poor DOP, "
                 f"{g.get('empty', 0)} empty, {g.get('implausible', 0)} impossible")
    if g["points"]:
        fix = ", ".join(f"{'3D' if k == '3' else '2D' if k == '2' else 'none' if k == '0' else k}"
                        f" {v}" for k, v in g.get("fix_counts", {}).items())
        dop = (f"; DOP median {g['dop_median']}, max {g['dop_max']}" if "dop_median" in g else "")
        lines.append(f"    fix: {fix or 'unknown'}{dop}")
        if "utc_first" in g:
            retimed = (f" ({g['gpsu_retimed']} stale GPSU stamp(s) re-timed)"
                       if g.get("gpsu_retimed") else "")
            lines.append(f"    UTC {g['utc_first']} .. {g['utc_last']}{retimed}")
        t0, t1 = g.get("t_first_s", float("nan")), g.get("t_last_s", float("nan"))
        lines.append(f"    video t {t0:.2f}..{t1:.2f}"
                     f" s, {g.get('rate_hz', 0):.1f} Hz; path {g['path_length_m']:.1f} m (2D), "
                     f"{g['path_length_3d_m']:.1f} m (3D)"
                     + (f"; speed mean {g['speed2d_mean_mps']:.2f} m/s, max "
                        f"{g['speed2d_max_mps']:.2f} m/s" if "speed2d_mean_mps" in g else ""))
    return "\n".join(lines)
