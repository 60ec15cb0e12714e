"""Cost and accuracy of the motion stage's robust fits, window by window, on KITTI drives.

    DASHVO_DATA=../shared/data python bench/motion.py [--drives snippet_a raw_0005 seq00_200]
        [--estimators lmeds cv2-lmeds usac-lmeds:134 usac-lmeds:300 usac-lmeds:1000 ransac magsac]
    python bench/motion.py --cluster [--estimators ...]

Each drive is run once with the default configuration (motion on the main thread) to record
every window's correspondences; every estimator then estimates every window again
(`estimate_motion`, bucketing and refinement as configured), and the table gives its CPU
time per estimate (the refinement's share apart) and its errors against the ground truth's
relative pose over the same frames: rotation angle, direction of travel (windows that moved
more than 5 cm), and how many windows it held. `usac-lmeds:N` is `motion.estimator =
"usac-lmeds"` with `motion.lmeds_hypotheses = N`; `cv2-lmeds` is the default `lmeds` with
`cv2.findEssentialMat(method=cv2.LMEDS)` itself in place of dashvo.motion.opencv_lmeds (which
gives its answer in less time: the last column says whether every estimate is the same bit
for bit). The fits run on one BLAS thread, as in a run (dashvo.runner.single_threaded_blas).
CPU times are process times (less sensitive to a busy machine than wall time, not immune to
it).

`--cluster` (no data needed) runs each estimator, bucketed as configured, on the synthetic scene
of tests/test_motion.py's dense-cluster case (a 1 deg turn with a third of the features on
an object that keeps its place ahead, 8 scenes x 4 seeds of the robust fit) and prints the
mean and largest yaw error.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

import dashvo.motion.essential as essential
import dashvo.motion.prior_motion as prior_motion
import dashvo.pipeline as pipeline
from dashvo.config import MotionConfig, load_config
from dashvo.motion.opencv_lmeds import opencv_own_lmeds
from dashvo.runner import run_pipeline, single_threaded_blas
from dashvo.trajectory.poses import rotation_angle_deg, rotvec_to_rot, yaw_deg

DRIVES = ("snippet_a", "raw_0005", "seq00_200")
ESTIMATORS = ("lmeds", "cv2-lmeds", "usac-lmeds:134", "usac-lmeds:300", "usac-lmeds:1000", "ransac",
              "magsac")


def record_windows(drive: Path) -> list[tuple]:
    """(first frame, last frame, p0, p1, K) of every window of a default run of `drive`."""
    cfg = load_config()
    cfg.motion.threaded = False
    windows: list[tuple] = []
    original = prior_motion.estimate_motion
    frames: list[int] = []
    keyframe = pipeline.VisualOdometry._keyframe

    def spy_keyframe(self, rec):
        frames.append(rec.frame)
        frames.append(self._frames_in_window)
        return keyframe(self, rec)

    def spy(p0, p1, K, mcfg, context=None):
        end, n = frames[-2], frames[-1]
        windows.append((end - n, end, p0.copy(), p1.copy(), K.copy()))
        return original(p0, p1, K, mcfg, context)

    prior_motion.estimate_motion, pipeline.VisualOdometry._keyframe = spy, spy_keyframe
    try:
        run_pipeline(drive, cfg)
    finally:
        prior_motion.estimate_motion, pipeline.VisualOdometry._keyframe = original, keyframe
    return windows


def motion_config(name: str) -> MotionConfig:
    """`estimator[:hypotheses][:key=value...]`, e.g. `usac-lmeds:300:seed=1:refine_rounds=3`
    (keys: integer fields of MotionConfig)."""
    base = load_config().motion
    estimator, *rest = name.split(":")
    estimator = "lmeds" if estimator == "cv2-lmeds" else estimator
    cfg = replace(base, estimator=estimator)
    for part in rest:
        key, eq, value = part.partition("=")
        cfg = replace(cfg, **({key: int(value)} if eq else {"lmeds_hypotheses": int(part)}))
    return cfg


def evaluate(windows: list[tuple], gt: np.ndarray, cfg: MotionConfig, opencv: bool = False
             ) -> dict:
    """CPU ms per estimate (total, refinement), errors against the ground truth and the
    estimates' rotations; `opencv`: "lmeds" by cv2.findEssentialMat itself."""
    refine_s = 0.0
    refine = essential.refine_pose
    lmeds = essential.find_essential_opencv_lmeds

    def timed_refine(*args):
        nonlocal refine_s
        t = time.process_time()
        out = refine(*args)
        refine_s += time.process_time() - t
        return out

    essential.refine_pose = timed_refine
    if opencv:
        essential.find_essential_opencv_lmeds = opencv_own_lmeds
    try:
        with single_threaded_blas():
            t = time.process_time()
            estimates = [essential.estimate_motion(p0, p1, K, cfg)
                         for _, _, p0, p1, K in windows]
            total = time.process_time() - t
    finally:
        essential.refine_pose = refine
        essential.find_essential_opencv_lmeds = lmeds
    rot, dirs, held = [], [], 0
    for (a, b, *_), m in zip(windows, estimates, strict=True):
        T = np.linalg.inv(gt[a]) @ gt[b]
        if not m.moved:
            held += 1
            continue
        rot.append(rotation_angle_deg(m.R.T @ T[:3, :3]))
        c = T[:3, 3]
        if np.linalg.norm(c) > 0.05 and np.linalg.norm(m.direction) > 0:
            cos = m.direction @ c / np.linalg.norm(c)
            dirs.append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    n = len(windows)
    return {"ms": 1000 * total / n, "refine_ms": 1000 * refine_s / n, "rot": np.array(rot),
            "dir": np.array(dirs), "held": held, "R": [m.R for m in estimates]}


