"""`dashvo synth --out DIR`: render a synthetic drive with exact poses."""

from __future__ import annotations

import argparse

from dashvo.validate import flag


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "synth", help="render a synthetic drive with exact ground truth",
        description="Render a camera driving along a textured road (kerbs, lane markings, "
                    "buildings, trees) on the CPU. Writes a KITTI-style sequence (image_0/, "
                    "times.txt, calib.txt, poses.txt) or an MP4, plus groundtruth.tum, "
                    "camera.yaml and metadata.json.")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--seed", type=flag(0, 2**32 - 1, integer=True), default=0,
                   help="random seed (default 0)")
    p.add_argument("--duration", type=flag(0, 3600, lo_open=True), default=60.0, metavar="S",
                   help="length of the drive, s (default 60)")
    p.add_argument("--fps", type=flag(0, 240, lo_open=True), default=20.0,
                   help="frame rate (default 20)")
    p.add_argument("--width", type=flag(64, 4096, integer=True), default=640,
                   help="image width (default 640)")
    p.add_argument("--height", type=flag(48, 4096, integer=True), default=360,
                   help="image height (default 360)")
    p.add_argument("--hfov", type=flag(20, 150), default=70.0, metavar="DEG",
                   help="horizontal field of view, degrees (default 70)")
    p.add_argument("--camera-height", type=flag(0.3, 10), default=1.5, metavar="M",
                   help="camera height above the road, m (default 1.5)")
    p.add_argument("--pitch", type=flag(-20, 20), default=0.0, metavar="DEG",
                   help="camera pitch, down positive, degrees (default 0: level)")
    p.add_argument("--shake", type=flag(0, 5), default=0.0, metavar="DEG",
                   help="smooth pitch bumps of up to DEG degrees (and half in roll; default 0)")
    p.add_argument("--speed-scale", type=flag(0.25, 4), default=1.0, metavar="K",
                   help="speeds (about 6-13 m/s) and the road's straights and radii times K "
                        "(default 1; 2.5: a highway drive with the same turn rates)")
    p.add_argument("--video", action="store_true", help="write drive.mp4 instead of PNGs")
    p.add_argument("--workers", type=flag(1, 64, integer=True),
                   help="render processes (default: CPU count)")
    p.add_argument("--overwrite", action="store_true", help="write into a non-empty folder")
    p.add_argument("--quiet", action="store_true", help="print only the summary")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import sys

    from dashvo.errors import ConfigError
    from dashvo.synth.generate import synthesize

    if not 0.3 <= args.camera_height <= 10:
        raise ConfigError("--camera-height must be between 0.3 and 10 m")
    if not 20 <= args.hfov <= 150:
        raise ConfigError("--hfov must be between 20 and 150 degrees")

    def progress(done: int, total: int) -> None:
        if not args.quiet and sys.stderr.isatty():
            print(f"\rrendering {done}/{total}", end="", file=sys.stderr, flush=True)

    res = synthesize(args.out, seed=args.seed, duration=args.duration, fps=args.fps,
                     width=args.width, height=args.height, video=args.video,
                     overwrite=args.overwrite, hfov_deg=args.hfov,
                     cam_height=args.camera_height, workers=args.workers,
                     pitch_deg=args.pitch, shake_deg=args.shake,
                     speed_scale=args.speed_scale, progress=progress)
    if not args.quiet and sys.stderr.isatty():
        print(file=sys.stderr)
    print(f"synth: {res.frames} frames ({res.frames / res.fps:.1f} s at {res.fps:g} fps), "
          f"path {res.path_length_m:.0f} m; scene {res.scene_seconds:.1f} s, render "
          f"{res.render_seconds:.1f} s ({res.render_seconds / res.frames * 1000:.1f} ms/frame)")
    print(f"  sequence: {res.out_dir}")
    for key in ("images", "video", "poses", "camera", "metadata"):
        if key in res.files:
            print(f"  {key}: {res.files[key]}")
    return 0
