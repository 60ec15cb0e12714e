"""Does a KITTI drive's reference speed agree with its own images? The speed ratio of
consecutive frame pairs from triangulated structure, against the reference's step lengths.

    DASHVO_DATA=../shared/data python bench/reference_speed_check.py [--drive seq00_200]
        [--frames 36] [--seed 0]

For frames a, b = a + 1, c = a + 2: corners of frame b are followed into a and c (pyramidal
Lucas-Kanade, forward-backward checked) and triangulated twice with the reference's own
rotations and directions of travel, at unit baseline: from (a, b) and from (b, c). The median
ratio of a point's two depths in camera b is |t_bc| / |t_ab|, a speed ratio that needs no
scale, no road and nothing of dashvo's pipeline. Chained, it gives the speed relative to the
first pair, beside the reference's. The script also finds the reference's run of equal steps
at the start (an interpolated stretch: equal lengths to 0.5 %) and gives dashvo's metric KITTI
t_err (`--camera-height 1.65`, unaligned) over all frames and from the first measured one.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import cv2
import numpy as np

import dashvo
from dashvo.camera.io import read_camera
from dashvo.evaluation.kitti import kitti_odometry
from dashvo.trajectory.poses import path_length

_LK_WINDOW, _LK_LEVELS = (21, 21), 4


def relative(poses: np.ndarray, i: int, j: int) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with X_j = R X_i + t, from camera-to-world poses (N, 3, 4)."""
    Ri, ti, Rj, tj = poses[i, :, :3], poses[i, :, 3], poses[j, :, :3], poses[j, :, 3]
    return Rj.T @ Ri, Rj.T @ (ti - tj)


def triangulate(K: np.ndarray, R: np.ndarray, t: np.ndarray, p_i: np.ndarray,
                p_j: np.ndarray) -> np.ndarray:
    """(N, 3) points in camera i from pixels p_i, p_j (N, 2), at unit baseline along t."""
    Pi = K @ np.hstack([np.eye(3), np.zeros((3, 1))])
    Pj = K @ np.hstack([R, (t / np.linalg.norm(t))[:, None]])
    X = cv2.triangulatePoints(Pi, Pj, p_i.T.astype(np.float64), p_j.T.astype(np.float64))
    return (X[:3] / X[3]).T


def follow(src: np.ndarray, dst: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions of p (N, 2) in dst and whether they came back to within 0.3 px."""
    q, st, _ = cv2.calcOpticalFlowPyrLK(src, dst, p, None, winSize=_LK_WINDOW,
                                        maxLevel=_LK_LEVELS)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(dst, src, q, None, winSize=_LK_WINDOW,
                                            maxLevel=_LK_LEVELS)
    ok = (st[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm(back - p, axis=1) < 0.3)
    return q, ok


def speed_ratio(images: list[np.ndarray], K: np.ndarray, poses: np.ndarray,
                a: int) -> tuple[float, int]:
    """|t(a+1 -> a+2)| / |t(a -> a+1)| from the images, and the points it rests on."""
    b, c = a + 1, a + 2
    p = cv2.goodFeaturesToTrack(images[b], 1500, 0.01, 7).reshape(-1, 2).astype(np.float32)
    pa, ok_a = follow(images[b], images[a], p)
    pc, ok_c = follow(images[b], images[c], p)
    ok = ok_a & ok_c
    R_ab, t_ab = relative(poses, a, b)
    X_b1 = triangulate(K, R_ab, t_ab, pa[ok], p[ok]) @ R_ab.T + t_ab / np.linalg.norm(t_ab)
    R_bc, t_bc = relative(poses, b, c)
    X_b2 = triangulate(K, R_bc, t_bc, p[ok], pc[ok])
    moved = np.minimum(np.linalg.norm(pa[ok] - p[ok], axis=1),
                       np.linalg.norm(pc[ok] - p[ok], axis=1))
    use = (X_b1[:, 2] > 0) & (X_b2[:, 2] > 0) & (moved > 3.0) & (X_b1[:, 2] < 80.0)
    return float(np.median(X_b1[use, 2] / X_b2[use, 2])), int(use.sum())


def equal_steps(poses: np.ndarray, tolerance: float = 0.005) -> int:
    """The number of steps at the start whose lengths equal the first's within `tolerance`."""
    steps = np.linalg.norm(np.diff(poses[:, :, 3], axis=0), axis=1)
    same = np.abs(steps / steps[0] - 1.0) <= tolerance
    return int(np.argmin(same)) if not same.all() else len(steps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--drive", default="seq00_200")
    ap.add_argument("--frames", type=int, default=36, help="frame pairs to chain")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    data = os.environ.get("DASHVO_DATA")
    if not data:
        raise SystemExit("set DASHVO_DATA to the shared data folder")
    drive = Path(data) / "kitti" / args.drive
    poses = np.loadtxt(drive / "poses.txt").reshape(-1, 3, 4)
    files = sorted((drive / "image_0").glob("*.png"))[: args.frames + 2]
    images = []
    for f in files:
        image = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise SystemExit(f"{f} is not a readable image")
        images.append(np.asarray(image))
    K = read_camera(drive / "calib.txt", (images[0].shape[1], images[0].shape[0])).K
    steps = np.linalg.norm(np.diff(poses[:, :, 3], axis=0), axis=1)
    first = equal_steps(poses)
    print(f"{args.drive}: reference step at frame 1 {steps[0]:.3f} m; the first "
          f"{first} steps equal it within 0.5 %")
    print(f"{'frame':>5} {'images':>8} {'reference':>10} {'points':>7} "
          f"{'speed / frame 1: images':>24} {'reference':>10}")
    v_img = v_ref = 1.0
    for a in range(args.frames):
        r, n = speed_ratio(images, K, poses, a)
        g = steps[a + 1] / steps[a]
        v_img, v_ref = v_img * r, v_ref * g
        print(f"{a + 2:>5} {r:>8.4f} {g:>10.4f} {n:>7} {v_img:>24.3f} {v_ref:>10.3f}")
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "seed.toml"
        cfg.write_text(f"[motion]\nseed = {args.seed}\n[speed]\nseed = {args.seed}\n")
        run = dashvo.run(drive, options=dashvo.RunOptions(camera_height=1.65, config=str(cfg)))
    n = min(len(poses), len(run.poses))
    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, :3, :] = poses[:n]
    est = run.poses[:n]
    for start in (0, first):
        e = kitti_odometry(gt[start:], est[start:])
        ref_len = path_length(poses[start:n, :, 3])
        est_len = path_length(est[start:, :3, 3])
        print(f"dashvo from frame {start}: KITTI t_err {e.t_err_pct:.2f} %, "
              f"path {100 * (est_len / ref_len - 1):+.2f} % ({ref_len:.1f} m of reference)")


if __name__ == "__main__":
    main()
