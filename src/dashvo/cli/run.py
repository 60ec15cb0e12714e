"""`dashvo run`: trajectory of a video, image folder or KITTI sequence."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from dashvo.cli.run_options import add_run_options
from dashvo.cli.run_view import add_view_arguments

if TYPE_CHECKING:
    from dashvo.input.frames import FrameSource
    from dashvo.results import RunResult


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run", help="estimate the camera trajectory of a video or image sequence",
        description="Estimate the camera's trajectory from one video (mp4/mov/avi/mkv), image "
                    "folder or KITTI sequence folder, and write it as TUM, KITTI and CSV files, "
                    "a top-down plot and summary.json.")
    p.add_argument("input", help="video file, image folder, KITTI sequence folder, capture "
                                 "device (/dev/video0) or stream URL (rtsp://, http://, ...)")
    p.add_argument("--out", metavar="DIR",
                   help="output folder (default: ./<input name>-dashvo); must be empty or new")
    p.add_argument("--overwrite", action="store_true", help="replace files in a non-empty --out")
    add_run_options(p)
    p.add_argument("--ground-truth", metavar="FILE",
                   help="reference trajectory (TUM, KITTI, EuRoC) to evaluate against")
    p.add_argument("--realtime", action="store_true",
                   help="keep up with a live source: drop the frames there is no time for "
                        "(counted, with the latency, in summary.json); a video file plays as "
                        "if live. Ctrl-C ends a live run and writes the outputs so far")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar, no report")
    add_view_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dashvo.api import run as run_dashvo
    from dashvo.options import RunOptions

    from .progress import make_progress

    inp = Path(args.input)
    out = Path(args.out) if args.out else Path.cwd() / f"{inp.stem or inp.name}-dashvo"
    update, close = make_progress(inp.name, args.quiet)
    options = RunOptions(
        camera=args.camera, fov=args.fov, fps=args.fps, config=args.config, preset=args.preset,
        max_frames=args.max_frames, camera_height=args.camera_height,
        camera_pitch=args.camera_pitch, speedometry=args.speedometry, gps=args.gps, fuse=args.fuse,
        imu=args.imu,
        ground_truth=args.ground_truth, overwrite=args.overwrite, realtime=args.realtime,
        progress=update, rerun=args.rerun, rerun_spawn=args.rerun_spawn)
    try:
        result = run_dashvo(args.input, out=out, options=options)
    finally:
        close()
    if not args.quiet:
        _report(result, out)
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    return 0


def _f(v, nd: int = 3) -> str:
    """A figure for the report, 'n/a' where there is none (None or NaN)."""
    return "n/a" if v is None or v != v else f"{v:.{nd}f}"


def _as_shown(source: FrameSource) -> str:
    """How the frames were changed to be processed as shown ('' for none): turned upright,
    pixels made square."""
    parts = []
    if source.turns:
        parts.append(f"turned by {90 * source.turns} deg")
    if source.display.pixel_aspect != 1:
        parts.append(f"scaled to square pixels (they are {source.display.pixel_aspect} as wide "
                     "as high)")
    if not parts:
        return ""
    w, h = source.stored_size
    return f"stored {w}x{h} " + " and ".join(parts) + f" to {source.width}x{source.height}"


def _report(result: RunResult, out: Path) -> None:
    s = result.pipeline
    gaps = f", {len(s.gaps)} tracking gap(s)" if s.gaps else ""
    print(f"{Path(s.source.path).name}: {len(s.records)} frames at {s.processing_fps:.1f} fps"
          f"{gaps}")
    shown = _as_shown(s.source)
    if shown:
        print(f"frames {shown}, as the video says they are shown")
    print(f"path length {s.path_length:.2f} {s.unit}; motion estimates {s.motion_counts}")
    print(f"camera: {s.camera.source}")
    if result.speed is not None:
        sp = result.speed.to_dict()
        print(f"speed: mean {_f(sp['mean_speed'], 2)}, max {_f(sp['max_speed'], 2)} {sp['unit']}")
    ev = result.evaluation.result if result.evaluation is not None else None
    if ev is not None:
        ate = ev.ate.stats
        t_err = ev.kitti.t_err_pct
        print(f"vs ground truth ({ev.options.align}-aligned): ATE rmse {_f(ate.rmse)}, max "
              f"{_f(ate.max)}; sim3 scale {_f(ev.sim3_scale)}"
              + (f"; KITTI t_err {_f(t_err, 2)}%" if _f(t_err) != "n/a" else ""))
        if ev.reference_fill:
            from dashvo.evaluation.reference_fill import spans_text

            spans = spans_text([sp.to_dict() for sp in ev.reference_fill])
            print(f"  the ground truth's poses {spans} repeat one motion exactly (filled in, "
                  "not measured): `dashvo evaluate --skip-fill` evaluates without them")
    gps = result.gps
    if gps is not None and gps.rms_m is not None:
        print(f"vs GPS: RMS {_f(gps.rms_m, 2)} m, max {_f(gps.figure('max_m'), 2)} m, scale "
              f"{_f(gps.figure('scale'))}, path length ratio "
              f"{_f(gps.figure('path_length_ratio'))}")
        corr, lag = gps.figure("speed_corr"), gps.figure("speed_lag_s")
        if corr is not None:
            at_lag = "" if lag is None else \
                f" ({_f(gps.figure('speed_corr_at_lag'), 2)} at its delay of {lag:+.2f} s)"
            print(f"  speed r {_f(corr, 2)} against the GPS speed{at_lag}")
    fu = result.fusion
    if fu and fu.get("status") == "fused":
        print(f"fused with GPS: path {_f(fu['path_length_m'], 2)} m, scale "
              f"{_f(fu['scale_m_per_unit']['median'], 4)} m per VO unit, GPS residual RMS "
              f"{_f(fu['gps_residual_m']['rms'], 2)} m, {fu['gps_outliers']} outlier(s)")
    print(f"outputs in {out}: " + ", ".join(sorted(p.name for p in out.iterdir()
                                                   if not p.name.startswith("."))))