def cluster_errors(cfg: MotionConfig, scenes: int = 8, seeds: int = 4) -> np.ndarray:
    """Yaw errors (deg) on scenes with a dense cluster of features on an object that keeps
    its place ahead of a turning camera (tests/test_motion.py's case), seed by seed."""
    K = np.array([[460.0, 0, 400], [0, 460.0, 120], [0, 0, 1]])
    R = rotvec_to_rot(np.radians([0.0, -1.0, 0.0]))
    c = np.array([0.0, 0.0, 0.35])

    def proj(X: np.ndarray) -> np.ndarray:
        x = X @ K.T
        return x[:, :2] / x[:, 2:]

    out = []
    for seed in range(seeds):
        for scene in range(scenes):
            rng = np.random.default_rng(scene)
            X = np.c_[rng.uniform(-12, 12, 100), rng.uniform(-4, 1.6, 100),
                      rng.uniform(5, 40, 100)]
            obj = np.c_[rng.uniform(2, 3, 50), rng.uniform(-0.2, 1.3, 50),
                        rng.uniform(8, 8.3, 50)]
            p0 = proj(np.r_[X, obj]) + rng.normal(0, 0.3, (150, 2))
            p1 = proj(np.r_[(X - c) @ R, obj]) + rng.normal(0, 0.3, (150, 2))
            m = essential.estimate_motion(p0, p1, K, replace(cfg, seed=seed))
            out.append(abs(yaw_deg(m.R) - yaw_deg(R)))
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drives", nargs="+", default=list(DRIVES))
    ap.add_argument("--estimators", nargs="+", default=list(ESTIMATORS))
    ap.add_argument("--cluster", action="store_true",
                    help="the synthetic dense-cluster scenes instead of the KITTI drives")
    args = ap.parse_args()
    if args.cluster:
        print(f"{'estimator':32s} {'yaw err mean':>12s} {'max':>7s}  (deg, 8 scenes x 4 seeds)")
        for est in args.estimators:
            e = cluster_errors(motion_config(est))
            print(f"{est:32s} {e.mean():12.3f} {e.max():7.3f}", flush=True)
        return
    data = os.environ.get("DASHVO_DATA")
    if not data:
        raise SystemExit("set DASHVO_DATA to the shared data folder")
    print(f"{'drive':10s} {'estimator':32s} {'ms/est':>7s} {'refine':>7s}  {'rot mean':>8s} "
          f"{'rot max':>7s}  {'dir mean':>8s} {'dir max':>7s}  held  same as cv2-lmeds")
    for name in args.drives:
        drive = Path(data) / "kitti" / name
        poses = np.loadtxt(drive / "poses.txt").reshape(-1, 3, 4)
        gt = np.tile(np.eye(4), (len(poses), 1, 1))
        gt[:, :3] = poses
        windows = record_windows(drive)
        reference = evaluate(windows, gt, motion_config("lmeds"), opencv=True)["R"]
        for est in args.estimators:
            r = evaluate(windows, gt, motion_config(est), opencv=est.startswith("cv2-"))
            same = all(np.array_equal(a, b) for a, b in zip(r["R"], reference, strict=True))
            print(f"{name:10s} {est:32s} {r['ms']:7.2f} {r['refine_ms']:7.2f}  "
                  f"{r['rot'].mean():8.4f} {r['rot'].max():7.3f}  {r['dir'].mean():8.3f} "
                  f"{r['dir'].max():7.2f}  {r['held']}/{len(windows)}  "
                  f"{'yes' if same else 'no'}", flush=True)


if __name__ == "__main__":
    main()
