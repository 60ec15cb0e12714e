"""report.html: one self-contained page of a run, built from its output folder alone.

Reads summary.json, trajectory.csv, speed.csv, speed_reference.csv, evaluation/*.png,
trajectory_geo.geojson and frames/ (whichever the run wrote) and writes one HTML file that
opens offline from disk: the plots are hand-made SVG drawn by a small script of its own
(assets/report.js, ~12 kB; a plotting library such as plotly would add ~3.5 MB), images are
inlined as base64, and with GPS Leaflet (assets/leaflet.js, 141 kB) is inlined to put the
path on an OpenStreetMap map when the browser is online (plain axes otherwise). Long runs are
thinned to at most `MAX_POINTS` points per curve, so the size stays bounded.
"""

from __future__ import annotations

import base64
import csv
import html
import json
import math
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from string import Template

import numpy as np

from dashvo.errors import InputError
from dashvo.evaluation.reference_fill import spans_text
from dashvo.outputs import write_text_atomic

REPORT_NAME = "report.html"
MAX_POINTS = 3000  # per curve; a 10-minute video at 30 fps has 18000 frames
_ASSETS = files("dashvo.report") / "assets"


@dataclass
class RunFolder:
    """The files of one run's output folder that the report reads (None: not written)."""

    root: Path
    summary: dict
    trajectory: dict[str, list] | None
    speed: dict[str, list] | None
    speed_reference: dict | None
    geojson: dict | None
    frames: dict | None


def read_run_folder(folder: str | Path) -> RunFolder:
    """The report's inputs from `folder`; InputError when it is not a run's output folder."""
    root = Path(folder)
    summary_path = root / "summary.json"
    if not summary_path.is_file():
        raise InputError(f"{root} is not a dashvo run folder (no summary.json)")
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{summary_path} is not readable JSON ({exc})") from exc

    def opt_json(rel: str) -> dict | None:
        p = root / rel
        try:
            return json.loads(p.read_text(encoding="utf-8")) if p.is_file() else None
        except (OSError, ValueError) as exc:
            raise InputError(f"{p} is not readable JSON ({exc})") from exc

    ref = _read_csv(root / "speed_reference.csv")
    reference = None
    if ref:
        reference = {"label": ref["label"][0] if ref.get("label") else "reference",
                     "t": ref["time_s"], "v": ref["speed"]}
    return RunFolder(root, summary, _read_csv(root / "trajectory.csv"),
                     _read_csv(root / "speed.csv"), reference,
                     opt_json("trajectory_geo.geojson"), opt_json("frames/frames.json"))


def _read_csv(path: Path) -> dict[str, list] | None:
    """Columns of a CSV with a header; numbers as floats (None where empty or not finite)."""
    if not path.is_file():
        return None
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path} is not a readable CSV file ({exc})") from exc
    if len(rows) < 2:
        return None
    cols: dict[str, list] = {h: [] for h in rows[0]}
    for r in rows[1:]:
        for h, v in zip(rows[0], r):
            cols[h].append(_number(v))
    return cols


def _number(v: str) -> float | str | None:
    try:
        x = float(v)
    except ValueError:
        return v if v else None
    return x if math.isfinite(x) else None


def thin(n: int, keep: np.ndarray | None = None, max_points: int = MAX_POINTS) -> np.ndarray:
    """Indices (M,) of at most about `max_points` of n samples, evenly spread, the first and
    last always, and every index where `keep` (n,) bool is set (state changes)."""
    step = max(1, math.ceil(n / max_points))
    idx = np.zeros(n, bool)
    idx[::step] = True
    idx[[0, -1]] = True
    if keep is not None:
        idx |= keep
    return np.flatnonzero(idx)


def _r(values, nd: int = 3) -> list:
    """Numbers rounded to `nd` decimals, None for what is not a finite number."""
    return [round(float(v), nd) if isinstance(v, (int, float, np.floating)) and math.isfinite(v)
            else None for v in values]


