"""Throughput and memory of the pipeline against decoding alone, on three clips, in one run.

    DASHVO_DATA=../shared/data python bench/throughput.py [--source gopro/max-heromode.mp4]
        [--clips 480p 1080p 4k] [--rounds 5] [--repeat 5] [--cache ~/.cache/dashvo-bench]
        [--config FILE] [--baseline-src DIR] [--baseline-config FILE]

The clips are the shared clip as recorded (848x480 H.264) and the same upscaled to 1920x1080
H.264 and 3840x2160 HEVC (bench/clips.py makes them once, with PyAV's libx264 / libx265, in
the cache folder). For each clip, in fresh processes:
- decode only: the frame source alone (decoding, grey, downscaling to the processing width);
- the pipeline without a scale stage, and with the road-plane scale (`speed.method = "plane"`,
  the default, camera height given) on its own thread (the default) and on the main thread
  (`speed.threaded = false`).
Printed per clip: frames/s of decoding alone and of the pipeline, their ratio (machines here
are shared and noisy: ratios from the same run are the figures to compare), milliseconds per
frame per stage and CPU time per frame, the time per frame the plane stage adds (threaded and
serial, against no scale stage, round by round), and the peak resident memory of a run on the
clip and on the clip looped `--repeat` times. Rounds are interleaved, so that every variant
sees the same machine load. `--config` runs the pipeline with a TOML configuration;
`--baseline-src` runs every variant a second time, in the same rounds, with the dashvo
package found in DIR (e.g. the `src` of an export of an earlier commit), and prints the
frames/s of this tree against it; `--baseline-config` does the same with another
configuration (of this tree, or of the baseline's when both are given).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from clips import CLIP_KEYS, DEFAULT_CACHE, DEFAULT_SOURCE, bench_clips  # noqa: E402
from memory import peak_rss_mb  # noqa: E402

VARIANTS = ("none", "plane", "plane-serial")
LABELS = {"none": "no scale stage", "plane": "plane scale, threaded (default)",
          "plane-serial": "plane scale, serial"}
CAMERA_HEIGHT_M = 1.5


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


def _usage() -> dict:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return {"cpu": ru.ru_utime + ru.ru_stime, "peak_rss_mb": peak_rss_mb()}


def decode_only(path: Path, repeat: int) -> dict:
    """Frames/s of the frame source alone (decode, grey, downscale)."""
    from dashvo.config import load_config

    width = load_config().input.process_width
    cpu0 = _usage()["cpu"]
    t = time.perf_counter()
    n = sum(1 for _ in looped_frames(path, width, repeat))
    wall = time.perf_counter() - t
    use = _usage()
    return {"frames": n, "seconds": wall, "cpu": use["cpu"] - cpu0,
            "peak_rss_mb": use["peak_rss_mb"]}


def pipeline(path: Path, repeat: int, variant: str, config: str | None = None) -> dict:
    """One timed run of the pipeline on the clip with the scale stage `variant`."""
    from dashvo.config import load_config
    from dashvo.input import open_source
    from dashvo.pipeline import VisualOdometry
    from dashvo.runner import resolve_camera

    cfg = load_config(config)
    src = open_source(path, cfg.input.process_width)
    cam = resolve_camera(src, None, None).scaled(src.out_width, src.out_height)
    scale = None
    if variant != "none":
        from dashvo.speed.road_scale import RoadPlaneScale

        cfg.speed.enabled = True
        cfg.speed.method = "plane"
        cfg.speed.threaded = variant == "plane"
        scale = RoadPlaneScale(cam, cfg.speed, camera_height=CAMERA_HEIGHT_M)
    vo = VisualOdometry(cam, cfg, None, src.fps, scale=scale)
    try:  # as dashvo.runner.run_pipeline runs
        from dashvo.runner import single_threaded_blas
    except ImportError:  # a baseline tree from before it
        single_threaded_blas = contextlib.nullcontext
    with single_threaded_blas():
        return _timed(vo, path, cfg, repeat)


def _timed(vo, path: Path, cfg, repeat: int) -> dict:
    cpu0 = _usage()["cpu"]
    t = time.perf_counter()
    n, wait = 0, 0.0
    frames = looped_frames(path, cfg.input.process_width, repeat)
    while True:
        tw = time.perf_counter()
        frame = next(frames, None)
        wait += time.perf_counter() - tw
        if frame is None:
            break
        vo.process(frame)
        n += 1
    tf = time.perf_counter()
    vo.finish()
    wall = time.perf_counter() - t
    st = vo.times
    use = _usage()
    return {"frames": n, "seconds": wall, "cpu": use["cpu"] - cpu0, "frame_wait": wait,
            "track": st.track, "detect": st.detect, "motion": st.motion,
            "motion_wait": st.motion_wait, "speed": st.speed, "speed_wait": st.speed_wait,
            "finish": time.perf_counter() - tf, "peak_rss_mb": use["peak_rss_mb"]}


def run_child(path: Path, variant: str, repeat: int = 1, config: str | None = None,
              src: Path | None = None) -> dict:
    """One fresh process: `variant` on `path`, with dashvo from `src` if given."""
    cmd = [sys.executable, __file__, "--child", variant, "--clip", str(path),
           "--repeat", str(repeat)]
    if config:
        cmd += ["--config", config]
    env = None
    if src is not None:
        env = dict(os.environ, PYTHONPATH=str(src))
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _fps(run: dict) -> float:
    return run["frames"] / run["seconds"]


def _pct(ratio: float) -> str:
    return f"{100 * (ratio - 1):+.1f}%"


def _ms(run: dict, key: str) -> float:
    return 1000 * run[key] / run["frames"]


def report(name: str, path: Path, decode: list[dict], runs: dict[str, list[dict]],
           looped: dict[str, dict], repeat: int) -> None:
    """Print one clip's figures (best of the rounds; ratios round by round)."""
    import av

    with av.open(str(path)) as c:
        s = c.streams.video[0]
        desc = (f"{s.codec_context.width}x{s.codec_context.height} {s.codec_context.name}, "
                f"{s.codec_context.pix_fmt}")
    dec = max(decode, key=_fps)
    best = {v: max(r, key=_fps) for v, r in runs.items()}
    rounds = len(decode)
    print(f"\n== {name}: {path.name} ({desc}), {dec['frames']} frames")
    print(f"decode only                    : {_fps(dec):7.1f} frames/s, "
          f"CPU {_ms(dec, 'cpu'):.2f} ms/frame (best of {rounds})")
    for v in VARIANTS:
        b = best[v]
        ratios = sorted(_fps(r) / _fps(d) for r, d in zip(runs[v], decode, strict=True))
        print(f"{LABELS[v]:31s}: {_fps(b):7.1f} frames/s, ratio to decode "
              f"{_fps(b) / _fps(dec):.3f} best/best, per round median "
              f"{ratios[len(ratios) // 2]:.3f}; CPU {_ms(b, 'cpu'):.2f} ms/frame")
    for v in VARIANTS:
        b = best[v]
        on_main = ["frame_wait", "track", "detect", "motion_wait", "speed_wait"]
        if v == "plane-serial":
            on_main.append("speed")
        main = sum(_ms(b, k) for k in on_main)
        print(f"  ms per frame, {v:12s}: " + ", ".join(
            f"{k} {_ms(b, k):.2f}" for k in ("frame_wait", "track", "detect", "motion",
                                             "motion_wait", "speed", "speed_wait"))
              + f", other {1000 * b['seconds'] / b['frames'] - main:.2f}")
    print("  (frame_wait: the main thread waiting for the decoder; motion runs on a worker "
          "thread, and so does speed except in the serial variant (speed.threaded = false); "
          "*_wait is what the main thread spent waiting for them)")
    for v in VARIANTS[1:]:
        ratios = sorted(_fps(n) / _fps(p) for n, p in zip(runs["none"], runs[v], strict=True))
        print(f"  the plane stage adds, {v:12s}: {_pct(_fps(best['none']) / _fps(best[v]))} "
              f"time per frame best against best; per round "
              + ", ".join(_pct(r) for r in ratios) + f" (median {_pct(ratios[len(ratios) // 2])})")
    lp = looped["plane"]
    print(f"peak memory                    : decode only {dec['peak_rss_mb']:.1f} MB; "
          + ", ".join(f"{v} {best[v]['peak_rss_mb']:.1f} MB" for v in VARIANTS)
          + f"; plane, {repeat}x looped ({lp['frames']} frames): {lp['peak_rss_mb']:.1f} MB")


