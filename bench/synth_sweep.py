"""The metric run on synthetic drives with camera set-ups the shared data does not have.

    python bench/synth_sweep.py [--setups fps15 wide120 ...] [--seeds 1 2] [--duration 10]
        [--directions] [--dashvo-arg=--config=x.toml ...] [--work DIR]

The shared drives are three KITTI cameras (about 720 px focal length at 1240 px, 1.65 m up,
level), a GoPro walk and a dashcam clip without ground truth. Footage of other cameras has
other frame rates, sizes, fields of view, heights and pitches. Here `dashvo synth` renders a
drive per set-up (the same road, kerbs, markings, buildings and trees; exact ground truth,
pinhole, no distortion) and `dashvo run --camera-height H` (the rendered height) measures it;
each row prints the metric path and speed errors against the rendered poses, the camera pitch
and roll the run estimated against the rendered ones, and the road points it used.
`--directions` also runs each drive's windows again with the default configuration
(bench/motion.py's recorder) and prints the median error of the essential matrix's direction
of travel in elevation (up positive): a window's road normal is set perpendicular to it, so
it decides the pitch and, through it, the length (about 1-2 % per 0.1 deg on KITTI).

Synthetic images are not real footage: this shows how the method behaves across set-ups,
it does not replace the real drives of bench/accuracy.py in a claim about accuracy.
"""

from __future__ import annotations

import argparse
import json
import shlex
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


@dataclass(frozen=True)
class Setup:
    """One camera set-up of `dashvo synth` (its options of the same names)."""

    name: str
    fps: float = 30.0
    width: int = 640
    height: int = 360
    hfov: float = 70.0
    camera_height: float = 1.5
    pitch: float = 0.0
    shake: float = 0.0
    speed_scale: float = 1.0  # the drive's speeds (6-13 m/s) and road radii times this


SETUPS = (
    Setup("base"),
    Setup("fps15", fps=15.0),
    Setup("fps60", fps=60.0),
    Setup("720p", width=1280, height=720),
    Setup("square", width=480, height=480, pitch=3.0),
    Setup("narrow45", hfov=45.0),
    Setup("wide100", hfov=100.0),
    Setup("wide120", hfov=120.0),
    Setup("low1.0", camera_height=1.0),
    Setup("high2.5", camera_height=2.5),
    Setup("pitch-3", pitch=-3.0),
    Setup("pitch15", pitch=15.0),
    Setup("shake2", pitch=3.0, shake=2.0),
    # highway speeds (15-33 m/s): the road moves 2.5 times as far between frames
    Setup("highway20", fps=20.0, speed_scale=2.5),
    Setup("highway30", fps=30.0, speed_scale=2.5),
)


def render(setup: Setup, seed: int, duration: float, out: Path) -> None:
    from dashvo.synth.generate import synthesize

    synthesize(out, seed=seed, duration=duration, fps=setup.fps, width=setup.width,
               height=setup.height, hfov_deg=setup.hfov, cam_height=setup.camera_height,
               pitch_deg=setup.pitch, shake_deg=setup.shake, speed_scale=setup.speed_scale,
               workers=1)


def measure(seq: Path, setup: Setup, out: Path, extra: list[str]) -> dict:
    """summary.json of `dashvo run SEQ --camera-height H` (through the command line, as a
    user runs it)."""
    from dashvo.cli.main import main

    code = main(["run", str(seq), "--camera-height", str(setup.camera_height), "--out",
                 str(out), "-q", *extra])
    if code != 0:
        raise RuntimeError(f"dashvo run exited with {code}")
    return json.loads((out / "summary.json").read_text())


def direction_elevation_error(seq: Path) -> float:
    """Median over windows (that moved 5 cm or more) of the elevation of the essential
    matrix's direction of travel minus the ground truth's, degrees (up positive)."""
    from motion import record_windows

    from dashvo.config import load_config
    from dashvo.motion.essential import estimate_motion

    poses = np.loadtxt(seq / "poses.txt").reshape(-1, 3, 4)
    cfg = load_config().motion
    errors = []
    for a, b, p0, p1, K in record_windows(seq):
        Ra = poses[a, :, :3]
        c = Ra.T @ (poses[b, :, 3] - poses[a, :, 3])  # camera b's centre in camera a's frame
        if np.linalg.norm(c) < 0.05:
            continue
        m = estimate_motion(p0, p1, K, cfg)
        if m.moved:
            errors.append(_elevation(m.direction) - _elevation(c))
    return float(np.median(errors)) if errors else float("nan")


def _elevation(d: np.ndarray) -> float:
    """Elevation (deg, up positive) of a direction in camera coordinates (y down)."""
    return float(np.degrees(-np.arcsin(d[1] / np.linalg.norm(d))))


