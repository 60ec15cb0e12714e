"""Where a KITTI drive's metric length error comes from: the VO's motion or the road plane.

    DASHVO_DATA=../shared/data python bench/scale_attribution.py
        [--drives snippet_a seq00_200 raw_0005 | FOLDER ...] [--camera-height 1.65] [--seed 0]
        [--config FILE]

Each drive runs four times in this process, with the camera height given: as `dashvo run`
runs it, then with the ground truth's rotation, its direction of travel, and both, over
each window, in place of the essential matrix's as the inputs of `RoadPlaneScale.measure`
(the road points, the normal filter and the smoother are the run's own; the trajectory keeps
the VO's rotations and directions, its lengths follow). Printed per drive:
- the path length error of the four runs against the poses;
- the VO's direction of travel against the ground truth's, pitch (up positive) and yaw
  differences, mean and standard deviation (deg), over the windows that moved 0.3 m or more,
  and how much each changes from window to window (the steadier has the less noise): the
  road normal is taken perpendicular to the direction of travel, and half a degree of pitch
  there moves a length by several percent;
- the road points' own direction of travel (`road_direction`: their plane-induced homography
  fitted with the rotation held, the translation and the normal free), its pitch against the
  VO's and the reference's, the points chosen by (and the fit started from) the VO's motion,
  then the reference's: a second estimate from the images, independent of the essential
  matrix's direction, that says which of the two the road agrees with;
- with the VO's motion and with the reference's, the camera height the road points imply:
  the height given times the true length over the measured one, median and quartiles over
  the windows; and per point (points followed through their window, in the corridor, moving
  3 px or more, each on its own with the window's motion and normal), the median by distance
  ahead. Flat in distance, it is the height (or the reference's scale); a height that
  changes with distance is the road's pitch against the normal used, or points off the road.
"""

from __future__ import annotations

import argparse
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dashvo.api import run
from dashvo.config import load_config
from dashvo.options import RunOptions
from dashvo.speed import road_scale
from dashvo.speed.plane import (
    ground_normal,
    normal_angles,
    plane_points,
    point_lengths,
    reprojection_residuals,
)
from dashvo.trajectory.poses import path_length
from dashvo.trajectory.readers import read_kitti, read_times

DRIVES = ("snippet_a", "seq00_200", "raw_0005")
BANDS_M = ((0.0, 8.0), (8.0, 12.0), (12.0, 16.0), (16.0, 25.0), (25.0, 60.0))
MIN_TRAVEL_M = 0.3  # windows shorter than this say little about the direction of travel
MIN_MOTION_PX = 3.0
MIN_ROAD_POINTS = 20  # for the road's own direction of travel


@dataclass
class Reference:
    """A KITTI drive's ground truth: camera-to-world poses (N, 4, 4) at times (N,) s."""

    poses: np.ndarray
    times: np.ndarray

    @classmethod
    def load(cls, drive: Path) -> Reference:
        """poses.txt, and times.txt or KITTI odometry's 10 Hz without one."""
        tf = drive / "times.txt"
        gt = read_kitti(drive / "poses.txt", read_times(tf) if tf.exists() else None, fps=10.0)
        assert gt.times is not None
        return cls(gt.poses, gt.times)

    def motion(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray, float]:
        """The window's motion as `measure` takes it: the second camera's rotation in the
        first camera's frame (3, 3), the first camera's unit direction of travel (3,), and
        the length travelled (m)."""
        a = self.poses[int(np.argmin(np.abs(self.times - t0)))]
        b = self.poses[int(np.argmin(np.abs(self.times - t1)))]
        c = a[:3, :3].T @ (b[:3, 3] - a[:3, 3])
        length = float(np.linalg.norm(c))
        return a[:3, :3].T @ b[:3, :3], c / max(length, 1e-12), length


@dataclass
class Windows:
    """What the spy saw, window by window, and per point for the implied heights."""

    travel: list[float] = field(default_factory=list)  # m, the reference's
    measured: list[float] = field(default_factory=list)  # m, the scale stage's (NaN: none)
    yaw_err: list[float] = field(default_factory=list)  # deg, VO direction - reference
    pitch: list[tuple[float, float]] = field(default_factory=list)  # deg, VO's, reference's
    # deg: the road points' own direction of travel, its pitch against the VO's and the
    # reference's, the points chosen by the VO's motion and by the reference's
    road_pitch: list[tuple[float, float, float, float]] = field(default_factory=list)
    point_ratio: list[np.ndarray] = field(default_factory=list)  # per point length / true
    point_depth: list[np.ndarray] = field(default_factory=list)  # m ahead


