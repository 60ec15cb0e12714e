"""GPS track from telemetry, quality filtering, and geodetic <-> local ENU conversion (WGS84,
by pymap3d).

Pure functions on arrays: no files here (see dashvo.telemetry.gpx for reading/writing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pymap3d
import pymap3d.haversine

from dashvo.errors import FormatError
from dashvo.telemetry.streams import Stream, Telemetry

WGS84_A = 6378137.0  # m, the ellipsoid's semi-major axis (pymap3d's default ellipsoid)
GPS_EPOCH_2000 = 946684800.0  # 2000-01-01T00:00:00Z in seconds since 1970
# Plausibility: beyond these a GPS value is a fault, not a measurement.
MAX_SPEED_MPS = 300.0  # faster than any car, drone or train that carries a camera
MAX_ALTITUDE_M = 20000.0  # above any aircraft a GoPro flies on (below: the Dead Sea, -430 m)
JUMP_SLACK_M = 50.0  # GPS noise allowed on top of the speed limit between two points
UTC_RANGE = (315964800.0, 4102444800.0)  # 1980-01-06 (GPS epoch) .. 2100-01-01


@dataclass
class GpsTrack:
    """A GPS track: per point (N,) arrays. `t` is s on the video clock (NaN where unknown),
    `utc` s since 1970 (None if unknown), `dop` the dilution of precision (not x100)."""

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    speed2d: np.ndarray | None = None
    speed3d: np.ndarray | None = None
    utc: np.ndarray | None = None
    fix: np.ndarray | None = None
    dop: np.ndarray | None = None
    source: str = ""
    # counts of points dropped by filtering: empty, no_fix, poor_dop; and kept, total
    stats: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.lat)

    def subset(self, mask: np.ndarray) -> GpsTrack:
        """The points where `mask` (N,) bool is set."""
        def sel(a):
            return None if a is None else np.asarray(a)[mask]
        return GpsTrack(self.t[mask], self.lat[mask], self.lon[mask], self.alt[mask],
                        sel(self.speed2d), sel(self.speed3d), sel(self.utc), sel(self.fix),
                        sel(self.dop), self.source, dict(self.stats))


def track_from_telemetry(tel: Telemetry, min_fix: int = 3,
                         max_dop: float | None = 5.0) -> GpsTrack:
    """The GPS track of a GPMF recording: GPS9 when present (HERO11+), else GPS5, else the
    Karma drone's GPRI.

    Never both: on HERO11 GPS5 repeats GPS9's positions, so mixing them would duplicate
    points. Points at (0, 0, 0) are always dropped; points with a fix below `min_fix` or a
    DOP above `max_dop` are dropped and counted in `stats`. Raises FormatError without any
    GPS stream.
    """
    s9, s5, gpri = (_decoded(tel.streams.get(k)) for k in ("GPS9", "GPS5", "GPRI"))
    if s9 is not None and s9[0].shape[1] >= 9:
        v, t = s9
        utc = GPS_EPOCH_2000 + v[:, 5] * 86400.0 + v[:, 6]
        tr = GpsTrack(t.copy(), v[:, 0].copy(), v[:, 1].copy(), v[:, 2].copy(),
                      v[:, 3].copy(), v[:, 4].copy(), utc, v[:, 8].copy(), v[:, 7].copy(),
                      "GPS9")
    elif s5 is not None and s5[0].shape[1] >= 5:
        v, t = s5
        extra = tel.streams["GPS5"].extra
        utc, retimed = None, 0
        if "GPSU" in extra:
            utc, retimed = gps5_utc(t, extra["payload"], extra["GPSU"])
        fix = extra.get("GPSF")
        dop = extra["GPSP"] / 100.0 if "GPSP" in extra else None
        tr = GpsTrack(t.copy(), v[:, 0].copy(), v[:, 1].copy(), v[:, 2].copy(),
                      v[:, 3].copy(), v[:, 4].copy(), utc, fix, dop, "GPS5")
        out = filter_track(tr, min_fix, max_dop)
        out.stats["gpsu_retimed"] = retimed
        return out
    elif gpri is not None and gpri[0].shape[1] >= 9:
        # Karma's drone GPS "GPS RAW": time s, lat, lon, alt m, eph m, epv m, speed m/s,
        # course deg, fix, satellites; no UTC, and accuracies in metres rather than a DOP
        v, t = gpri
        tr = GpsTrack(t.copy(), v[:, 1].copy(), v[:, 2].copy(), v[:, 3].copy(),
                      v[:, 6].copy(), None, None, v[:, 8].copy(), None, "GPRI")
    else:
        short = [f"{k} has {s[0].shape[1]}" for k, s in (("GPS9", s9), ("GPS5", s5), ("GPRI", gpri))
                 if s is not None]
        why = f" ({', '.join(short)} values a sample, too few)" if short else ""
        raise FormatError(f"{tel.source or 'telemetry'} has no GPS stream (GPS5, GPS9 or "
                          f"GPRI){why}")
    return filter_track(tr, min_fix, max_dop)


def _decoded(s: Stream | None) -> tuple[np.ndarray, np.ndarray] | None:
    """(values, times) of a stream that was decoded and holds samples, else None."""
    if s is None or s.values is None or s.times is None or not len(s.values):
        return None
    return s.values, s.times


def gps5_utc(times: np.ndarray, payload: np.ndarray, gpsu: np.ndarray,
             max_dev_s: float = 0.5) -> tuple[np.ndarray, int]:
    """UTC (s since 1970) of GPS5 samples: the payload's GPSU stamps its first sample, later
    ones follow at the stream's rate (their video-clock spacing). A payload whose GPSU is off
    the others' GPSU-minus-video-time by more than `max_dev_s` (a stale stamp: seen on the
    first payload of max-heromode.mp4, 1.48 s early; normal jitter is below 0.06 s) is re-timed
    from the median offset. Returns (utc (N,), number of payloads re-timed)."""
    first = np.searchsorted(payload, payload, side="left")
    k0 = first == np.arange(len(payload))
    off = gpsu[k0] - times[k0]
    med = float(np.median(off))
    bad = np.abs(off - med) > max_dev_s
    stamp = gpsu[k0].copy()
    stamp[bad] = times[k0][bad] + med
    per_sample = stamp[np.cumsum(k0) - 1]
    return per_sample + (times - times[first]), int(bad.sum())


def filter_track(tr: GpsTrack, min_fix: int = 3, max_dop: float | None = 5.0) -> GpsTrack:
    """Drop empty points always, and points below `min_fix` / above `max_dop`; count them.
    Points with impossible values or a jump no camera makes are dropped too (`implausible`)."""
    n = len(tr)
    empty = (tr.lat == 0) & (tr.lon == 0) & (tr.alt == 0)
    bad = ~np.isfinite(tr.lat) | ~np.isfinite(tr.lon)
    keep = ~(empty | bad)
    implausible = keep & ~plausible_values(tr)
    keep &= ~implausible
    jumps = keep & ~_steady(tr, keep)
    keep &= ~jumps
    implausible |= jumps
    no_fix = np.zeros(n, bool)
    if tr.fix is not None and min_fix:
        no_fix = keep & (np.nan_to_num(tr.fix, nan=0.0) < min_fix)
        keep &= ~no_fix
    poor = np.zeros(n, bool)
    if tr.dop is not None and max_dop is not None:
        poor = keep & (np.nan_to_num(tr.dop, nan=np.inf) > max_dop)
        keep &= ~poor
    out = tr.subset(keep)
    if out.utc is not None:  # a stamp outside the GPS era is unknown, not a date to print
        out.utc = np.where((out.utc >= UTC_RANGE[0]) & (out.utc <= UTC_RANGE[1]), out.utc, np.nan)
        if len(out) and not np.any(np.isfinite(out.utc)):
            out.utc = None
    out.stats = {"total": n, "kept": int(keep.sum()), "empty": int((empty | bad).sum()),
                 "no_fix": int(no_fix.sum()), "poor_dop": int(poor.sum()),
                 "implausible": int(implausible.sum()), "min_fix": min_fix, "max_dop": max_dop}
    return out


def plausible_values(tr: GpsTrack) -> np.ndarray:
    """(N,) True where latitude, longitude, altitude and speeds are possible on Earth."""
    ok = (np.abs(tr.lat) <= 90) & (np.abs(tr.lon) <= 180)
    ok &= ~(np.abs(tr.alt) > MAX_ALTITUDE_M)  # NaN altitude: unknown, fine
    for sp in (tr.speed2d, tr.speed3d):
        if sp is not None:
            ok &= ~((sp < -1.0) | (sp > MAX_SPEED_MPS))  # GPS speeds dither a little below 0
    return ok


def _steady(tr: GpsTrack, keep: np.ndarray) -> np.ndarray:
    """(N,) False at points that jump from the last steady point faster than MAX_SPEED_MPS
    (plus JUMP_SLACK_M of GPS noise); points without times are compared as 1 s apart. A point
    is steady when its successor agrees with it, so a bad first point does not condemn the
    rest."""
    idx = np.flatnonzero(keep)
    ok = np.ones(len(tr), bool)
    if len(idx) < 2:
        return ok
    lat, lon, t = tr.lat[idx], tr.lon[idx], tr.t[idx]

    def step_ok(i: int, j: int) -> bool:
        dt = float(t[j]) - float(t[i])  # Python floats: inf - inf is NaN without a warning
        dt = abs(dt) if math.isfinite(dt) else 1.0
        return _distance_m(lat[i], lon[i], lat[j], lon[j]) <= MAX_SPEED_MPS * dt + JUMP_SLACK_M

    start = next((i for i in range(len(idx) - 1) if step_ok(i, i + 1)), None)
    if start is None:
        return ok  # no two neighbours agree: nothing to judge jumps by
    ok[idx[:start]] = False
    last = start
    for j in range(start + 1, len(idx)):
        if step_ok(last, j):
            last = j
        else:
            ok[idx[j]] = False
    return ok


def _distance_m(lat0: float, lon0: float, lat1: float, lon1: float) -> float:
    """Great-circle distance (m) on a sphere of the WGS84 semi-major axis (haversine)."""
    return float(WGS84_A * np.radians(pymap3d.haversine.anglesep(lon0, lat0, lon1, lat1)))


def geodetic_to_ecef(lat, lon, alt) -> np.ndarray:
    """WGS84 latitude, longitude (deg), ellipsoidal height (m) -> ECEF (N, 3) m."""
    return np.stack(pymap3d.geodetic2ecef(np.asarray(lat, float), np.asarray(lon, float),
                                          np.asarray(alt, float)), axis=-1)


def ecef_to_geodetic(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ECEF (N, 3) m -> (lat deg, lon deg, height m) arrays (N,)."""
    xyz = np.atleast_2d(np.asarray(xyz, float))
    lat, lon, h = pymap3d.ecef2geodetic(xyz[:, 0], xyz[:, 1], xyz[:, 2])
    return np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(h)


