"""GPMF reader: KLV parsing on synthetic payloads, and real files against reference tools."""

from __future__ import annotations

import csv
import struct
import xml.etree.ElementTree as ET
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from dashvo.errors import DashvoError, FormatError
from dashvo.telemetry import klv
from dashvo.telemetry.gps import GPS_EPOCH_2000, track_from_telemetry
from dashvo.telemetry.source import read_raw_payloads, read_telemetry
from dashvo.telemetry.streams import assemble


# ---- a tiny GPMF encoder for synthetic payloads ----
def item(key: str, typ: str, data: bytes = b"", size: int | None = None, repeat: int = 1,
         children: list[bytes] | None = None) -> bytes:
    if children is not None:
        body = b"".join(children)
        head = struct.pack(">4sBBH", key.encode(), 0, 1, len(body))
        return head + body
    size = len(data) // repeat if size is None else size
    pad = (-len(data)) % 4
    return struct.pack(">4sBBH", key.encode(), ord(typ), size, repeat) + data + b"\0" * pad


def strm(*items: bytes) -> bytes:
    return item("STRM", "\0", children=list(items))


def devc(*streams: bytes, dvid: int = 1, name: str = "Test") -> bytes:
    return item("DEVC", "\0", children=[item("DVID", "L", struct.pack(">L", dvid)),
                                        item("DVNM", "c", name.encode(), 1, len(name)),
                                        *streams])


def accl_stream(values: np.ndarray, scal: int | None, tsmp: int, stmp: int | None = None):
    parts = []
    if stmp is not None:
        parts.append(item("STMP", "J", struct.pack(">Q", stmp)))
    parts.append(item("TSMP", "L", struct.pack(">L", tsmp)))
    if scal is not None:
        parts += [item("STNM", "c", b"Accelerometer", 1, 13),
                  item("SIUN", "c", "m/s²".encode("latin-1")),
                  item("SCAL", "s", struct.pack(">h", scal))]
    parts.append(item("ACCL", "s", values.astype(">i2").tobytes(), 6, len(values)))
    return strm(*parts)


def gps9_stream(rows: list[tuple], tsmp: int) -> bytes:
    scal = (10000000, 10000000, 1000, 1000, 100, 1, 1000, 100, 1)
    rec = np.dtype([(f"f{i}", t) for i, t in enumerate([">i4"] * 7 + [">u2"] * 2)])
    arr = np.array([tuple(round(v * s) for v, s in zip(r, scal)) for r in rows], dtype=rec)
    return strm(item("TSMP", "L", struct.pack(">L", tsmp)),
                item("UNIT", "c", b"degdegm\0\0m/sm/s\0\0\0\0\0\0s\0\0\0\0\0\0", 3, 9),
                item("TYPE", "c", b"lllllllSS", 1, 9),
                item("SCAL", "l", struct.pack(">9l", *scal), 4, 9),
                item("GPS9", "?", arr.tobytes(), 32, len(rows)))


def test_parse_nested_tree_and_values():
    v = np.array([[100, -200, 300], [1, 2, 3]])
    buf = devc(accl_stream(v, 100, 2))
    tree = klv.parse(buf)
    assert [t.key for t in tree] == ["DEVC"]
    s = tree[0].find("STRM")
    assert [c.key for c in s.children] == ["TSMP", "STNM", "SIUN", "SCAL", "ACCL"]
    a = s.find("ACCL")
    assert (a.type, a.size, a.repeat) == ("s", 6, 2)
    assert klv.values(buf, a).tolist() == v.tolist()
    assert klv.text(buf, s.find("STNM")) == "Accelerometer"


def test_complex_type_and_fixed_point():
    assert klv.expand_type("f[2]Lq") == "ffLq"
    dt = klv.struct_dtype("lllllllSS")
    assert dt.itemsize == 32
    q = item("TEST", "q", struct.pack(">i", 3 * 65536 + 32768))
    node = klv.parse(q)[0]
    assert klv.values(q, node)[0, 0] == pytest.approx(3.5)