def _angles_deg(c: np.ndarray) -> tuple[float, float]:
    """Pitch (up positive) and yaw (right positive) of a direction (3,) in camera axes."""
    return (math.degrees(math.atan2(-c[1], math.hypot(c[0], c[2]))),
            math.degrees(math.atan2(c[0], c[2])))


def road_direction(x1: np.ndarray, x2: np.ndarray, R: np.ndarray, v0: np.ndarray,
                   n0: np.ndarray, f: float, iterations: int = 15) -> np.ndarray:
    """The direction of travel (3,) of camera 1 that the road points alone give: their
    plane-induced homography `x2 ~ (R + v n^T) x1` fitted with the rotation `R` (X2 = R X1 +
    T) held, `v = T / h` and the normal `n` (pitch, roll) free, from `v0`, `n0`; Gauss-Newton
    on the pixel residuals, Huber-weighted at 1 px. `x1`, `x2` (N, 3) normalised."""
    pitch, roll = normal_angles(n0)
    theta = np.r_[v0, pitch, roll]

    def residuals(th: np.ndarray) -> np.ndarray:
        q = x1 @ (R + np.outer(th[:3], ground_normal(th[3], th[4]))).T
        return ((q[:, :2] / q[:, 2:3] - x2[:, :2]) * f).ravel()

    for _ in range(iterations):
        r = residuals(theta)
        J = np.empty((len(r), 5))
        for k in range(5):  # forward differences: five parameters, a few dozen points
            step = np.zeros(5)
            step[k] = 1e-7
            J[:, k] = (residuals(theta + step) - r) / 1e-7
        worst = np.abs(r.reshape(-1, 2)).max(axis=1)
        w = np.repeat(np.minimum(1.0, 1.0 / np.maximum(worst, 1e-9)), 2)
        delta = -np.linalg.solve(J.T @ (J * w[:, None]) + 1e-12 * np.eye(5), J.T @ (w * r))
        theta = theta + delta
        if np.abs(delta).max() < 1e-9:
            break
    c = -R.T @ theta[:3]  # T = -R c |T|
    return c / np.linalg.norm(c)