def _row(setup: Setup, seed: int, s: dict, elevation: float | None, seconds: float,
         mean_speed: float) -> dict:
    sp = s["speed"]
    v = sp.get("vs_ground_truth") or {}
    sm = v.get("smoothed") or {}
    return {"setup": setup.name, "seed": seed, "mean_speed": mean_speed,
            "path_pct": 100 * v.get("path_length_error", float("nan")),
            "speed_err_pct": 100 * sm.get("median_relative_error", float("nan")),
            "speed_r": sm.get("correlation", float("nan")),
            "pitch_err_deg": sp.get("camera_pitch_deg_median", float("nan")) - setup.pitch,
            "roll_deg": sp.get("camera_roll_deg_median", float("nan")),
            "road_points": sp.get("median_road_points", float("nan")),
            "elevation_err_deg": float("nan") if elevation is None else elevation,
            "warnings": len(s.get("warnings", [])), "seconds": seconds}


HEADER = (f"{'setup':9} {'seed':>4} {'fps':>4} {'size':>9} {'hfov':>4} {'h_m':>4} {'pitch':>5} "
          f"{'m/s':>4} "
          f"{'path%':>6} {'v_err%':>6} {'v_r':>5} {'dPitch':>6} {'roll':>6} {'dElev':>6} "
          f"{'pts':>4} {'warn':>4} {'s':>4}")


def _print_row(setup: Setup, r: dict) -> None:
    print(f"{setup.name:9} {r['seed']:4d} {setup.fps:4.0f} {setup.width:4d}x{setup.height:<4d} "
          f"{setup.hfov:4.0f} {setup.camera_height:4.1f} {setup.pitch:5.1f} "
          f"{r['mean_speed']:4.1f} "
          f"{r['path_pct']:+6.1f} {r['speed_err_pct']:6.1f} {r['speed_r']:5.2f} "
          f"{r['pitch_err_deg']:+6.3f} {r['roll_deg']:+6.3f} {_signed(r['elevation_err_deg'])} "
          f"{r['road_points']:4.0f} {r['warnings']:4d} {r['seconds']:4.0f}", flush=True)


def _signed(value: float) -> str:
    return f"{value:+6.3f}" if np.isfinite(value) else f"{'—':>6}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    names = [s.name for s in SETUPS]
    ap.add_argument("--setups", nargs="+", choices=names, default=names, metavar="SETUP",
                    help=f"set-ups to run (default all: {' '.join(names)})")
    ap.add_argument("--seeds", nargs="+", type=int, default=[1],
                    help="scene seeds of dashvo synth (default 1)")
    ap.add_argument("--duration", type=float, default=10.0, help="seconds per drive")
    ap.add_argument("--directions", action="store_true",
                    help="also the direction of travel's elevation error (a second run)")
    ap.add_argument("--dashvo-arg", action="append", default=[], metavar="ARG",
                    help="appended to every dashvo run (split like a shell line)")
    ap.add_argument("--work", metavar="DIR", help="keep the drives and runs here")
    ap.add_argument("--json", metavar="FILE", help="save the rows here")
    args = ap.parse_args()
    extra = [a for arg in args.dashvo_arg for a in shlex.split(arg)]
    chosen = [s for s in SETUPS if s.name in args.setups]
    print("columns: m/s the drive's mean speed; path% metric path vs the rendered poses; "
          "v_err% median relative speed error; v_r its correlation; dPitch estimated minus "
          "rendered camera pitch (deg, down positive); roll estimated (rendered 0); dElev "
          "direction of travel's elevation error (deg, --directions); pts median road points "
          "a window")
    print(HEADER)
    rows = []
    with tempfile.TemporaryDirectory(dir=args.work) as tmp:
        for setup in chosen:
            for seed in args.seeds:
                seq = Path(tmp) / f"{setup.name}-{seed}"
                t = time.perf_counter()
                try:
                    render(setup, seed, args.duration, seq)
                    s = measure(seq, setup, Path(tmp) / f"{setup.name}-{seed}.run", extra)
                    elev = direction_elevation_error(seq) if args.directions else None
                except Exception as exc:  # one failed drive must not end the sweep
                    print(f"{setup.name:9} {seed:4d} FAILED: {type(exc).__name__}: {exc}")
                    continue
                meta = json.loads((seq / "metadata.json").read_text())
                r = _row(setup, seed, s, elev, time.perf_counter() - t,
                         meta["speed_mps"]["mean"])
                _print_row(setup, r)
                rows.append(r)
    paths = [r["path_pct"] for r in rows if np.isfinite(r["path_pct"])]
    if paths:
        inside = sum(abs(p) <= 3.0 for p in paths)
        print(f"\npath error: median {statistics.median(paths):+.1f} %, range "
              f"{min(paths):+.1f} to {max(paths):+.1f} %; within 3 % in {inside} of "
              f"{len(paths)} drives")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