def report_data(run: RunFolder) -> dict:
    """The JSON the page's script draws from: path, speed, reference, GPS."""
    s = run.summary
    speed_unit = (s.get("speed") or {}).get("unit") or (
        "m/s" if s.get("unit") == "m" else "camera heights/s")
    data: dict = {"unit": s.get("unit", ""), "speed_unit": speed_unit}
    tr = run.trajectory
    if tr and tr.get("x"):
        state = [str(v) for v in tr["state"]]
        change = np.array([i == 0 or state[i] != state[i - 1] or
                           (i + 1 < len(state) and state[i] != state[i + 1])
                           for i in range(len(state))])
        k = thin(len(state), change)
        data["path"] = {"frame": [int(tr["frame"][i]) for i in k],
                        "t": _r([tr["time"][i] for i in k]),
                        "x": _r([tr["x"][i] for i in k]), "z": _r([tr["z"][i] for i in k]),
                        "speed": _r([tr["speed"][i] for i in k]),
                        "state": [state[i] for i in k]}
    sp = run.speed
    if sp and sp.get("time_s"):
        k = thin(len(sp["time_s"]))
        data["speed"] = {"t": _r([sp["time_s"][i] for i in k]),
                         "v": _r([sp["smoothed_speed"][i] for i in k]),
                         "raw": _r([sp["raw_speed"][i] for i in k])}
    if run.speed_reference:
        ref = run.speed_reference
        k = thin(len(ref["t"]))
        data["speed_reference"] = {"label": ref["label"], "t": _r([ref["t"][i] for i in k]),
                                   "v": _r([ref["v"][i] for i in k])}
    if run.geojson:
        data["gps"] = _gps_data(run.geojson)
    return data


def _gps_data(geo: dict) -> dict | None:
    """The aligned VO path and the GPS track: lat/lon for the map, east/north (m) around the
    GPS track's first point for the plain axes."""
    import pymap3d

    feats = geo.get("features") or []
    if len(feats) < 2:
        return None
    vo = np.asarray(feats[0]["geometry"]["coordinates"], float)
    gps = np.asarray(feats[1]["geometry"]["coordinates"], float)
    times = feats[0]["properties"].get("times_s") or [None] * len(vo)
    kv, kg = thin(len(vo)), thin(len(gps))
    lon0, lat0 = gps[0, 0], gps[0, 1]

    def en(a: np.ndarray) -> tuple[list, list]:
        e, n, _ = pymap3d.geodetic2enu(a[:, 1], a[:, 0], 0.0, lat0, lon0, 0.0)
        return _r(np.atleast_1d(e), 2), _r(np.atleast_1d(n), 2)

    ve, vn = en(vo[kv])
    ge, gn = en(gps[kg])
    return {"vo_e": ve, "vo_n": vn, "vo_t": _r([times[i] for i in kv], 2), "gps_e": ge,
            "gps_n": gn, "vo_ll": _latlon(vo[kv]), "gps_ll": _latlon(gps[kg])}


def _latlon(lonlat: np.ndarray) -> list:
    """[lat, lon] pairs (deg) for Leaflet of the finite points of (N, 2+) lon, lat rows."""
    ok = np.isfinite(lonlat[:, :2]).all(axis=1)
    return [[round(float(a[1]), 7), round(float(a[0]), 7)] for a in lonlat[ok]]


def _fmt(v, nd: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v:.{nd}f}" if isinstance(v, float) else html.escape(str(v))


def _table(rows: list[tuple[str, str]]) -> str:
    return "<table>" + "".join(f"<tr><th>{html.escape(k)}</th><td>{v}</td></tr>"
                               for k, v in rows) + "</table>"


def _image(path: Path, width: int | None = None, cls: str = "", alt: str = "") -> str:
    b64 = base64.b64encode(path.read_bytes()).decode("ascii")
    mime = "image/png" if path.suffix.lower() == ".png" else "image/jpeg"
    w = f' width="{width}"' if width else ""
    return (f'<img{w} class="{cls}" alt="{html.escape(alt)}" '
            f'src="data:{mime};base64,{b64}">')


