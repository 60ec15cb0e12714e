"""report.html in a real browser (headless Chromium from file://), `dashvo report`, and the
Rerun recording read back with rerun's own reader.

The browser checks: no console message at all (an uncaught error or a console.error would
show), the script ran and drew its plots (the DOM after scripts: the status line, one SVG
per plot with its curves), and the screenshot is not blank (the path's blue is on it).
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from dashvo.cli.main import main
from dashvo.report.html import thin


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        found = shutil.which(name)
        if found:
            return found
    pytest.skip("no Chromium found (Debian: apt-get install chromium)")


def open_in_chromium(page: Path, tmp: Path, height: int = 2400) -> tuple[str, list[str], Path]:
    """(DOM after the scripts ran, console messages, screenshot PNG) of `page` opened from
    file:// in headless Chromium."""
    exe = _chromium()
    base = [exe, "--headless", "--disable-gpu", "--no-first-run", "--enable-logging=stderr",
            "--v=0", "--virtual-time-budget=4000", f"--user-data-dir={tmp / 'profile'}",
            f"--window-size=1200,{height}"]
    if os.geteuid() == 0:  # Chromium's sandbox refuses to run as root
        base.append("--no-sandbox")
    url = page.resolve().as_uri()
    dom = subprocess.run(base + ["--dump-dom", url], capture_output=True, text=True,
                         timeout=120)
    shot = tmp / "shot.png"
    snap = subprocess.run(base + [f"--screenshot={shot}", url], capture_output=True,
                          text=True, timeout=120)
    console = [line for line in (dom.stderr + snap.stderr).splitlines() if ":CONSOLE" in line]
    assert dom.returncode == 0 and snap.returncode == 0, dom.stderr[-2000:]
    return dom.stdout, console, shot


def _check_page(page: Path, tmp: Path, plots: int) -> np.ndarray:
    dom, console, shot = open_in_chromium(page, tmp)
    assert console == [], console
    assert f'data-plots="{plots}"' in dom and f"{plots} plots rendered" in dom
    assert dom.count('class="plot"') == plots
    assert len(re.findall(r'<path d="M[0-9.]+ [0-9.]+L', dom)) >= plots  # curves drawn
    img = cv2.imread(str(shot))
    assert img is not None and img.std() > 20  # not blank
    blue = np.all(np.abs(img.astype(int) - (180, 119, 31)) < 40, axis=2)  # BGR of #1f77b4
    assert blue.sum() > 500
    return img


def test_the_browser_check_sees_a_script_error(tmp_path):
    """Control: the same check fails on a page whose script throws."""
    page = tmp_path / "bad.html"
    page.write_text("<html><body><script>throw new Error('boom');</script></body></html>")
    _, console, _ = open_in_chromium(page, tmp_path, height=200)
    assert any("Uncaught Error: boom" in line for line in console)


def test_thinning_keeps_ends_and_state_changes():
    keep = np.zeros(20000, bool)
    keep[[7, 12345]] = True
    k = thin(20000, keep, max_points=1000)
    assert len(k) <= 1003 and {0, 7, 12345, 19999} <= set(k.tolist())
    assert list(thin(5)) == [0, 1, 2, 3, 4]