def test_scaled_streams_sticky_scal_and_tsmp_times():
    """SCAL given in the first payload only stays in force (sticky); times from packets."""
    v1 = np.array([[981, 0, 0]] * 5)
    v2 = np.array([[0, 981, 0]] * 5)
    p1 = devc(accl_stream(v1, 100, 5), gps9_stream([(48.1, 9.2, 250.0, 1.5, 1.6, 9000,
                                                      3600.5, 1.2, 3)], 1))
    p2 = devc(accl_stream(v2, None, 10))
    from dashvo.telemetry.streams import Payload

    pls = [Payload(p1, 0, len(p1), 0.0, 1.0), Payload(p2, 0, len(p2), 1.0, 2.0)]
    tel = assemble(pls)
    assert tel.warnings == []
    a = tel.streams["ACCL"]
    assert a.count == 10 and a.values.shape == (10, 3)
    assert a.values[0, 0] == pytest.approx(9.81) and a.values[-1, 1] == pytest.approx(9.81)
    assert a.units == ["m/s²"] and a.name == "Accelerometer"
    # 10 samples over 2 s: a line through the payload boundaries
    assert np.allclose(np.diff(a.times), 0.2) and a.times[0] == pytest.approx(0.0)
    g = tel.streams["GPS9"]
    assert assemble(pls, timing="payload").streams["ACCL"].times[5] == pytest.approx(1.0)
    assert g.values[0, :3] == pytest.approx([48.1, 9.2, 250.0])
    assert g.values[0, 7:] == pytest.approx([1.2, 3])
    tr = track_from_telemetry(tel)
    assert tr.source == "GPS9" and len(tr) == 1
    assert tr.utc[0] == pytest.approx(GPS_EPOCH_2000 + 9000 * 86400 + 3600.5)


def test_broken_payload_skipped_others_kept():
    good = devc(accl_stream(np.ones((3, 3), int), 1, 3))
    bad = bytearray(good)
    bad[8 + 12 + 16:8 + 12 + 20] = b"\x01\x02\x03\x04"  # garbage key inside the DEVC
    from dashvo.telemetry.streams import Payload

    tel = assemble([Payload(good, 0, len(good), 0, 1), Payload(bytes(bad), 0, len(bad), 1, 2),
                    Payload(good, 0, len(good), 2, 3)])
    assert tel.streams["ACCL"].count == 6
    assert len(tel.warnings) == 1 and "payload 1" in tel.warnings[0]


def test_gps_fix_of_several_numbers_skips_its_payload():
    """GPSF and GPSP are one number each; a payload that gives several (found by the
    fuzzer) is skipped with a warning, not a TypeError."""
    from dashvo.telemetry.streams import Payload

    def gps5(gpsf: bytes, repeat: int) -> bytes:
        return devc(strm(item("TSMP", "L", struct.pack(">L", 1)),
                         item("GPSF", "L", gpsf, 4, repeat),
                         item("GPSP", "S", struct.pack(">H", 250)),
                         item("SCAL", "l", struct.pack(">5l", 10000000, 10000000, 1000,
                                                       1000, 100), 4, 5),
                         item("GPS5", "l", struct.pack(">5l", 485000000, 85000000, 100000,
                                                       1000, 1000), 20, 1)))

    good, bad = gps5(struct.pack(">L", 3), 1), gps5(struct.pack(">2L", 3, 3), 2)
    tel = assemble([Payload(good, 0, len(good), 0, 1), Payload(bad, 0, len(bad), 1, 2)],
                   keys="all")
    assert tel.streams["GPS5"].count == 1
    assert tel.streams["GPS5"].extra["GPSF"].tolist() == [3.0]
    assert len(tel.warnings) == 1 and "payload 1" in tel.warnings[0]
    assert "GPSF must be one number, not 2" in tel.warnings[0]