def _gps_section(s: dict, data: dict) -> list[str]:
    parts: list[str] = []
    gps = s.get("gps") or {}
    if data.get("gps"):
        parts.append(
            "<h2>Path against GPS</h2>" + _table([
                ("RMS distance", f"{_fmt(gps.get('rms_m'), 2)} m"),
                ("max distance", f"{_fmt(gps.get('max_m'), 2)} m"),
                ("alignment", f"{_fmt(gps.get('align'))}, scale {_fmt(gps.get('scale'))}"),
                ("path length ratio", _fmt(gps.get("path_length_ratio"))),
                ("frames paired", f"{_fmt(gps.get('n_associated'))} of {_fmt(gps.get('n_vo'))}"),
                *_gps_speed_rows(gps),
            ]) + '<div class="plotbox" id="plot-gps"></div>'
            '<p class="hint" id="map-note">(the OpenStreetMap map appears here when the '
            'browser is online)</p><div id="map"></div>')
    elif gps.get("skipped"):
        parts.append(f"<h2>Path against GPS</h2><p>skipped: {html.escape(gps['skipped'])}</p>")
    return parts


def _gps_speed_rows(gps: dict) -> list[tuple[str, str]]:
    """The visual speed against the GPS's: correlated as stamped, and at the delay of the
    GPS speed that correlates best (its receiver's filter, the camera's stamp)."""
    if gps.get("speed_corr") is None:
        return []
    rows = [("speed correlation with the GPS's", _fmt(gps.get("speed_corr")))]
    if gps.get("speed_lag_s") is not None:
        rows.append(("GPS speed delay",
                     f"{gps['speed_lag_s']:+.2f} s (correlation there "
                     f"{_fmt(gps.get('speed_corr_at_lag'))})"))
    return rows


def _orientation_section(s: dict) -> list[str]:
    """The heading against the camera's own IMU (`rotation_check`) and what the gyro prior of
    `--imu auto` did (`imu`)."""
    parts: list[str] = []
    rc = s.get("rotation_check") or {}
    imu = s.get("imu") or {}
    if not rc and not imu:
        return parts
    parts.append("<h2>Orientation against the camera's IMU</h2>")
    if rc:
        parts.append(_table([
            ("reference", _fmt(rc.get("reference"))),
            ("heading error", f"RMS {_fmt(rc.get('heading_error_rms_deg'), 3)}°, max "
                              f"{_fmt(rc.get('heading_error_max_deg'), 2)}°, at the end "
                              f"{_fmt(rc.get('heading_error_final_deg'), 2)}°"),
            ("heading change", f"VO {_fmt(rc.get('vo_heading_change_deg'), 1)}°, IMU "
                               f"{_fmt(rc.get('imu_heading_change_deg'), 1)}°"),
            ("rotation, summed", f"VO {_fmt(rc.get('vo_rotation_total_deg'), 1)}°, IMU "
                                 f"{_fmt(rc.get('imu_rotation_total_deg'), 1)}° (ratio "
                                 f"{_fmt(rc.get('rotation_ratio'), 2)})"),
        ]))
    if imu:
        windows = imu.get("windows") or {}
        applied = imu.get("bias_applied") or []
        bias = imu.get("bias_deg_s") or []
        rows = [
            ("gyro", f"{_fmt(imu.get('frame'))} frame, used for {_fmt(imu.get('use'))}"),
            ("windows by rotation", ", ".join(f"{k} {v}" for k, v in windows.items()) or "-"),
            ("time offset", f"{_fmt(imu.get('offset_s'), 3)} s (gyro lag "
                            f"{_fmt(imu.get('gyro_lag_s'), 3)} s)"),
            ("axis mapping", "GoPro's known one" if imu.get("mapping_known")
             else _fmt(imu.get("mapping"))),
            ("gyro bias", ", ".join(f"{_fmt(b, 3)}°/s{' (taken out)' if a else ''}"
                                    for b, a in zip(bias, applied)) or "-"),
        ]
        if imu.get("dropped"):
            rows.append(("dropped", _fmt(imu.get("dropped"))))
        parts.append("<p class='sub'>--imu auto: the gyro turns the trajectory</p>"
                     + _table(rows))
    return parts