@pytest.fixture(scope="module")
def kitti_run(data_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("kitti") / "run"
    rrd = out.parent / "run.rrd"
    args = ["run", str(data_dir / "kitti/seq00_200"), "--camera-height", "1.65", "--out",
            str(out), "--quiet"]
    try:
        import rerun  # noqa: F401

        args += ["--rerun", str(rrd)]
    except ImportError:
        rrd = None
    assert main(args) == 0
    return out, rrd


def test_kitti_report_opens_in_chromium(kitti_run, tmp_path):
    out, _ = kitti_run
    page = out / "report.html"
    text = page.read_text()
    assert "<script src" not in text and "http://" not in text.replace(
        "http://www.w3.org/2000/svg", "")  # nothing to fetch: opens offline
    assert "Against ground truth" in text and "leaflet" not in text.lower()  # no GPS, no map
    # KITTI 00's first 14 poses are a constant-motion fill, said beside the figures
    assert "poses 0-13 repeat one motion exactly" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["evaluation"]["reference_fill"][0]["last"] == 13
    assert "ground truth" in (out / "speed_reference.csv").read_text()
    _check_page(page, tmp_path, plots=2)  # path, speed with ground truth
    frames = json.loads((out / "frames/frames.json").read_text())["frames"]
    assert [f["role"] for f in (frames[0], frames[-1])] == ["start", "end"]
    assert 3 <= len(frames) <= 6 and frames[-1]["frame"] == 199
    assert all((out / "frames" / f["file"]).stat().st_size < 40_000 for f in frames)
    assert page.stat().st_size < 600_000


def test_dashvo_report_rebuilds_the_page(kitti_run, tmp_path, capsys):
    out, _ = kitti_run
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "report.html").unlink()
    assert main(["report", str(copy)]) == 0
    assert (copy / "report.html").read_text() == (out / "report.html").read_text()
    assert main(["report", str(tmp_path / "nothing")]) == 2
    assert "summary.json" in capsys.readouterr().err


