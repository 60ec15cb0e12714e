"""GPS fusion measured: KITTI raw_0005 with a degraded consumer GPS, and the GoPro walks.

    DASHVO_DATA=../shared/data python bench/fusion.py [--seeds 0,1,2,3,4,5] [--noise 2.5]
        [--rate 1] [--gap 4] [--outliers 0] [--unit-free] [--gopro] [--scale-prior known]

raw_0005 (91 frames, 9.3 s, 33.6 m). Ground truth: the left camera's path in local east-north-
up metres, from the OXTS positions and attitudes and the camera-IMU calibration (it matches
poses.txt to a few centimetres after a rigid fit; printed). The degraded GPS samples that path
at `--rate` Hz with white horizontal noise of `--noise` m RMS (2D; vertical 2x), a dropout of
`--gap` s at a seeded place inside the drive, and `--outliers` points moved 20-30 m; it is the
GPS of an antenna on the camera (no lever arm). The VO runs once, metric from the camera
height 1.65 m (`dashvo run raw_0005 --camera-height 1.65`), then per seed:

- GPS alone: the GPS linearly interpolated at the frame times (across the dropout too);
- VO alone: the metric VO path, se3-aligned to the ground truth (rigid: its best case, the
  alignment uses the ground truth itself); with `--unit-free` the VO runs without the camera
  height (its lengths in camera heights, the fusion's scale from the GPS alone) and the VO
  alone is sim3-aligned (column "VO sim3");
- fused: `dashvo.fusion.gps.fuse_gps` of the same VO with the degraded GPS.

ATE (RMS of the 3D position error, m) over all frames and over the frames inside the dropout,
each trajectory se3-aligned to the ground truth; for GPS alone and fused also "abs", with no
alignment at all (both are in ENU already: what a map shows). `--gopro` fuses each GoPro walk
with its own GPS and prints the fused path's distance from the GPS track.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from dashvo.config import load_config
from dashvo.fusion.gps import FusionOptions, fuse_gps, gps_sigmas
from dashvo.runner import run_pipeline
from dashvo.speed.road_scale import RoadPlaneScale
from dashvo.telemetry.gps import geodetic_to_enu, track_enu
from dashvo.trajectory.align import umeyama

CAMERA_HEIGHT = 1.65


def _calib(path: Path) -> tuple[np.ndarray, np.ndarray]:
    vals = {}
    for line in path.read_text().splitlines():
        k, _, v = line.partition(":")
        vals[k.strip()] = v
    return (np.array(vals["R"].split(), float).reshape(3, 3), np.array(vals["T"].split(), float))


def camera_enu(drive: Path) -> np.ndarray:
    """(N, 3) the left camera's path in ENU m around the first OXTS point: each OXTS pose
    (Rz(yaw) Ry(pitch) Rx(roll), x forward, y left, z up) applied to the camera's place in
    the IMU frame (calib_imu_to_velo, calib_velo_to_cam)."""
    files = sorted((drive / "oxts" / "data").glob("*.txt"))
    ox = np.array([np.loadtxt(f)[:6] for f in files])
    Riv, tiv = _calib(drive / "calib_imu_to_velo.txt")
    Rvc, tvc = _calib(drive / "calib_velo_to_cam.txt")
    R_ci, t_ci = Rvc @ Riv, Rvc @ tiv + tvc  # IMU -> camera
    cam_in_imu = -R_ci.T @ t_ci
    enu = geodetic_to_enu(ox[:, 0], ox[:, 1], ox[:, 2], ox[0, 0], ox[0, 1], ox[0, 2])
    out = np.empty_like(enu)
    for k, (roll, pitch, yaw) in enumerate(ox[:, 3:6]):
        cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                                  np.cos(yaw), np.sin(yaw))
        Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        out[k] = Rz @ Ry @ Rx @ cam_in_imu + enu[k]
    return out


def degraded_gps(t: np.ndarray, truth: np.ndarray, seed: int, noise_m: float, rate_hz: float,
                 gap_s: float, outliers: int) -> tuple[np.ndarray, np.ndarray, tuple]:
    """(times (M,), ENU (M, 3), (gap start, gap end)): the true path sampled at `rate_hz`
    from a seeded phase, `noise_m` RMS horizontal noise, a `gap_s` dropout, outliers."""
    rng = np.random.default_rng(seed)
    tg = np.arange(t[0] + rng.uniform(0, 1 / rate_hz), t[-1], 1 / rate_hz)
    g0 = rng.uniform(t[0] + 1.5, t[-1] - 1.5 - gap_s)
    gap = (g0, g0 + gap_s)
    tg = tg[(tg < gap[0]) | (tg > gap[1])]
    pos = np.column_stack([np.interp(tg, t, truth[:, c]) for c in range(3)])
    pos[:, :2] += rng.normal(0, noise_m / np.sqrt(2), (len(tg), 2))
    pos[:, 2] += rng.normal(0, 2 * noise_m / np.sqrt(2), len(tg))
    for k in rng.choice(len(tg), size=min(outliers, len(tg)), replace=False):
        a = rng.uniform(0, 2 * np.pi)
        pos[k, :2] += rng.uniform(20, 30) * np.array([np.cos(a), np.sin(a)])
    return tg, pos, gap


def ate(est: np.ndarray, ref: np.ndarray, mask: np.ndarray | None = None,
        align: bool = True, scale: bool = False) -> float:
    """RMS 3D position error (m) over `mask`, after a rigid (similarity with `scale`) fit
    over all frames (align)."""
    e = umeyama(est, ref, with_scale=scale).apply(est) if align else est
    d = np.linalg.norm(e - ref, axis=1)
    return float(np.sqrt(np.mean(d[mask] ** 2))) if mask is not None else \
        float(np.sqrt(np.mean(d**2)))


def run_vo(path: Path, height: float | None, fov: float | None = None):
    """The VO run as `dashvo run PATH [--camera-height H]` makes it."""
    cfg = load_config(None)
    cfg.speed.enabled = True
    res = run_pipeline(path, cfg, fov_deg=fov,
                       speed_factory=lambda cam: RoadPlaneScale(cam, cfg.speed, height, None))
    rot = np.array([r.pose[:3, :3] for r in res.records])
    speed = np.array([s.smoothed for s in res.speed_samples]) if res.speed_samples else None
    return res.times, res.positions, rot, speed, res.unit


def kitti(args, data: Path) -> None:
    drive = data / "kitti" / "raw_0005"
    truth = camera_enu(drive)
    gt_cam = np.loadtxt(drive / "poses.txt").reshape(-1, 3, 4)[:, :, 3]
    check = ate(gt_cam, truth)
    t, p, R, speed, unit = run_vo(drive, None if args.unit_free else CAMERA_HEIGHT)
    sim = unit != "m"
    vo = "VO sim3" if sim else "VO se3"
    print(f"raw_0005: {len(t)} frames, {t[-1] - t[0]:.1f} s; ground truth ENU vs poses.txt "
          f"{check:.3f} m RMS after a rigid fit; VO {unit}")
    print(f"degraded GPS: {args.noise} m RMS horizontal, {args.rate} Hz, {args.gap} s dropout, "
          f"{args.outliers} outlier(s)")
    head = (f"{'seed':>4} {'GPS':>6} {'GPS abs':>7} {vo:>6} {'fused':>6} {'fus abs':>7}"
            f" | in gap: {'GPS':>6} {'GPS abs':>7} {vo:>6} {'fused':>6} {'fus abs':>7}"
            f" | scale")
    print(head)
    # KITTI's calibration and camera height are known: `dashvo run --fuse gps` trusts such a
    # scale more (FusionOptions.for_scale)
    opts = FusionOptions().for_scale(args.scale_prior == "known")
    rows = []
    for seed in args.seeds:
        tg, g, gap = degraded_gps(t, truth, seed, args.noise, args.rate, args.gap,
                                  args.outliers)
        inside = (t > gap[0]) & (t < gap[1])
        gps_alone = np.column_stack([np.interp(t, tg, g[:, c]) for c in range(3)])
        fus = fuse_gps(t, p, R, tg, g, gps_sigmas(len(tg), None, opts),
                       metric=unit == "m", speed=speed, options=opts)
        if not fus.fused:
            print(f"{seed:>4} not fused: {fus.status.value}: {fus.reason}")
            continue
        f = fus.positions
        row = [ate(gps_alone, truth), ate(gps_alone, truth, align=False),
               ate(p, truth, scale=sim),
               ate(f, truth), ate(f, truth, align=False),
               ate(gps_alone, truth, inside), ate(gps_alone, truth, inside, align=False),
               ate(p, truth, inside, scale=sim), ate(f, truth, inside),
               ate(f, truth, inside, False)]
        rows.append(row)
        print(f"{seed:>4} " + " ".join(f"{x:6.2f} " if i in (1, 4, 6, 9) else f"{x:6.2f}"
                                       for i, x in enumerate(row[:5]))
              + " |         " + " ".join(f"{x:6.2f} " if i in (1, 4) else f"{x:6.2f}"
                                        for i, x in enumerate(row[5:]))
              + f" | {np.median(fus.scale):.3f}")
    if rows:
        a = np.array(rows)
        for name, fn in (("mean", np.mean), ("max", np.max)):
            v = fn(a, axis=0)
            print(f"{name:>4} " + " ".join(f"{x:6.2f} " if i in (1, 4) else f"{x:6.2f}"
                                           for i, x in enumerate(v[:5]))
                  + " |         " + " ".join(f"{x:6.2f} " if i in (1, 4) else f"{x:6.2f}"
                                            for i, x in enumerate(v[5:])))
        wins = int(np.sum((a[:, 3] < a[:, 0]) & (a[:, 3] < a[:, 2]) & (a[:, 8] < a[:, 5])
                          & (a[:, 8] < a[:, 7])))
        print(f"fused below GPS alone and VO alone ({vo}), overall and in the gap: {wins} of "
              f"{len(a)} seeds")


def gopro(data: Path) -> None:
    from dashvo.telemetry.gpx import load_gps_track

    for video in sorted((data / "gopro").glob("*.mp4")):
        try:
            track = load_gps_track(video)
        except Exception as exc:  # noqa: BLE001 - a walk without GPS is reported, not fatal
            print(f"{video.name}: no GPS ({exc})")
            continue
        t, p, R, speed, unit = run_vo(video, None, fov=90)
        enu = track_enu(track)
        fus = fuse_gps(t, p, R, track.t, enu, gps_sigmas(len(track), track.dop,
                                                          FusionOptions()),
                       metric=unit == "m", speed=speed)
        if not fus.fused:
            print(f"{video.name}: not fused: {fus.reason}")
            continue
        r = fus.gps_residual_m
        print(f"{video.name}: {len(t)} frames, {len(track)} GPS points; fused path to GPS "
              f"RMS {np.sqrt(np.mean(r**2)):.2f} m, max {r.max():.2f} m; similarity alone "
              f"RMS {np.sqrt(np.mean(fus.similarity.residuals_m**2)):.2f} m; scale "
              f"{np.median(fus.scale):.3f} m per VO unit; noise factor {fus.noise_factor:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2,3,4,5",
                    type=lambda s: [int(x) for x in s.split(",")])
    ap.add_argument("--noise", type=float, default=2.5, help="horizontal RMS, m")
    ap.add_argument("--rate", type=float, default=1.0, help="Hz")
    ap.add_argument("--gap", type=float, default=4.0, help="dropout, s")
    ap.add_argument("--outliers", type=int, default=0)
    ap.add_argument("--unit-free", action="store_true",
                    help="the VO without the camera height: the scale from the GPS alone")
    ap.add_argument("--gopro", action="store_true", help="the GoPro walks too")
    ap.add_argument("--scale-prior", choices=("known", "guessed"), default="known",
                    help="the metric VO's scale prior: KITTI's calibration and height (known, "
                    "what dashvo run takes here) or that of a guessed camera or height")
    args = ap.parse_args()
    data = Path(os.environ.get("DASHVO_DATA", "../shared/data"))
    kitti(args, data)
    if args.gopro:
        gopro(data)


if __name__ == "__main__":
    main()