def test_gps5_of_too_few_values_is_no_gps_track():
    """GPS5 samples are 5 numbers (lat, lon, alt, 2D and 3D speed); a GPS5 of 2 a sample (the
    fuzzer's had none) is no track: a FormatError that says why, not an IndexError."""
    from dashvo.telemetry.streams import Payload

    buf = devc(strm(item("TSMP", "L", struct.pack(">L", 2)),
                    item("SCAL", "l", struct.pack(">2l", 10000000, 10000000), 4, 2),
                    item("GPS5", "l", struct.pack(">4l", 485000000, 85000000, 485000100,
                                                  85000100), 8, 2)))
    tel = assemble([Payload(buf, 0, len(buf), 0, 1)], keys="all")
    assert tel.streams["GPS5"].values.shape == (2, 2)
    with pytest.raises(FormatError, match="GPS5 has 2 values a sample, too few"):
        track_from_telemetry(tel)


def test_truncated_item_raises():
    buf = devc(accl_stream(np.ones((3, 3), int), 1, 3))
    with pytest.raises(FormatError, match="truncated"):
        klv.parse(buf[:-6])


def test_raw_split_by_repeating_device_id():
    p = devc(accl_stream(np.ones((2, 3), int), 1, 2), dvid=1) + \
        devc(accl_stream(np.ones((1, 3), int), 1, 1), dvid=7, name="Other")
    payloads = read_raw_payloads(p * 3, [])
    assert len(payloads) == 3


def test_raw_split_reads_a_device_id_only_inside_its_devc():
    """Two empty DEVCs followed by a DVID cut short (the fuzzer's input in
    tests/fuzz/regressions): the DVID is not the second DEVC's, so both have none and each is
    a payload; no struct.error."""
    data = b"DEVC\0\0\0\0" * 2 + b"DVIDEC\xfd"
    payloads = read_raw_payloads(data, [])
    assert [(p.start, p.end) for p in payloads] == [(0, 8), (8, 16)]
    # a DVID whose size reaches past its DEVC is cut at the DEVC's end
    p = devc(accl_stream(np.ones((1, 3), int), 1, 1), dvid=3)
    assert len(read_raw_payloads(p + p, [])) == 2


# ---- real data ----
STREAM_FILES = ["fusion", "hero05", "hero06", "hero06+ble", "hero07", "hero11", "hero13", "karma"]


def _ref_rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _gpx_points(path: Path) -> list[tuple]:
    ns = {"g": "http://www.topografix.com/GPX/1/1"}
    out = []
    for p in ET.parse(path).getroot().iterfind(".//g:trkpt", ns):
        out.append((float(p.get("lat")), float(p.get("lon")),
                    float(p.find("g:ele", ns).text), p.find("g:time", ns).text,
                    (p.findtext("fourcc_type") or p.findtext("g:fourcc_type", namespaces=ns)
                     or "")))
    return out


def _utc(s: str) -> float:
    return datetime.fromisoformat(s.replace("Z", "+00:00")).timestamp()