def test_gopro_report_with_gps_opens_in_chromium(data_dir, tmp_path, capsys):
    """The GoPro walk with its GPS, the gyro and the fusion: the page shows each, with the
    figures of summary.json, and so does the run's own report on the terminal."""
    out = tmp_path / "run"
    assert main(["run", str(data_dir / "gopro/max-heromode.mp4"), "--gps", "auto", "--imu",
                 "auto", "--fuse", "gps", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    page = out / "report.html"
    text = page.read_text()
    from dashvo.report.html import _ASSETS

    leaflet = (_ASSETS / "leaflet.js").read_text()
    assert "Path against GPS" in text and leaflet[:300] in text  # inlined for the map
    s = json.loads((out / "summary.json").read_text())
    assert "GPS fusion" in text and f"RMS {s['fusion']['gps_residual_m']['rms']:.2f} m" in text
    assert f"GPS speed delay</th><td>{s['gps']['speed_lag_s']:+.2f} s" in text
    assert (f"speed r {s['gps']['speed_corr']:.2f} against the GPS speed "
            f"({s['gps']['speed_corr_at_lag']:.2f} at its delay of "
            f"{s['gps']['speed_lag_s']:+.2f} s)") in printed
    assert "Orientation against the camera's IMU" in text
    assert f"RMS {s['rotation_check']['heading_error_rms_deg']:.3f}°" in text
    assert f"prior {s['imu']['windows']['prior']}" in text
    _check_page(page, tmp_path, plots=3)  # path, speed with GPS, path over the GPS track


def test_rerun_recording_reads_back(kitti_run):
    """The .rrd of the run passes Rerun's own check (`rerun rrd verify`: it loads and is
    interpreted correctly) and, read back with rerun's reader, holds every frame's pose,
    image and features, the trajectory and the speed of speed.csv."""
    pytest.importorskip("rerun", reason="rerun-sdk (the viewer extra) is not installed")
    from rerun.chunk import RrdReader

    out, rrd = kitti_run
    verify = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", str(rrd)],
                            capture_output=True, text=True, timeout=300)
    assert verify.returncode == 0 and "verified without error" in verify.stdout + verify.stderr
    store = RrdReader(rrd).store()
    rows: dict[str, int] = {}
    speeds: list[float] = []
    labels: list[str] = []
    for chunk in store.stream():
        path = chunk.entity_path
        rows[path] = rows.get(path, 0) + chunk.num_rows
        batch = chunk.to_record_batch()
        names = batch.schema.names
        scalars = [n for n in names if n.endswith(":scalars")]
        if path == "/speed/smoothed" and scalars:
            speeds += [float(v[0]) for v in batch.column(names.index(scalars[0])).to_pylist()]
        ids = [n for n in names if n.endswith(":labels")]
        if path == "/world/camera/image/features" and ids:
            labels += [x for v in batch.column(names.index(ids[0])).to_pylist() if v for x in v]
    for entity in ("/world/camera/image", "/world/camera/image/features",
                   "/tracking/live"):
        assert rows.get(entity, 0) >= 200, (entity, rows)
    assert rows.get("/world/camera", 0) >= 400  # streamed poses, then the final ones
    assert rows.get("/world/trajectory", 0) == 1
    with open(out / "speed.csv", newline="") as f:
        want = [float(r["smoothed_speed"]) for r in csv.DictReader(f)]
    # speed.csv keeps 6 significant digits: up to 5e-6 relative
    np.testing.assert_allclose(sorted(speeds), sorted(want), rtol=5e-6)
    assert all(s.isdigit() for s in labels) and len(set(labels)) > 200  # feature ids


def test_frame_strip_keeps_start_end_and_the_worst_frames_apart():
    """Streaming 600 frames keeps 6 thumbnails: the start, the end and the 4 frames with the
    fewest features followed, no two of them within 1 s (the worse one of a stretch wins)."""
    from types import SimpleNamespace

    from dashvo.config import Config
    from dashvo.features.track import FeatureTracker, TrackStats
    from dashvo.input.frames import Frame
    from dashvo.report.frame_strip import FrameStrip

    cfg = Config()
    rng = np.random.default_rng(0)
    image = cv2.GaussianBlur(rng.integers(0, 255, (240, 320), dtype=np.uint8), (0, 0), 1.5)
    tracker = FeatureTracker(320, 240, cfg.detect, cfg.track)
    tracker.process(image, 0)
    vo = SimpleNamespace(tracker=tracker)
    followed = np.full(600, 150)
    followed[[100, 105, 300, 450, 451, 530]] = [40, 30, 60, 20, 25, 50]  # at 10 fps
    strip = FrameStrip(worst=4, spacing_s=1.0, width=160)
    for i, n in enumerate(followed):
        stats = TrackStats(tracked=int(n), live=tracker.alive.sum())
        strip.on_frame(Frame(i, i / 10, image), SimpleNamespace(stats=stats), vo)
    kept = strip.thumbnails()
    assert [(t.role, t.frame) for t in kept] == [
        ("start", 0), ("worst", 105), ("worst", 300), ("worst", 450), ("worst", 530),
        ("end", 599)]
    img = cv2.imdecode(np.frombuffer(kept[1].jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (120, 160, 3)
    colour = img.max(axis=2).astype(int) - img.min(axis=2) > 80  # the frame itself is grey
    assert colour.sum() > 20  # the features are drawn


def test_lost_stretches_are_marked_on_the_path_and_over_time(kitti_run, tmp_path):
    """The run's trajectory.csv with frames 60-80 lost: the page draws them in red on the
    path and as a band over the speed (the real runs above lose no frame)."""
    out, _ = kitti_run
    copy = tmp_path / "lost"
    shutil.copytree(out, copy)
    with open(copy / "trajectory.csv", newline="") as f:
        rows = list(csv.reader(f))
    state = rows[0].index("state")
    for r in rows[61:82]:
        r[state] = "lost"
    with open(copy / "trajectory.csv", "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(rows)
    assert main(["report", str(copy)]) == 0
    dom, console, _ = open_in_chromium(copy / "report.html", tmp_path)
    assert console == []
    red = re.findall(r'<path d="(M[^"]+)" fill="none" stroke="#d62728"', dom)
    assert len(red) == 1 and red[0].count("L") >= 20  # one stretch of 21 frames
    assert len(re.findall(r'<rect [^>]*fill="#d62728"', dom)) == 1  # its band over time
