"""Cost of the visual speedometry stage against decoding alone, on a clip from DASHVO_DATA.

    DASHVO_DATA=../shared/data python bench/speedometry.py [--clip kitti/snippet_a]
        [--rounds 3] [--height 1.65] [--combine median]

Decodes the clip once into memory (processing size, 800 px wide by default), then times
(a) decoding alone and (b) `Speedometer.update` alone over the decoded frames, best of
`--rounds`. Prints ms/frame of both, their ratio, the speedometry's share of the pipeline's
budget at 30 frames/s (33.3 ms/frame), and the mean number of road points per frame.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clip", default="kitti/snippet_a")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--width", type=int, default=800)
    ap.add_argument("--height", type=float, default=None, help="camera height (m)")
    ap.add_argument("--combine", default=None, help="override speed.combine")
    args = ap.parse_args()
    data = os.environ.get("DASHVO_DATA")
    if not data:
        sys.exit("set DASHVO_DATA to the shared data folder")
    path = Path(data) / args.clip

    from dashvo.camera.model import CameraModel
    from dashvo.input import open_source
    from dashvo.speed import SpeedConfig, Speedometer

    src = open_source(path, args.width)
    decode = []
    for _ in range(args.rounds):
        t = time.perf_counter()
        frames = list(src)
        decode.append((time.perf_counter() - t) / len(frames))
    cam = (src.camera.scaled(src.out_width, src.out_height) if src.camera is not None
           else CameraModel.from_fov(src.out_width, src.out_height))
    cfg = SpeedConfig(enabled=True)
    if args.combine:
        cfg.combine = args.combine
    speed, points = [], 0.0
    for r in range(args.rounds):
        meter = Speedometer(cam, cfg, camera_height=args.height)
        t = time.perf_counter()
        samples = [meter.update(f) for f in frames]
        speed.append((time.perf_counter() - t) / len(frames))
        if r == 0:
            points = sum(s.n_points for s in samples) / len(samples)
    dec_ms, sp_ms = 1000 * min(decode), 1000 * min(speed)
    print(f"clip            : {args.clip} ({len(frames)} frames, {src.out_width}x{src.out_height})")
    print(f"decode          : {dec_ms:7.2f} ms/frame")
    print(f"speedometry     : {sp_ms:7.2f} ms/frame (combine {cfg.combine}, "
          f"max {cfg.max_trackers} trackers, {points:.1f} road points/frame)")
    print(f"ratio           : {sp_ms / dec_ms:7.2f}  (speedometry / decode)")
    print(f"share of 30 fps : {100 * sp_ms / (1000 / 30):6.1f} % of 33.3 ms/frame "
          f"(budget: +30% of the pipeline's time, ~10 ms)")


if __name__ == "__main__":
    main()
