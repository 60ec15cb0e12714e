"""The decoding choices of dashvo.input, measured on the throughput bench's three clips.

    DASHVO_DATA=../shared/data python bench/decode.py [--clips 480p 1080p 4k] [--frames 30]

(a) Grey at the processing size from a decoded frame: libswscale straight from the YUV planes
    (`to_ndarray(format="gray", width, height, interpolation)`, what dashvo does, with AREA),
    or the luma plane taken as it is and resized by OpenCV. Per choice: CPU ms per frame (the
    best of 3 passes over the same decoded frames) and the largest and mean grey-level
    difference from dashvo's frames (the luma plane is not the grey of a full-range
    `yuvj420p` clip, and a limited-range plane is not full range).
(b) libav's threading: thread_type x thread_count, decoding and converting the whole clip in a
    fresh process: frames/s and peak resident memory.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from clips import CLIP_KEYS, DEFAULT_CACHE, DEFAULT_SOURCE, bench_clips  # noqa: E402
from memory import peak_rss_mb  # noqa: E402

THREADING = (("AUTO", 0), ("AUTO", 2), ("FRAME", 2), ("SLICE", 2), ("NONE", 1))
WIDTH = 800


def out_size(w: int, h: int) -> tuple[int, int]:
    from dashvo.input.frames import processing_size

    return processing_size(w, h, WIDTH)


def luma(frame):
    import numpy as np

    plane = frame.planes[0]
    rows = np.frombuffer(plane, np.uint8).reshape(-1, plane.line_size)
    return rows[: frame.height, : frame.width]


def conversions(path: Path, n: int) -> None:
    import av
    import cv2
    import numpy as np

    with av.open(str(path)) as c:
        s = c.streams.video[0]
        s.thread_type = "AUTO"
        frames = [f for f, _ in zip(c.decode(s), range(n))]
    w, h = out_size(frames[0].width, frames[0].height)
    choices = {
        "swscale AREA (dashvo)": lambda f: f.to_ndarray(format="gray", width=w, height=h,
                                                        interpolation="AREA"),
        "swscale BILINEAR": lambda f: f.to_ndarray(format="gray", width=w, height=h,
                                                   interpolation="BILINEAR"),
        "swscale FAST_BILINEAR": lambda f: f.to_ndarray(format="gray", width=w, height=h,
                                                        interpolation="FAST_BILINEAR"),
        "luma + cv2 INTER_AREA": lambda f: cv2.resize(luma(f), (w, h),
                                                      interpolation=cv2.INTER_AREA),
        "luma + cv2 INTER_LINEAR": lambda f: cv2.resize(luma(f), (w, h),
                                                        interpolation=cv2.INTER_LINEAR),
    }
    ref = [choices["swscale AREA (dashvo)"](f).astype(np.int16) for f in frames]
    print(f"  (a) grey {w}x{h} from {frames[0].width}x{frames[0].height} "
          f"{frames[0].format.name}, {n} frames:")
    for name, fn in choices.items():
        best = float("inf")
        for _ in range(3):
            t = time.process_time()
            out = [fn(f) for f in frames]
            best = min(best, time.process_time() - t)
        diff = [np.abs(o.astype(np.int16) - r) for o, r in zip(out, ref, strict=True)]
        print(f"      {name:24s}: {1000 * best / n:6.2f} ms CPU/frame, grey levels off by "
              f"max {max(int(d.max()) for d in diff)}, mean {np.mean(diff):.2f}")


def child(path: Path, thread_type: str, count: int) -> None:
    import av

    with av.open(str(path)) as c:
        s = c.streams.video[0]
        s.thread_type, s.thread_count = thread_type, count
        w, h = out_size(s.codec_context.width, s.codec_context.height)
        t = time.perf_counter()
        n = sum(1 for f in c.decode(s)
                if f.to_ndarray(format="gray", width=w, height=h, interpolation="AREA") is not None)
        wall = time.perf_counter() - t
    rss = peak_rss_mb()
    print(json.dumps({"fps": n / wall, "rss": rss}))


def threading_table(path: Path, rounds: int) -> None:
    res: dict[tuple, list[dict]] = {}
    for _ in range(rounds):
        for tt, count in THREADING:
            out = subprocess.run([sys.executable, __file__, "--child", str(path), tt, str(count)],
                                 capture_output=True, text=True, check=True)
            res.setdefault((tt, count), []).append(json.loads(out.stdout))
    print(f"  (b) libav threading, best of {rounds}:")
    for (tt, count), runs in res.items():
        b = max(runs, key=lambda r: r["fps"])
        label = f"{tt}, {count or 'FFmpeg default (cores + 1)'} thread(s)"
        print(f"      {label:40s}: {b['fps']:7.1f} frames/s, peak {b['rss']:.1f} MB")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source", default=DEFAULT_SOURCE)
    ap.add_argument("--cache", type=Path, default=DEFAULT_CACHE)
    ap.add_argument("--clips", nargs="+", choices=CLIP_KEYS,
                    default=["480p", "1080p", "4k"])
    ap.add_argument("--frames", type=int, default=30, help="frames for the conversions")
    ap.add_argument("--rounds", type=int, default=2, help="rounds of the threading table")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(Path(args.child[0]), args.child[1], int(args.child[2]))
        return
    every = bench_clips(args.source, args.cache, tuple(args.clips))
    for key in args.clips:
        name, path = every[key]
        print(f"== {name}: {path.name}")
        conversions(path, args.frames)
        threading_table(path, args.rounds)


if __name__ == "__main__":
    main()