def report_baseline(what: str, runs: dict[str, list[dict]], base: dict[str, list[dict]],
                    decode: list[dict]) -> None:
    """This tree against the baseline, variant by variant, round by round."""
    dec = _fps(max(decode, key=_fps))
    print(f"  against the baseline ({what}):")
    for v in VARIANTS:
        b = max(base[v], key=_fps)
        ratios = sorted(_fps(n) / _fps(o) for n, o in zip(runs[v], base[v], strict=True))
        print(f"    {LABELS[v]:31s}: baseline {_fps(b):6.1f} frames/s (ratio to decode "
              f"{_fps(b) / dec:.3f}), CPU {_ms(b, 'cpu'):.2f} ms/frame, peak "
              f"{b['peak_rss_mb']:.1f} MB; this tree's frames/s per round "
              + ", ".join(f"x{r:.2f}" for r in ratios)
              + f" (median x{ratios[len(ratios) // 2]:.2f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source", default=DEFAULT_SOURCE,
                    help="the shared clip the others are made from (path, or under DASHVO_DATA)")
    ap.add_argument("--clips", nargs="+", choices=CLIP_KEYS,
                    default=["480p", "1080p", "4k"])
    ap.add_argument("--cache", type=Path, default=DEFAULT_CACHE,
                    help="where the upscaled clips are kept")
    ap.add_argument("--repeat", type=int, default=5, help="loops of the clip for memory")
    ap.add_argument("--rounds", type=int, default=5,
                    help="timed rounds (best and per-round ratios are reported)")
    ap.add_argument("--config", metavar="FILE", help="TOML configuration for the pipeline")
    ap.add_argument("--baseline-src", type=Path, metavar="DIR",
                    help="also run every variant with the dashvo package in DIR")
    ap.add_argument("--baseline-config", metavar="FILE",
                    help="also run every variant with this configuration")
    ap.add_argument("--child", choices=("decode",) + VARIANTS, help=argparse.SUPPRESS)
    ap.add_argument("--clip", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        out = (decode_only(args.clip, args.repeat) if args.child == "decode"
               else pipeline(args.clip, args.repeat, args.child, args.config))
        print(json.dumps(out))
        return

    from dashvo.config import load_config

    chosen = bench_clips(args.source, args.cache, tuple(args.clips))
    clips = [chosen[c] for c in args.clips]
    width = load_config().input.process_width
    decode: dict[str, list[dict]] = {name: [] for name, _ in clips}
    runs: dict[str, dict[str, list[dict]]] = {name: {v: [] for v in VARIANTS}
                                              for name, _ in clips}
    base: dict[str, dict[str, list[dict]]] = {name: {v: [] for v in VARIANTS}
                                              for name, _ in clips}
    compare = bool(args.baseline_src or args.baseline_config)
    for _ in range(args.rounds):  # interleaved, so all see the same machine load
        for name, path in clips:
            decode[name].append(run_child(path, "decode"))
            for v in VARIANTS:
                runs[name][v].append(run_child(path, v, config=args.config))
                if compare:
                    base[name][v].append(run_child(
                        path, v, config=args.baseline_config or args.config,
                        src=args.baseline_src))
    from dashvo.numerics import numeric_paths

    print(f"{numeric_paths().describe()}; the same code reads other speeds on other CPUs")
    print(f"processing width {width} px; {args.rounds} interleaved rounds; plane scale at a "
          f"camera height of {CAMERA_HEIGHT_M} m; configuration {args.config or 'default'}")
    for name, path in clips:
        looped = {"plane": run_child(path, "plane", args.repeat, config=args.config)}
        report(name, path, decode[name], runs[name], looped, args.repeat)
        if compare:
            what = " with ".join(str(x) for x in (args.baseline_src, args.baseline_config) if x)
            report_baseline(what, runs[name], base[name], decode[name])


if __name__ == "__main__":
    main()