def _fusion_section(s: dict) -> list[str]:
    """What `--fuse gps` made of the VO and the GPS (`fusion`)."""
    fz = s.get("fusion") or {}
    if not fz:
        return []
    if fz.get("status") != "fused":
        return [f"<h2>GPS fusion</h2><p>{html.escape(str(fz.get('status')))}: "
                f"{html.escape(str(fz.get('reason')))}</p>"]
    res = fz.get("gps_residual_m") or {}
    scale = fz.get("scale_m_per_unit") or {}
    gps = fz.get("gps") or {}
    return ["<h2>GPS fusion</h2>" + _table([
        ("GPS", f"{_fmt(gps.get('stream'))}, {_fmt(gps.get('points_in_run'))} points in the run, "
                f"{_fmt(fz.get('gps_outliers'))} outliers, {len(fz.get('gps_gaps') or [])} gaps"),
        ("GPS residual", f"RMS {_fmt(res.get('rms'), 2)} m, max {_fmt(res.get('max'), 2)} m"),
        ("VO scale", f"{_fmt(scale.get('median'), 3)} m per unit ({_fmt(scale.get('min'), 3)}"
                     f"-{_fmt(scale.get('max'), 3)})"),
        ("fused path", f"{_fmt(fz.get('path_length_m'), 2)} m, mean speed "
                       f"{_fmt(fz.get('mean_speed_mps'), 2)} m/s"),
    ])]


def _fill_rows(ev: dict) -> list[tuple[str, str]]:
    """A row for the reference's constant-motion fill, where it has one."""
    spans = ev.get("reference_fill") or []
    if not spans:
        return []
    return [("reference fill", f"poses {spans_text(spans)} repeat one motion exactly (filled "
                               "in, not measured); dashvo evaluate --skip-fill leaves them out")]


def _evaluation_section(run: RunFolder, s: dict) -> list[str]:
    parts: list[str] = []
    ev = s.get("evaluation") or {}
    if ev:
        parts.append("<h2>Against ground truth</h2>")
        if "ate_m" in ev:
            kitti = ev.get("kitti") or {}
            rpe = (ev.get("rpe") or {}).get("trans_pct") or {}
            parts.append(_table([
                ("reference", _fmt(ev.get("reference"))),
                ("alignment", f"{_fmt(ev.get('align'))}, sim3 scale {_fmt(ev.get('sim3_scale'))}"),
                ("ATE", f"RMS {_fmt(ev['ate_m'].get('rmse'))} m, max "
                        f"{_fmt(ev['ate_m'].get('max'))} m"),
                ("RPE translation", f"RMS {_fmt(rpe.get('rmse'), 2)} %"),
                ("KITTI", f"t_err {_fmt(kitti.get('t_err_pct'), 2)} %, r_err "
                          f"{_fmt(kitti.get('r_err_deg_per_100m'), 3)} deg/100 m"),
                *_fill_rows(ev),
            ]))
            for p in sorted((run.root / "evaluation").glob("*.png")):
                parts.append(_image(p, cls="evalimg", alt=p.stem))
        else:
            parts.append(f"<p>skipped: {html.escape(str(ev.get('skipped')))}</p>")
    return parts


def _frames_section(run: RunFolder) -> list[str]:
    parts: list[str] = []
    if run.frames and run.frames.get("frames"):
        colours = run.frames.get("feature_colours") or {}
        legend = ", ".join(f'<span style="color:{c}">&#9679;</span> {html.escape(k)}'
                           for k, c in colours.items())
        figs = []
        for f in run.frames["frames"]:
            p = run.root / "frames" / f["file"]
            if p.is_file():
                figs.append(f"<figure>{_image(p, alt=f['file'])}<figcaption>{f['role']}: frame "
                            f"{f['frame']}, {f['time']:.2f} s, {f['followed']} followed, "
                            f"{f['live']} live</figcaption></figure>")
        parts.append(f"<h2>Frames and their features</h2><p class='sub'>features: {legend}; "
                     "the worst frames are those with the fewest features followed into them"
                     f"</p><div class='strip'>{''.join(figs)}</div>")
    return parts


