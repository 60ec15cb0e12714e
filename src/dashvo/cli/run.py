"""`dashvo run`: trajectory of a video, image folder or KITTI sequence."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run", help="estimate the camera trajectory of a video or image sequence",
        description="Estimate the camera's trajectory from one video (mp4/mov/avi/mkv), image "
                    "folder or KITTI sequence folder, and write it as TUM, KITTI and CSV files, "
                    "a top-down plot and summary.json.")
    p.add_argument("input", help="video file, image folder, or KITTI sequence folder")
    p.add_argument("--out", metavar="DIR",
                   help="output folder (default: ./<input name>-dashvo); must be empty or new")
    p.add_argument("--overwrite", action="store_true", help="replace files in a non-empty --out")
    p.add_argument("--camera", metavar="FILE",
                   help="camera file: OpenCV YAML/JSON, ROS camera_info YAML or KITTI calib.txt")
    p.add_argument("--fov", type=float, metavar="DEG",
                   help="horizontal field of view for a guessed camera when there is no camera "
                        "file (default 70)")
    p.add_argument("--fps", type=float, help="frame rate of an image folder without times.txt")
    p.add_argument("--config", metavar="FILE", help="TOML file overriding the preset")
    p.add_argument("--preset", default="paper", help="base configuration preset (default paper)")
    p.add_argument("--max-frames", type=int, metavar="N", help="process at most N frames")
    p.add_argument("--camera-height", type=float, metavar="METRES",
                   help="camera height above the road: enables metric visual speedometry")
    p.add_argument("--camera-pitch", type=float, metavar="DEG",
                   help="camera pitch (down positive) for the speedometry's horizon")
    p.add_argument("--speedometry", choices=["auto", "on", "off"], default="auto",
                   help="visual speedometry (auto: on when --camera-height is given)")
    p.add_argument("--gps", metavar="auto|FILE",
                   help="verify against GPS: 'auto' for the video's own GoPro GPS, or a .gpx/.csv")
    p.add_argument("--ground-truth", metavar="FILE",
                   help="reference trajectory (TUM, KITTI, EuRoC) to evaluate against")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar, no report")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dashvo.config import load_config
    from dashvo.errors import ConfigError
    from dashvo.outputs import prepare_output_dir
    from dashvo.report.summary import write_run_outputs
    from dashvo.runner import run_pipeline

    from .progress import make_progress

    cfg = load_config(args.config, args.preset)
    if args.max_frames is not None:
        if args.max_frames < 1:
            raise ConfigError("--max-frames must be at least 1")
        cfg.input.max_frames = args.max_frames
    inp = Path(args.input)
    out = Path(args.out) if args.out else Path.cwd() / f"{inp.stem or inp.name}-dashvo"
    # Refuse a used output folder before spending time on the run; create it only at the end.
    if out.exists():
        prepare_output_dir(out, args.overwrite)
    update, close = make_progress(inp.name, args.quiet)
    try:
        result = run_pipeline(inp, cfg, args.camera, args.fov, args.fps, progress=update)
    finally:
        close()
    prepare_output_dir(out, overwrite=True)
    files = write_run_outputs(result, out)
    if not args.quiet:
        _report(result, files, out)
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    return 0


def _report(result, files, out: Path) -> None:
    s = result
    gaps = f", {len(s.gaps)} tracking gap(s)" if s.gaps else ""
    print(f"{Path(s.source.path).name}: {len(s.records)} frames at {s.processing_fps:.1f} fps"
          f"{gaps}")
    print(f"path length {s.path_length:.2f} {s.unit}; motion estimates {s.motion_counts}")
    print(f"camera: {s.camera.source}")
    print(f"outputs in {out}: " + ", ".join(p.name for p in files.values()))