def geodetic_to_enu(lat, lon, alt, lat0: float, lon0: float, alt0: float) -> np.ndarray:
    """Points (deg, deg, m) -> local east, north, up (N, 3) m around (lat0, lon0, alt0)."""
    e, n, u = pymap3d.geodetic2enu(np.asarray(lat, float), np.asarray(lon, float),
                                   np.asarray(alt, float), lat0, lon0, alt0)
    return np.atleast_2d(np.stack([e, n, u], axis=-1))


def enu_to_geodetic(enu: np.ndarray, lat0: float, lon0: float, alt0: float):
    """Local ENU (N, 3) m around (lat0, lon0, alt0) -> (lat deg, lon deg, height m) arrays."""
    enu = np.atleast_2d(np.asarray(enu, float))
    lat, lon, h = pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], lat0, lon0, alt0)
    return np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(h)


def track_enu(tr: GpsTrack) -> np.ndarray:
    """The track in ENU (N, 3) m around its first point."""
    if len(tr) == 0:
        return np.zeros((0, 3))
    alt = np.asarray(tr.alt, dtype=np.float64)
    known = np.isfinite(alt)
    # a track without altitudes (many CSVs) still has a ground path: put it at one height
    alt = np.where(known, alt, float(np.median(alt[known])) if known.any() else 0.0)
    return geodetic_to_enu(tr.lat, tr.lon, alt, tr.lat[0], tr.lon[0], alt[0])


def empty_track_reason(stats: dict) -> str:
    """Why filtering left no GPS point, from a track's `stats` (see `filter_track`):
    "GPS never locked (N points, none with a fix >= F)" when every point that was not empty
    lacked the fix, else "no usable GPS point (N points: E empty, F without fix, D with DOP >
    X)"."""
    total = stats.get("total", 0)
    if total and stats.get("no_fix", 0) == total - stats.get("empty", 0):
        return f"GPS never locked ({total} points, none with a fix >= {stats.get('min_fix')})"
    return (f"no usable GPS point ({total} points: {stats.get('empty', 0)} empty, "
            f"{stats.get('no_fix', 0)} without fix, {stats.get('poor_dop', 0)} with DOP > "
            f"{stats.get('max_dop')})")


def implausible_warning(track: GpsTrack) -> str | None:
    """The warning for GPS points dropped as impossible (out of range or jumping), if any."""
    n = track.stats.get("implausible", 0)
    if not n:
        return None
    return (f"{n} of {track.stats.get('total', n)} GPS points dropped as impossible (latitude, "
            f"longitude, altitude or speed out of range, or a jump no camera makes)")