@pytest.mark.parametrize("name", STREAM_FILES)
def test_gps_matches_gopro2gpx_reference(data_dir, name):
    """GPS5 and GPS9 points equal gopro2gpx's CSV and GPX to their printed precision.

    gopro2gpx prints every GPS5 *and* every GPS9 point, so on HERO11 (which records both at
    the same instants) each position appears twice; we compare each stream with the rows of
    its own name, and check that our GPS track (GPS9 preferred) has no duplicates.
    Times: GPS9 carries its own time (days since 2000, s since midnight). GPS5 has one GPSU
    per payload; gopro2gpx spaces the payload's points at a nominal 1/18 s, we at the measured
    rate, so the first point of each payload must match exactly and the others within 15 ms.
    The hero13 reference was made by a gopro2gpx version that took one hour off GPS9 times
    (a local-time slip fixed upstream later; its own tests now assert plain UTC): for that
    file the reference is shifted by exactly 3600 s.
    Karma's reference holds the drone's GPRI points only; the camera records no GPS5/GPS9.
    """
    d = data_dir / "gpmf_streams"
    tel = read_telemetry(d / f"{name}.bin")
    rows = _ref_rows(d / f"{name}.csv")
    gpx = _gpx_points(d / f"{name}.gpx")
    assert len(gpx) == len(rows)
    for key in ("GPS5", "GPS9"):
        ref = [r for r in rows if r["name"] == key]
        s = tel.streams.get(key)
        if s is None:
            assert ref == [], f"{name}: reference has {key} points we did not find"
            continue
        v = s.values
        keep = ~((v[:, 0] == 0) & (v[:, 1] == 0) & (v[:, 2] == 0))  # gopro2gpx drops these
        v = v[keep]
        assert len(v) == len(ref), f"{name} {key}: {len(v)} points, reference {len(ref)}"
        r = np.array([[float(x["latitude"]), float(x["longitude"]), float(x["elevation"]),
                       float(x["speed"])] for x in ref])
        np.testing.assert_allclose(v[:, 0], r[:, 0], rtol=0, atol=5e-8)
        np.testing.assert_allclose(v[:, 1], r[:, 1], rtol=0, atol=5e-8)
        np.testing.assert_allclose(v[:, 2], r[:, 2], rtol=0, atol=5e-4)
        np.testing.assert_allclose(v[:, 3], r[:, 3], rtol=0, atol=5e-4)
        rt = np.array([_utc(x["time"]) for x in ref])
        if key == "GPS9":
            utc = GPS_EPOCH_2000 + v[:, 5] * 86400.0 + v[:, 6]
            shift = 3600.0 if name == "hero13" else 0.0
            np.testing.assert_allclose(utc - rt, shift, rtol=0, atol=1e-6)
        else:
            pay = s.extra["payload"]
            first = np.searchsorted(pay, pay)
            utc = (s.extra["GPSU"] + (s.times - s.times[first]))[keep]
            k0 = (s.extra["index_in_payload"] == 0)[keep]
            np.testing.assert_allclose(utc[k0], rt[k0], rtol=0, atol=1e-6)
            assert np.max(np.abs(utc - rt)) < 0.015
        g = [p for p in gpx if p[4] == key] if any(p[4] for p in gpx) else gpx
        assert len(g) == len(ref)
        np.testing.assert_allclose(np.array([p[:3] for p in g]), r[:, :3], rtol=0, atol=5e-4)
    if "GPS9" in tel.streams or "GPS5" in tel.streams:
        tr = track_from_telemetry(tel, min_fix=0, max_dop=None)
        n9 = sum(r["name"] == "GPS9" for r in rows)
        # the reference keeps jumps to stale positions (hero06: 13 points without a fix, 2.4 km
        # off); dashvo drops them as implausible and counts them
        assert len(tr) + tr.stats["implausible"] == (n9 or sum(r["name"] == "GPS5" for r in rows))
        assert tr.stats["implausible"] <= 0.05 * len(tr)
        assert len(np.unique(tr.t)) == len(tr)