def _body(run: RunFolder, data: dict) -> str:
    s = run.summary
    unit = s.get("unit", "")
    parts = []
    rows = [("input", _fmt((s.get("input") or {}).get("path"))),
            ("camera", _fmt((s.get("camera") or {}).get("source"))),
            ("frames", _fmt(s.get("frames"))),
            ("duration", f"{_fmt(s.get('duration_s'), 2)} s"),
            ("path length", f"{_fmt(s.get('path_length'), 2)} {html.escape(unit)}"),
            ("processing", f"{_fmt(s.get('processing_fps'), 1)} frames/s"),
            ("motion estimates", _fmt(", ".join(f"{k} {v}" for k, v in
                                                (s.get("motion_estimates") or {}).items()))),
            ("tracking gaps", _fmt(len(s.get("tracking_gaps") or [])))]
    sp = s.get("speed") or {}
    if sp:
        rows.append(("speed", f"mean {_fmt(sp.get('mean_speed'), 2)}, max "
                              f"{_fmt(sp.get('max_speed'), 2)} {html.escape(str(sp.get('unit')))}"))
    parts.append("<h2>Summary</h2>" + _table(rows))
    parts += [f'<div class="warn">{html.escape(w)}</div>' for w in s.get("warnings") or []]
    if "path" in data:
        parts.append('<h2>Path, top down</h2><div class="plotbox" id="plot-path"></div>')
    if "speed" in data:
        ref = data.get("speed_reference")
        parts.append("<h2>Speed over time</h2>" + (
            f"<p class='sub'>reference: {html.escape(ref['label'])}</p>" if ref else "")
            + '<div class="plotbox" id="plot-speed"></div>')
    parts += _gps_section(s, data)
    parts += _fusion_section(s)
    parts += _orientation_section(s)
    parts += _evaluation_section(run, s)
    parts += _frames_section(run)
    if s.get("config"):
        parts.append("<h2>Configuration</h2><pre class='config'>"
                     + html.escape(json.dumps(s["config"], indent=1)) + "</pre>")
    return "\n".join(parts)


def build_report(folder: str | Path) -> str:
    """The HTML text of the report of the run in `folder`."""
    run = read_run_folder(folder)
    data = report_data(run)
    s = run.summary
    name = Path(str((s.get("input") or {}).get("path") or run.root.name)).name
    leaflet = ""
    if data.get("gps"):
        leaflet = (f"<style>\n{(_ASSETS / 'leaflet.css').read_text('utf-8')}\n</style>\n"
                   f"<script>\n{(_ASSETS / 'leaflet.js').read_text('utf-8')}\n</script>")
    # "</" cannot end the JSON's script element early: escape it
    blob = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    return Template((_ASSETS / "report.html").read_text("utf-8")).substitute(
        title=html.escape(f"dashvo: {name}"),
        subtitle=html.escape(f"{s.get('frames', '?')} frames, {s.get('duration_s', 0):.1f} s, "
                             f"path {s.get('path_length', 0):.2f} {s.get('unit', '')}"),
        css=(_ASSETS / "report.css").read_text("utf-8"), leaflet=leaflet,
        body=_body(run, data), data=blob, script=(_ASSETS / "report.js").read_text("utf-8"))


def write_report(folder: str | Path, dest: str | Path | None = None) -> Path:
    """Write the report of the run in `folder` to `dest` (default: folder/report.html)."""
    text = build_report(folder)
    return write_text_atomic(Path(dest) if dest else Path(folder) / REPORT_NAME, text)
