"""`dashvo telemetry` end to end."""

from __future__ import annotations

import csv
import json

import pytest

from dashvo.cli.main import main


def run(capsys, *argv):
    code = main(["telemetry", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def test_max_heromode_exports(data_dir, tmp_path, capsys):
    video = data_dir / "gopro" / "max-heromode.mp4"
    gpx, csv_p, js, sens = (tmp_path / "t.gpx", tmp_path / "t.csv", tmp_path / "t.json",
                            tmp_path / "sensors")
    code, out, err = run(capsys, video, "--gpx", gpx, "--csv", csv_p, "--json", js,
                         "--sensors-csv", sens)
    assert code == 0, err
    assert "GPS (GPS5): 191 of 191 points kept" in out and "ACCL" in out
    gpxpy = pytest.importorskip("gpxpy")
    g = gpxpy.parse(gpx.read_text())
    pts = [p for t in g.tracks for s in t.segments for p in s.points]
    assert len(pts) == 191
    assert pts[0].time.year == 2019 and pts[0].latitude == pytest.approx(33.12677)
    rows = list(csv.DictReader(csv_p.open()))
    assert len(rows) == 191 and float(rows[0]["lat"]) == pytest.approx(33.12677)
    summary = json.loads(js.read_text())
    assert summary["gps"]["points"] == 191 and summary["streams"]["GYRO"]["samples"] == 2082
    assert "camera: GoPro Max, wide lens, 137.4 deg diagonal; stabilised" in out
    assert summary["camera"] == {"model": "GoPro Max", "lens": "W", "lens_mode": "wide",
                                 "diagonal_fov_deg": 137.39, "stabilised": True}
    assert 13.0 < summary["gps"]["path_length_m"] < 14.5
    counts = {p.stem: sum(1 for _ in p.open()) - 1 for p in sens.glob("*.csv")}
    assert counts == {"ACCL": 2082, "GYRO": 2082, "CORI": 316}
    # existing files are kept unless --overwrite
    before = gpx.read_bytes()
    code, out, err = run(capsys, video, "--gpx", gpx)
    assert code == 2 and "exists" in err and gpx.read_bytes() == before
    code, _, _ = run(capsys, video, "--gpx", gpx, "--overwrite")
    assert code == 0


def test_video_without_telemetry_exits_2_with_one_line(data_dir, capsys):
    code, out, err = run(capsys, data_dir / "dashcam" / "solidWhiteRight.mp4")
    assert code == 2
    assert len(err.strip().splitlines()) == 1
    assert "no GoPro GPMF metadata track" in err and "Traceback" not in err


def test_missing_file_exits_2(tmp_path, capsys):
    code, _, err = run(capsys, tmp_path / "nope.mp4")
    assert code == 2 and "no such file" in err


def test_gps_never_locked_reports_and_keeps_sensors(data_dir, tmp_path, capsys):
    raw = data_dir / "gpmf_streams" / "hero06+ble.bin"
    code, out, _ = run(capsys, raw)
    assert code == 0 and "GPS never locked" in out
    code, out, err = run(capsys, raw, "--gpx", tmp_path / "x.gpx", "--sensors-csv", tmp_path)
    assert code == 2 and "never locked" in err
    assert not (tmp_path / "x.gpx").exists() and (tmp_path / "ACCL.csv").exists()


def test_quality_thresholds(data_dir, tmp_path, capsys):
    """All points: as many as gopro2gpx exports from the file (its hero07.csv, an independent
    reader). The split under the default filter (1005 kept, 544 without a 3D fix, 218 with
    DOP > 5) is a regression snapshot of this reader's filter, not an independent figure;
    what must hold is that the parts add up to all points."""
    import re

    raw = data_dir / "gpmf_streams" / "hero07.bin"
    with open(data_dir / "gpmf_streams" / "hero07.csv") as f:
        total = sum(1 for _ in csv.DictReader(f))
    code, out, _ = run(capsys, raw, "--csv", tmp_path / "a.csv")
    m = re.search(r"(\d+) of (\d+) points kept .*dropped (\d+) without fix, (\d+) with poor "
                  r"DOP, (\d+) empty, (\d+) impossible", out)
    assert code == 0 and m, out
    kept, n, *dropped = map(int, m.groups())
    assert n == total and kept + sum(dropped) == total
    assert (kept, *dropped) == (1005, 544, 218, 0, 0)  # regression snapshot
    code, out, _ = run(capsys, raw, "--csv", tmp_path / "b.csv", "--min-fix", "0",
                       "--max-dop", "-1")
    assert code == 0 and f"{total} of {total} points kept" in out
    assert sum(1 for _ in (tmp_path / "b.csv").open()) == total + 1


def test_truncated_file_warns_and_goes_on(data_dir, tmp_path, capsys):
    data = (data_dir / "gpmf_streams" / "hero05.bin").read_bytes()
    cut = tmp_path / "cut.bin"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    code, out, err = run(capsys, cut, "--gpx", tmp_path / "c.gpx")
    assert code == 0 and "warning" in err and "truncated" in err
    assert (tmp_path / "c.gpx").exists()
