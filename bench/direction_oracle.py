"""How much of a metric path's error is the direction of travel: the road-plane lengths with
each window's direction taken from the ground truth instead of the essential matrix.

    DASHVO_DATA=../shared/data python bench/direction_oracle.py [--drives snippet_a,seq00_200]
        [--seed 0]

A window's length comes from its road points through the plane-induced homography, with the
road normal turned perpendicular to the direction of travel (`speed.plane.normal = "travel"`):
the direction's elevation sets the camera's pitch over the road, and a road point's length
moves by about 2 f pitch / (its rows below the horizon) (10-20 % per degree on KITTI). Per
drive: the metric path error (against the poses' path) and the KITTI t_err of the default
run and of the oracle run, and the median elevation of the reference's direction over the
essential matrix's (degrees, up positive). The oracle is an experiment, not a mode: it
replaces the direction passed to `RoadPlaneScale.measure` (raw_0005's poses look turned by
its rectification, so its directions are not a reference in the camera's frame).
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from pathlib import Path

import numpy as np

import dashvo
from dashvo.speed import road_scale
from dashvo.trajectory.poses import path_length


def gt_direction(poses: np.ndarray, times: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Unit direction of travel (3,) of the reference from t0 to t1, in the camera at t0."""
    i0, i1 = int(np.argmin(abs(times - t0))), int(np.argmin(abs(times - t1)))
    v = poses[i0, :, :3].T @ (poses[i1, :, 3] - poses[i0, :, 3])
    return v / np.linalg.norm(v)


def run(drive: Path, seed: int, oracle: bool) -> tuple[float, float, float]:
    """(path error %, t_err %, median elevation of the reference over the VO, degrees)."""
    poses = np.loadtxt(drive / "poses.txt").reshape(-1, 3, 4)
    times = np.loadtxt(drive / "times.txt") if (drive / "times.txt").is_file() \
        else np.arange(len(poses)) / 10.0
    times = times - times[0]
    elevations: list[float] = []
    measure = road_scale.RoadPlaneScale.measure

    def patched(self, R_rel, direction, moved, still, road, vo_start, vo_end, prior, t0, t1):
        if moved and np.any(direction):
            g = gt_direction(poses, times, t0, t1)
            d = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
            # camera y points down: elevation up is -y
            elevations.append(math.degrees(math.asin(-g[1]) - math.asin(-d[1])))
            if oracle:
                direction = g
        return measure(self, R_rel, direction, moved, still, road, vo_start, vo_end, prior,
                       t0, t1)

    road_scale.RoadPlaneScale.measure = patched  # type: ignore[method-assign]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            cfg = Path(tmp) / "seed.toml"
            cfg.write_text(f"[motion]\nseed = {seed}\n[speed]\nseed = {seed}\n")
            r = dashvo.run(drive, options=dashvo.RunOptions(
                camera_height=1.65, config=str(cfg), ground_truth=str(drive / "poses.txt")))
    finally:
        road_scale.RoadPlaneScale.measure = measure  # type: ignore[method-assign]
    n = min(len(poses), len(r.positions))
    ref_len = path_length(poses[:n, :, 3])
    ev = r.evaluation.result if r.evaluation is not None else None
    t_err = ev.kitti.t_err_pct if ev is not None else math.nan
    return 100.0 * (r.path_length / ref_len - 1.0), t_err, float(np.median(elevations))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--drives", default="snippet_a,seq00_200")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    data = os.environ.get("DASHVO_DATA")
    if not data:
        raise SystemExit("set DASHVO_DATA to the shared data folder")
    print(f"{'drive':<12} {'path % (VO dir.)':>17} {'t_err %':>8} {'path % (oracle)':>16} "
          f"{'t_err %':>8} {'ref. elevation - VO, deg':>25}")
    for name in args.drives.split(","):
        drive = Path(data) / "kitti" / name
        p0, t0, elev = run(drive, args.seed, oracle=False)
        p1, t1, _ = run(drive, args.seed, oracle=True)
        print(f"{name:<12} {p0:>+17.2f} {t0:>8.2f} {p1:>+16.2f} {t1:>8.2f} {elev:>+25.3f}")


if __name__ == "__main__":
    main()
