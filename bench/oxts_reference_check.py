"""Do raw_0005's two references agree? The OXTS's positions (poses.txt) against its own
velocities (speed.csv), stretch by stretch, with the receiver's state, and dashvo against both.

    DASHVO_DATA=../shared/data python bench/oxts_reference_check.py [--stretch 15]
        [--seeds 0 1 2 3 4]

KITTI raw's poses come from the OXTS RT3003's latitude and longitude (the devkit's
convertOxtsToPose); its speed is the same unit's horizontal velocity. Both are the unit's
GPS/INS solution, but a distance from positions carries their error at both ends of a stretch
(`pos_accuracy`, about 0.3-0.5 m here) while one from velocities integrates an error of a few
cm/s (`vel_accuracy`). The table gives, for every `--stretch` frames, the length from the
poses and from the integrated velocity (trapezoids over the OXTS's own timestamps), their
difference, and the receiver's satellites, position mode and accuracies over the stretch.
Then dashvo's metric path (`--camera-height 1.65`, one run per seed) against each reference.
"""

from __future__ import annotations

import argparse
import os
from datetime import datetime
from pathlib import Path

import numpy as np

import dashvo
from dashvo.config import load_config
from dashvo.trajectory.poses import path_length

# Columns of a KITTI raw OXTS line (oxts/dataformat.txt).
_VN, _VE, _POS_ACC, _VEL_ACC, _NUMSATS, _POSMODE = 6, 7, 23, 24, 26, 27


def seconds(path: Path) -> np.ndarray:
    """(N,) seconds since the first line of a KITTI raw timestamps file."""
    stamps = [datetime.strptime(line.strip()[:26], "%Y-%m-%d %H:%M:%S.%f")
              for line in path.read_text().splitlines() if line.strip()]
    return np.array([(s - stamps[0]).total_seconds() for s in stamps])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--stretch", type=int, default=15, help="frames per table row")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    args = ap.parse_args()
    data = os.environ.get("DASHVO_DATA")
    if not data:
        raise SystemExit("set DASHVO_DATA to the shared data folder")
    drive = Path(data) / "kitti" / "raw_0005"
    poses = np.loadtxt(drive / "poses.txt").reshape(-1, 3, 4)
    n = len(poses)
    oxts = np.array([np.loadtxt(drive / "oxts" / "data" / f"{i:010d}.txt") for i in range(n)])
    t = seconds(drive / "oxts" / "timestamps.txt")[:n]
    steps = np.linalg.norm(np.diff(poses[:, :, 3], axis=0), axis=1)
    v = np.hypot(oxts[:, _VN], oxts[:, _VE])
    v_steps = 0.5 * (v[1:] + v[:-1]) * np.diff(t)
    print(f"{'frames':>8} {'poses m':>8} {'velocity m':>10} {'diff %':>7} {'satellites':>10} "
          f"{'pos mode':>8} {'pos acc m':>9} {'vel acc m/s':>11}")
    for a in range(0, n - 1, args.stretch):
        b = min(a + args.stretch, n - 1)
        s, sv = steps[a:b].sum(), v_steps[a:b].sum()
        sats, mode = oxts[a:b + 1, _NUMSATS], oxts[a:b + 1, _POSMODE]
        print(f"{a:>3}-{b:<4} {s:>8.2f} {sv:>10.2f} {100 * (s / sv - 1):>+7.1f} "
              f"{int(sats.min()):>4}-{int(sats.max()):<5} {int(mode.min())}-{int(mode.max()):<6} "
              f"{oxts[a:b + 1, _POS_ACC].max():>9.2f} {oxts[a:b + 1, _VEL_ACC].max():>11.3f}")
    ref_pose, ref_vel = steps.sum(), v_steps.sum()
    print(f"whole drive: poses {ref_pose:.2f} m, velocity {ref_vel:.2f} m "
          f"({100 * (ref_pose / ref_vel - 1):+.1f} %)")
    for seed in args.seeds:
        cfg = load_config()
        cfg.motion.seed = cfg.speed.seed = seed
        run = dashvo.run(drive, options=dashvo.RunOptions(camera_height=1.65, config=cfg))
        est = path_length(run.poses[:n, :3, 3])
        print(f"dashvo seed {seed}: {est:.2f} m, {100 * (est / ref_pose - 1):+.1f} % against "
              f"the poses, {100 * (est / ref_vel - 1):+.1f} % against the velocity")


if __name__ == "__main__":
    main()
