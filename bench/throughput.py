"""Throughput and memory of the pipeline against decoding alone, in the same run.

    DASHVO_DATA=../shared/data python bench/throughput.py [--clip gopro/max-heromode.mp4]
        [--repeat 10] [--rounds 5]

Prints frames/s of (a) decoding alone and (b) the whole pipeline, their ratio (machines here are
shared and noisy: the ratio is the figure to compare), seconds per stage, (c) the time per frame
that visual speedometry adds, with the stage on its own thread (the default) and on the main
thread, and the peak resident memory of a run on the clip and on the clip looped `--repeat`
times. Every run is a fresh process; rounds are interleaved so that all variants see the same
machine load.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path


def looped_frames(path: Path, width: int, repeat: int):
    """The clip's frames `repeat` times over, with times continuing across loops."""
    from dashvo.input import Frame, open_source

    src = open_source(path, width)
    index, offset, last = 0, 0.0, 0.0
    for _ in range(repeat):
        for f in src:
            last = f.time
            yield Frame(index, offset + f.time, f.image)
            index += 1
        offset += last + 1.0 / (src.fps or 30.0)


def decode_only(path: Path, width: int) -> tuple[int, float]:
    from dashvo.input import open_source

    t = time.perf_counter()
    n = sum(1 for _ in open_source(path, width))
    return n, time.perf_counter() - t


def pipeline(path: Path, repeat: int, speed: str = "", height: float = 1.5) -> dict:
    """One timed run; `speed` "" (no speedometry), "threaded" (the default) or "serial"."""
    from dashvo.config import load_config
    from dashvo.input import open_source
    from dashvo.pipeline import VisualOdometry
    from dashvo.runner import resolve_camera

    cfg = load_config()
    src = open_source(path, cfg.input.process_width)
    cam = resolve_camera(src, None, None).scaled(src.out_width, src.out_height)
    meter = None
    if speed:
        from dashvo.speed import make_speedometer

        cfg.speed.enabled = True
        cfg.speed.threaded = speed == "threaded"
        meter = make_speedometer(cam, cfg.speed, camera_height=height)
    vo = VisualOdometry(cam, cfg, meter, src.fps)
    t = time.perf_counter()
    n = 0
    for frame in looped_frames(path, cfg.input.process_width, repeat):
        vo.process(frame)
        n += 1
    tf = time.perf_counter()
    vo.finish()
    wall = time.perf_counter() - t
    finish = time.perf_counter() - tf
    st = vo.times
    return {"frames": n, "seconds": wall, "track": st.track, "detect": st.detect,
            "motion": st.motion, "motion_wait": st.motion_wait, "speed": st.speed,
            "speed_wait": st.speed_wait,
            "finish": finish,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _fps(run: dict) -> float:
    return run["frames"] / run["seconds"]


def _pct(ratio: float) -> str:
    return f"{100 * (ratio - 1):+.1f}%"


def child(args: argparse.Namespace) -> None:
    print(json.dumps(pipeline(args.path, args.repeat, args.speed)))


def run_child(path: Path, repeat: int, speed: str = "") -> dict:
    cmd = [sys.executable, __file__, "--child", "--clip", str(path), "--repeat", str(repeat)]
    if speed:
        cmd += ["--speed", speed]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clip", default="gopro/max-heromode.mp4",
                    help="path, absolute or under DASHVO_DATA")
    ap.add_argument("--repeat", type=int, default=10, help="loops of the clip for memory")
    ap.add_argument("--rounds", type=int, default=5,
                    help="timed rounds (best and median are reported)")
    ap.add_argument("--speed", default="", help=argparse.SUPPRESS)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    path = Path(args.clip)
    if not path.is_absolute() and not path.exists():
        data = os.environ.get("DASHVO_DATA")
        if not data:
            sys.exit("set DASHVO_DATA to the shared data folder (or give an existing --clip)")
        path = Path(data) / args.clip
    args.path = path
    if args.child:
        child(args)
        return

    from dashvo.config import load_config

    width = load_config().input.process_width
    variants = ("threaded", "serial")
    decode, full = [], []
    with_speed: dict[str, list[dict]] = {v: [] for v in variants}
    for _ in range(args.rounds):  # interleaved, so all see the same machine load
        n, s = decode_only(path, width)
        decode.append(n / s)
        full.append(run_child(path, 1))
        for v in variants:
            with_speed[v].append(run_child(path, 1, speed=v))
    best = max(full, key=_fps)
    dec_fps = max(decode)
    fps = _fps(best)
    print(f"clip: {path.name}, {best['frames']} frames, processed at {width} px width")
    print(f"decode only     : {dec_fps:8.1f} frames/s")
    print(f"whole pipeline  : {fps:8.1f} frames/s   (best of {args.rounds})")
    print(f"ratio           : {fps / dec_fps:8.3f}  (pipeline / decode)")
    per = {k: 1000 * best[k] / best["frames"]
           for k in ("track", "detect", "motion", "motion_wait")}
    main_thread = per["track"] + per["detect"] + per["motion_wait"]
    rest = 1000 * best["seconds"] / best["frames"] - main_thread
    print("ms per frame    : " + ", ".join(f"{k} {v:.2f}" for k, v in per.items())
          + f", decode+other {rest:.2f}")
    print("                  (motion runs on a worker thread; motion_wait is what the main "
          "thread spent waiting for it)")
    print("with speedometry (time per frame against the pipeline without it):")
    for v in variants:
        runs = with_speed[v]
        bs = max(runs, key=_fps)
        ratios = sorted(_fps(f) / _fps(w) for f, w in zip(full, runs, strict=True))
        label = ("threaded (default)" if v == "threaded" else "serial (speed.threaded = false)")
        print(f"  {label:31s}: {_fps(bs):6.1f} frames/s, best against best "
              f"{_pct(_fps(best) / _fps(bs))}, per round " + ", ".join(_pct(r) for r in ratios)
              + f" (median {_pct(ratios[len(ratios) // 2])})")
        print("  " + " " * 31 + ": ms per frame " + ", ".join(
            f"{k} {1000 * bs[k] / bs['frames']:.2f}"
            for k in ("speed", "speed_wait", "track", "detect", "motion_wait", "finish")))
    print("  (speed: the stage's own time, on its thread; speed_wait: what the main thread "
          "spent waiting for it)")
    looped = run_child(path, args.repeat)
    print(f"peak memory     : {best['peak_rss_mb']:8.1f} MB for {best['frames']} frames, "
          f"{looped['peak_rss_mb']:.1f} MB for {looped['frames']} frames ({args.repeat}x looped)")


if __name__ == "__main__":
    main()