def test_max_heromode_matches_py_gpmf_parser(data_dir):
    """Sample counts and first values equal gopro's own C parser (py-gpmf-parser binding)."""
    pgp = pytest.importorskip("py_gpmf_parser.gopro_telemetry_extractor",
                              reason="py-gpmf-parser not installed (no wheel for this Python?)")
    path = data_dir / "gopro" / "max-heromode.mp4"
    tel = read_telemetry(path)
    ex = pgp.GoProTelemetryExtractor(str(path))
    ex.open_source()
    try:
        for key in ("GPS5", "ACCL", "GYRO", "CORI"):
            ref, ref_t = ex.extract_data(key)
            ours = tel.streams[key]
            assert ours.count == len(ref) == len(ours.values), key
            np.testing.assert_allclose(ours.values[:5], ref[:5], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(ours.values[-1], ref[-1], rtol=1e-12, atol=1e-12)
            # times: both on the track's clock, within a fraction of a sample period
            assert abs(ours.times[0] - ref_t[0]) < 0.1
    finally:
        ex.close()
    assert tel.streams["GPS5"].count == 191


def test_max_heromode_times_on_video_clock(data_dir):
    tel = read_telemetry(data_dir / "gopro" / "max-heromode.mp4")
    assert tel.n_payloads == 11 and tel.duration_s == pytest.approx(10.543)
    for key, rate in (("ACCL", 197.5), ("GYRO", 197.5), ("GPS5", 18.2), ("CORI", 29.97)):
        s = tel.streams[key]
        assert np.all(np.diff(s.times) > 0)
        assert s.rate_hz == pytest.approx(rate, rel=0.01)
        assert -0.05 < s.times[0] < 0.1 and 10.4 < s.times[-1] < 10.6
    # CORI is sampled per video frame: 316 samples over the 315-frame clip at 29.97 fps
    assert tel.streams["CORI"].count == 316


def test_video_without_gpmf_is_a_clear_error(data_dir):
    with pytest.raises(FormatError, match="no GoPro GPMF metadata track"):
        read_telemetry(data_dir / "dashcam" / "solidWhiteRight.mp4")


def test_truncated_raw_file_keeps_complete_payloads(data_dir, tmp_path):
    full = (data_dir / "gpmf_streams" / "hero07.bin").read_bytes()
    cut = tmp_path / "cut.bin"
    cut.write_bytes(full[: len(full) // 2])
    whole, part = read_telemetry(data_dir / "gpmf_streams" / "hero07.bin"), read_telemetry(cut)
    assert any("truncated" in w for w in part.warnings)
    assert 0 < part.streams["GPS5"].count < whole.streams["GPS5"].count
    n = part.streams["ACCL"].count
    np.testing.assert_array_equal(part.streams["ACCL"].values, whole.streams["ACCL"].values[:n])
    tiny = tmp_path / "tiny.bin"
    tiny.write_bytes(full[:100])
    with pytest.raises(FormatError, match="no readable GPMF payload"):
        read_telemetry(tiny)
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"\x00\x01garbage" * 20)
    with pytest.raises(DashvoError):
        read_telemetry(junk)


def test_gps_never_locked_other_streams_kept(data_dir):
    from dashvo.telemetry.gpx import load_gps_track

    path = data_dir / "gpmf_streams" / "hero06+ble.bin"
    tel = read_telemetry(path)
    assert tel.streams["ACCL"].count > 2000
    tr = track_from_telemetry(tel)
    assert len(tr) == 0 and tr.stats["no_fix"] == tr.stats["total"] == 199
    with pytest.raises(FormatError, match="never locked"):
        load_gps_track(path)


def test_raw_payload_from_sample_folder(data_dir):
    tel = read_telemetry(data_dir / "gopro" / "hero5.raw")
    assert tel.n_payloads == 1
    assert tel.streams["GPS5"].count == 18 and tel.streams["GYRO"].count == 399


@pytest.mark.parametrize("name", ["hero11", "hero13", "hero05", "hero07"])
def test_raw_file_times_follow_the_gps_clock(data_dir, name):
    """Raw files: STMP-based (HERO11/13) or nominal-payload (HERO5/7) times run with the
    GPS's own UTC clock: slope 1 within 0.2 %, typical residual below 0.06 s."""
    tr = track_from_telemetry(read_telemetry(data_dir / "gpmf_streams" / f"{name}.bin"), 0, None)
    slope, icpt = np.polyfit(tr.t, tr.utc, 1)
    assert slope == pytest.approx(1.0, abs=2e-3)
    assert np.median(np.abs(tr.utc - (slope * tr.t + icpt))) < 0.06


def test_empt_marker_counted():
    from dashvo.telemetry.streams import Payload

    full = devc(accl_stream(np.ones((4, 3), int), 1, 4))
    empty = devc(strm(item("TSMP", "L", struct.pack(">L", 4)), item("EMPT", "L",
                      struct.pack(">L", 1)), item("ACCL", "s", b"", 6, 0)))
    tel = assemble([Payload(full, 0, len(full), 0, 1), Payload(empty, 0, len(empty), 1, 2),
                    Payload(full, 0, len(full), 2, 3)])
    a = tel.streams["ACCL"]
    assert a.count == 8 and a.empty_payloads == 1 and tel.warnings == []
    assert a.values.shape == (8, 3) and np.all(np.diff(a.times) > 0)


ALL_FILES = ["gopro/Fusion.raw", "gopro/hero5.raw", "gopro/hero6.raw", "gopro/hero6+ble.raw",
             "gopro/karma.raw", "gopro/karma.mp4", "gopro/max-heromode.mp4",
             *(f"gpmf_streams/{n}.bin" for n in ("fusion", "hero05", "hero06", "hero06+ble",
                                                  "hero07", "hero11", "hero13", "karma"))]


@pytest.mark.parametrize("name", ALL_FILES)
def test_every_stream_decodes_with_keys_all(data_dir, name):
    """FourCC and text streams (SCEN, FWVS, LINF, ...) come out as text, numbers as arrays."""
    tel = read_telemetry(data_dir / name, keys="all")
    for key, s in tel.streams.items():
        assert (s.values is not None) or (s.text is not None) or not s.count, key
        if s.text is not None:
            assert all(isinstance(t, str) for t in s.text)
        elif s.count:
            assert len(s.times) == len(s.values) == s.count, key


def test_one_payload_with_stmp_spreads_its_samples(data_dir):
    """Fusion.raw holds one payload: its 197 ACCL samples were all put at 0.0034 s."""
    acc = read_telemetry(data_dir / "gopro/Fusion.raw").streams["ACCL"]
    dt = np.diff(acc.times)
    assert acc.count == 197 and np.all(dt > 0)
    assert dt.max() == pytest.approx(dt.min())  # evenly, at the nominal payload length
    assert acc.times[-1] - acc.times[0] == pytest.approx(1.001 * 196 / 197)


def test_karma_drone_gps_is_read_from_gpri(data_dir):
    """Karma writes its GPS as GPRI; the track agrees with the reference GPX of karma.bin."""
    from dashvo.telemetry.gps import geodetic_to_enu, track_from_telemetry
    from dashvo.telemetry.gpx import read_gpx

    tr = track_from_telemetry(read_telemetry(data_dir / "gopro/karma.mp4"))
    assert tr.source == "GPRI" and len(tr) == 47 and tr.stats["kept"] == 47
    ref = read_gpx(data_dir / "gpmf_streams/karma.gpx")
    ours = geodetic_to_enu(tr.lat, tr.lon, tr.alt, ref.lat[0], ref.lon[0], ref.alt[0])
    theirs = geodetic_to_enu(ref.lat, ref.lon, ref.alt, ref.lat[0], ref.lon[0], ref.alt[0])
    nearest = np.min(np.linalg.norm(theirs[:, None, :2] - ours[None, :, :2], axis=2), axis=1)
    assert nearest.max() < 3.0  # every reference point lies on our track
    assert np.all(np.diff(tr.t) > 0) and np.nanmax(tr.speed2d) < 20


def test_mp4_reader_skips_the_other_streams(data_dir):
    """Only the metadata track is read from the file, not the video around it."""
    path = data_dir / "gopro/max-heromode.mp4"

    def rchar() -> int:
        with open("/proc/self/io") as f:
            return int(next(ln for ln in f if ln.startswith("rchar")).split()[1])

    before = rchar()
    read_telemetry(path)
    assert rchar() - before < 0.5 * path.stat().st_size