def _full_window_points(scale, road, vo_start, vo_end, prior, t1: float, n: np.ndarray,
                        R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The window's road points in the corridor (`RoadPlaneScale._road_points` for the
    motion R (X2 = R X1 + T), t unit, and the normal n), those followed through the window:
    (M, 3) normalised, at its start and end."""
    x1, x2, _, frac, _ = scale._road_points(road, vo_start, vo_end, n, R, t, prior.curvature,
                                            t1)
    if frac is not None:
        x1, x2 = x1[frac == 1.0], x2[frac == 1.0]
    return x1, x2


def _road_pitch(scale, road, vo_start, vo_end, prior, t1: float, w, R_rel: np.ndarray,
                c: np.ndarray) -> float:
    """Pitch (deg) of the road points' own direction of travel in a window, the points
    chosen as those within the window's threshold of the motion (`R_rel`, `c`, the window's
    length and normal); NaN with fewer than MIN_ROAD_POINTS or without a length."""
    if w.motion is None or not w.length > 0:
        return math.nan
    n = w.motion[2]
    R = R_rel.T
    t = -R @ c
    x1, x2 = _full_window_points(scale, road, vo_start, vo_end, prior, t1, n, R, t)
    if len(x1) < MIN_ROAD_POINTS:
        return math.nan
    moved_px = np.linalg.norm((x2[:, :2] - x1[:, :2]) * scale.f, axis=1)
    res = reprojection_residuals(x1, x2, R, t, n, scale.h, w.length, scale.f)
    p = scale.pcfg
    inl = np.isfinite(res) & (res < p.threshold_px + p.threshold_share * moved_px)
    if inl.sum() < MIN_ROAD_POINTS:
        return math.nan
    return _angles_deg(road_direction(x1[inl], x2[inl], R, t * w.length / scale.h, n,
                                      scale.f))[0]


def _record_points(seen: Windows, scale, road, vo_start, vo_end, prior, t1: float, w,
                   R_rel: np.ndarray, c: np.ndarray, travel: float) -> None:
    """Each road point's own length with the motion `R_rel`, `c` the window was measured
    with and its normal, against the reference's length `travel` (m), and its distance
    ahead (m: the runs are metric)."""
    n = w.motion[2]
    R = R_rel.T
    t = -R @ (c / np.linalg.norm(c))
    x1, x2 = _full_window_points(scale, road, vo_start, vo_end, prior, t1, n, R, t)
    moved_px = np.linalg.norm((x2[:, :2] - x1[:, :2]) * scale.f, axis=1)
    keep = moved_px >= MIN_MOTION_PX
    seen.point_ratio.append(point_lengths(x1[keep], x2[keep], R, t, n, scale.h) / travel)
    seen.point_depth.append(plane_points(x1[keep], n, scale.h)[:, 2])


def spied_run(drive: Path, ref: Reference, opts: RunOptions, rotation: bool = False,
              direction: bool = False) -> tuple[float, Windows]:
    """One run of `drive` (its path length, m) with `measure` watched and fed the ground
    truth's `rotation` and/or `direction` of travel instead of the VO's."""
    seen = Windows()
    original = road_scale.RoadPlaneScale.measure

    def spy(self, R_rel, c, moved, still, road, vo_start, vo_end, prior, t0, t1):
        R_ref, c_ref, travel = ref.motion(t0, t1)
        if (rotation or direction) and not still and travel > 0:
            R_rel = R_ref if rotation else R_rel
            c = c_ref if direction or not np.any(c) else c  # no VO direction: the reference's
            moved = True
        w = original(self, R_rel, c, moved, still, road, vo_start, vo_end, prior, t0, t1)
        if travel < MIN_TRAVEL_M or not np.any(c):
            return w
        seen.travel.append(travel)
        seen.measured.append(w.length)  # m: the runs are metric
        if not (rotation or direction):
            c = np.asarray(c, dtype=np.float64)
            (p, y), (pr, yr) = _angles_deg(c / np.linalg.norm(c)), _angles_deg(c_ref)
            seen.yaw_err.append(y - yr)
            seen.pitch.append((p, pr))
            road_p = [_road_pitch(self, road, vo_start, vo_end, prior, t1, w, R_m, c_m)
                      for R_m, c_m in ((R_rel, c / np.linalg.norm(c)), (R_ref, c_ref))]
            if all(math.isfinite(x) for x in road_p):
                seen.road_pitch.append((road_p[0] - p, road_p[0] - pr, road_p[1] - p,
                                        road_p[1] - pr))
        if (rotation == direction) and w.motion is not None:  # as run, or fed both
            _record_points(seen, self, road, vo_start, vo_end, prior, t1, w, R_rel, c, travel)
        return w

    road_scale.RoadPlaneScale.measure = spy  # type: ignore[method-assign]
    try:
        result = run(drive, options=opts)
    finally:
        road_scale.RoadPlaneScale.measure = original  # type: ignore[method-assign]
    return result.path_length, seen


def report(name: str, ref: Reference, h: float, vo: tuple[float, Windows],
           lengths: dict[str, float], fed: tuple[float, Windows]) -> None:
    truth = path_length(ref.poses[:, :3, 3])
    (len_vo, w_vo), (len_ref, w_ref) = vo, fed
    print(f"\n== {name}: {truth:.1f} m of reference path")
    print(f"path length error: as run {100 * (len_vo / truth - 1):+.1f} %; the scale stage "
          "given the reference's " + ", ".join(f"{k} {100 * (v / truth - 1):+.1f} %"
                                               for k, v in lengths.items())
          + f", both {100 * (len_ref / truth - 1):+.1f} %")
    pitch = np.array(w_vo.pitch)  # (windows, 2): the VO's, the reference's
    pe, ye = pitch[:, 0] - pitch[:, 1], np.array(w_vo.yaw_err)
    print(f"VO direction of travel - reference ({len(pe)} windows of {MIN_TRAVEL_M} m or "
          f"more): pitch {pe.mean():+.2f} (SD {pe.std():.2f}) deg, yaw {ye.mean():+.2f} "
          f"(SD {ye.std():.2f}) deg")
    steps = np.diff(pitch, axis=0)
    print(f"  window to window, the direction's pitch changes by (SD) {steps[:, 0].std():.2f} "
          f"deg in the VO, {steps[:, 1].std():.2f} in the reference (the camera's own pitching "
          f"is in both; the larger has the more noise)")
    if w_vo.road_pitch:
        rp = np.array(w_vo.road_pitch)
        se = rp.std(axis=0) / math.sqrt(len(rp))
        print(f"  the road points' own direction of travel ({len(rp)} windows with "
              f"{MIN_ROAD_POINTS} road points or more), pitch: points chosen by the VO's "
              f"motion {rp[:, 0].mean():+.2f} (SE {se[0]:.2f}) deg from the VO's, "
              f"{rp[:, 1].mean():+.2f} (SE {se[1]:.2f}) from the reference's; chosen by the "
              f"reference's motion {rp[:, 2].mean():+.2f} (SE {se[2]:.2f}) from the VO's, "
              f"{rp[:, 3].mean():+.2f} (SE {se[3]:.2f}) from the reference's")
    for label, seen in (("the VO's motion (as run)", w_vo), ("the reference's motion", w_ref)):
        _implied_heights(label, seen, h)


def _implied_heights(label: str, seen: Windows, h: float) -> None:
    """Print the camera height the road points imply with the motion of `label`."""
    travel, measured = np.array(seen.travel), np.array(seen.measured)
    ok = np.isfinite(measured) & (measured > 0)
    implied = h * travel[ok] / measured[ok]
    q1, med, q3 = np.percentile(implied, [25, 50, 75])
    print(f"camera height the road implies with {label} ({ok.sum()} windows with a length): "
          f"median {med:.3f} m (quartiles {q1:.3f}-{q3:.3f}); given {h:.2f}")
    if seen.point_ratio:
        ratio = np.concatenate(seen.point_ratio)
        depth = np.concatenate(seen.point_depth)
        good = np.isfinite(ratio) & (ratio > 0.2) & (ratio < 5.0)
        cells = []
        for lo, hi in BANDS_M:
            sel = good & (depth >= lo) & (depth < hi)
            cells.append(f"{lo:.0f}-{hi:.0f} m: {h / np.median(ratio[sel]):.3f} ({sel.sum()})"
                         if sel.sum() >= 10 else f"{lo:.0f}-{hi:.0f} m: -")
        print("  per point, by distance ahead (points): " + "; ".join(cells))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drives", nargs="+", default=list(DRIVES),
                    help="KITTI drives of the shared data by name, or folders in their layout "
                         "(image_0/, calib.txt, poses.txt, times.txt: `dashvo synth` makes them)")
    ap.add_argument("--camera-height", type=float, default=1.65)
    ap.add_argument("--seed", type=int, default=None, help="speed.seed and motion.seed")
    ap.add_argument("--config", default=None, help="a TOML configuration for both runs")
    args = ap.parse_args()
    data = os.environ.get("DASHVO_DATA")
    print(f"camera height {args.camera_height} m; configuration "
          f"{args.config or 'default'}; seed {args.seed if args.seed is not None else 'default'}")
    for name in args.drives:
        drive = Path(name)
        if not (drive / "poses.txt").exists():
            if not data:
                raise SystemExit(f"{name}: no poses.txt there; set DASHVO_DATA to find the "
                                 "shared drives by name")
            drive = Path(data) / "kitti" / name
        ref = Reference.load(drive)
        cfg = load_config(args.config)
        if args.seed is not None:
            cfg.speed.seed = cfg.motion.seed = args.seed
        opts = RunOptions(camera_height=args.camera_height, config=cfg)
        vo = spied_run(drive, ref, opts)
        lengths = {"rotation": spied_run(drive, ref, opts, rotation=True)[0],
                   "direction": spied_run(drive, ref, opts, direction=True)[0]}
        fed = spied_run(drive, ref, opts, rotation=True, direction=True)
        report(drive.name, ref, args.camera_height, vo, lengths, fed)


if __name__ == "__main__":
    main()
