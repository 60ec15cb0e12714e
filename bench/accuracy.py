"""Accuracy of dashvo on every real drive in DASHVO_DATA, beside a classic peer: one table.

    DASHVO_DATA=../shared/data python bench/accuracy.py
        [--drives snippet_a seq00_200 raw_0005 gopro karma dashcam] [--seeds 0 1 2] [--no-peer]
        [--dashvo-arg=--config=x.toml ...] [--json FILE] [--jobs N] [--work DIR]
        [--every K | --shown-at FPS]

dashvo runs through its command line (`python -m dashvo.cli.main run INPUT --out TMP --quiet
...`) in a subprocess, so the bench measures what a user gets whatever the pipeline's
internals; the numbers come from the files of the run (`trajectory.tum`, `speed.csv`,
`summary.json`) and are computed with dashvo's own evaluation code (`dashvo.evaluation`,
`dashvo.speed.reference`, `dashvo.telemetry`). The subprocess imports the same dashvo as
this script (its `src` folder is put first on PYTHONPATH).

Runs per drive:
- KITTI (`kitti/snippet_a`, `kitti/seq00_200`, `kitti/raw_0005`): a unit-free run (no camera
  height: sim3 ATE and headings) and a metric run (`--camera-height 1.65`: path length,
  KITTI t_err / r_err, SE3 ATE, speed against the ground truth).
- GoPro `gopro/max-heromode.mp4`: `--gps auto`, the camera guessed from the lens settings the
  recording names (an equidistant fisheye of its 137.4 deg diagonal field of view): the path
  against its GPS5 track, the heading against the camera's own orientation, the visual speed
  against the GPS speed (README).
  `gopro_imu` is the same two runs with `--imu auto` (the gyro turns the trajectory).
- Karma `gopro/karma.mp4` (HERO5 on a drone along a coastal cliff; no lens settings: the 70
  deg guess; no road plane): the same figures, the heading against the integrated gyro (the
  HERO5 writes no CORI); `karma_imu` with `--imu auto`.
- dashcam `dashcam/solidWhiteRight.mp4`: no ground truth; the median metric speed at the
  assumed camera height DASHCAM_HEIGHT_M, beside the speed the lane dashes pass at
  (`dashvo.evaluation.lane_dashes`, the US federal 40 ft period: an independent reference
  that needs no camera model; California's 48 ft would make it 20 % higher).
The peer (`bench/peer.py`, mono-vo's method without ground-truth scale) runs once per
KITTI drive and on the GoPro clips (with the same camera as dashvo's run); it is deterministic.

`--seeds` runs every dashvo run once per seed, with `speed.seed` and `motion.seed` (the
samples of the essential matrix's robust fit) set by a temporary TOML (merged with a
`--config` given through `--dashvo-arg`); without it the configuration's own seeds are used.
The figures move with the seed as much as with many a change of method: compare ranges.
`--every K` runs the KITTI drives (and the peer) on every K-th frame, with the drives' real
times: K times the distance a frame, as a car K times faster at the same frame rate or a
camera at a K-th of it (the shared drives move 0.4-1.2 m a frame; a highway at 10 Hz 2.5-3).
`--shown-at FPS` runs the KITTI drives converted to FPS frames/s by showing frames again, as
a frame-rate converter does (10 Hz shown at 12.5, 15 or 30: each slot shows the frame nearest
its time), against their poses repeated the same way; the speed reference is the unconverted
poses' own (or raw_0005's OXTS speed).
`--dashvo-arg` values are split like a shell line and appended to every dashvo
run (they come last, so they win). A run that fails prints one line and leaves FAIL in its
cells; the bench goes on.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

import dashvo
from dashvo.evaluation.report import EvalOptions, EvaluationResult, evaluate_trajectories
from dashvo.trajectory.poses import path_length, yaw_deg
from dashvo.trajectory.readers import Trajectory, read_trajectory

KITTI_HEIGHT_M = 1.65  # KITTI recording car: left grey camera above the road
DASHCAM_HEIGHT_M = 1.35  # assumed for solidWhiteRight.mp4 (no calibration, no ground truth)
RUN_TIMEOUT_S = 900.0
BENCH_DIR = Path(__file__).resolve().parent
DASHVO_SRC = Path(dashvo.__file__).resolve().parents[1]


# ------------------------------------------------------------------ metric helpers (pure)
def relative_yaws_deg(poses: np.ndarray) -> np.ndarray:
    """(N,) heading (deg) of each camera-to-world pose (N, 4, 4) relative to the first one:
    `yaw_deg(R_0^T R_k)`, the turn about the first camera's vertical (y) axis."""
    R = np.asarray(poses, dtype=np.float64)[:, :3, :3]
    return np.array([yaw_deg(R[0].T @ Rk) for Rk in R])


def wrap_deg(angle: np.ndarray | float) -> np.ndarray:
    """Angle(s) in degrees wrapped into [-180, 180)."""
    return (np.asarray(angle, dtype=np.float64) + 180.0) % 360.0 - 180.0


def heading_errors(ref_poses: np.ndarray, est_poses: np.ndarray) -> tuple[float, float]:
    """Heading errors (deg) of paired poses (N, 4, 4), no alignment (both relative to their
    first pose): |yaw change first->last of the estimate - that of the reference|, and the
    maximum over all frames of |yaw_est(k) - yaw_ref(k)| (differences wrapped to +-180)."""
    d = np.abs(wrap_deg(relative_yaws_deg(est_poses) - relative_yaws_deg(ref_poses)))
    return float(d[-1]), float(d.max())


def _evaluate(ref: Trajectory, est: Trajectory, align: str,
              skip_fill: bool = False) -> EvaluationResult:
    """dashvo's evaluation (association as `dashvo evaluate`: by index for a reference
    without times) with the given alignment; `skip_fill` as `dashvo evaluate --skip-fill`."""
    return evaluate_trajectories(ref, est, EvalOptions(align=align, by_index=ref.times is None,
                                                       skip_fill=skip_fill))


def unit_free_metrics(ref: Trajectory, est: Trajectory) -> dict:
    """Figures of a trajectory of any scale against a reference: `ate_pct` (sim3-aligned ATE
    RMS as % of the reference path), `ate_sim3_m`, `sim3_scale`, `heading_change_err_deg`,
    `heading_max_err_deg` (see `heading_errors`), reference path length and yaw changes."""
    sim3 = _evaluate(ref, est, "sim3")
    raw = _evaluate(ref, est, "none")
    length = path_length(sim3.ref_poses[:, :3, 3])
    change, worst = heading_errors(raw.ref_poses, raw.est_poses)
    return {
        "ate_pct": 100.0 * sim3.ate.stats.rmse / length if length > 0 else math.nan,
        "ate_sim3_m": sim3.ate.stats.rmse,
        "sim3_scale": sim3.alignment.s,
        "heading_change_err_deg": change,
        "heading_max_err_deg": worst,
        "ref_path_m": length,
        "ref_yaw_change_deg": float(relative_yaws_deg(raw.ref_poses)[-1]),
        "est_yaw_change_deg": float(relative_yaws_deg(raw.est_poses)[-1]),
        "pairs": sim3.n_pairs,
    }


def _path_err_pct(result: EvaluationResult) -> float:
    """Signed error (%) of the estimate's path length against the reference's."""
    ref_len = path_length(result.ref_poses[:, :3, 3])
    est_len = path_length(result.est_poses[:, :3, 3])
    return 100.0 * (est_len / ref_len - 1.0) if ref_len > 0 else math.nan


def metric_metrics(ref: Trajectory, est: Trajectory) -> dict:
    """Figures of a metric trajectory against a metric reference: `path_err_pct` (signed, of
    the estimate's path length against the reference's), the KITTI metric on the unaligned
    poses (`t_err_pct`, `r_err_deg_100m`: NaN when the path is shorter than 100 m;
    `kitti_segments`), `ate_se3_m` (rigid alignment) and the heading errors. Where the
    reference begins or ends with a constant-motion fill (`dashvo.evaluation.reference_fill`:
    KITTI 00's first 14 poses), `path_err_measured_pct` and `t_err_measured_pct` are the
    same figures without it (NaN without a fill), and `fill_poses` the poses left out."""
    raw = _evaluate(ref, est, "none")
    se3 = _evaluate(ref, est, "se3")
    ref_len = path_length(raw.ref_poses[:, :3, 3])
    est_len = path_length(raw.est_poses[:, :3, 3])
    change, worst = heading_errors(raw.ref_poses, raw.est_poses)
    measured = _evaluate(ref, est, "none", skip_fill=True) if raw.reference_fill else None
    m_path, m_terr, left_out = math.nan, math.nan, 0
    if measured is not None and measured.kept_pairs is not None:
        m_path = _path_err_pct(measured)
        m_terr = measured.kitti.t_err_pct
        left_out = raw.n_pairs - measured.n_pairs
    return {
        "path_err_measured_pct": m_path,
        "t_err_measured_pct": m_terr,
        "fill_poses": left_out,
        "path_err_pct": _path_err_pct(raw),
        "path_m": est_len,
        "ref_path_m": ref_len,
        "t_err_pct": raw.kitti.t_err_pct,
        "r_err_deg_100m": raw.kitti.r_err_deg_per_100m,
        "kitti_segments": raw.kitti.count,
        "ate_se3_m": se3.ate.stats.rmse,
        "heading_change_err_deg": change,
        "heading_max_err_deg": worst,
    }


def speed_metrics(samples: Sequence, ref_times: np.ndarray, ref_speeds: np.ndarray) -> dict:
    """The smoothed speed against a reference, by `dashvo.speed.reference.compare_speed`
    (reference interpolated to the sample times; samples outside its span left out; median
    of |s - r| / r over samples with r >= 0.5 m/s; Pearson r over all compared samples):
    `speed_med_rel_err_pct`, `speed_corr`, plus compare_speed's own dict as `compare`."""
    from dashvo.speed.reference import compare_speed

    c = compare_speed(samples, ref_times, ref_speeds)
    sm = c.get("smoothed", {})
    med = sm.get("median_relative_error", math.nan)
    return {"speed_med_rel_err_pct": 100.0 * med, "speed_corr": sm.get("correlation", math.nan),
            "speed_compared": c.get("n_compared", 0), "compare": c}


# ------------------------------------------------------------------ drives and runs
@dataclass(frozen=True)
class Drive:
    """A drive of the shared data: `name` for --drives, `path` under DASHVO_DATA, `kind`
    kitti | gopro | dashcam, `speed_ref` poses | oxts | csv (KITTI speed reference: its
    poses, the OXTS's speed.csv, or a speed.csv made by the bench)."""

    name: str
    path: str
    kind: str
    speed_ref: str = "poses"
    args: tuple[str, ...] = ()  # more `dashvo run` arguments for every dashvo run of it


DRIVES = (
    Drive("snippet_a", "kitti/snippet_a", "kitti"),
    Drive("seq00_200", "kitti/seq00_200", "kitti"),
    Drive("raw_0005", "kitti/raw_0005", "kitti", speed_ref="oxts"),
    Drive("gopro", "gopro/max-heromode.mp4", "gopro"),
    Drive("gopro_imu", "gopro/max-heromode.mp4", "gopro", args=("--imu", "auto")),
    Drive("karma", "gopro/karma.mp4", "gopro"),
    Drive("karma_imu", "gopro/karma.mp4", "gopro", args=("--imu", "auto")),
    Drive("dashcam", "dashcam/solidWhiteRight.mp4", "dashcam"),
)

# dashvo's runs per kind of drive: variant -> `dashvo run` arguments
VARIANTS: dict[str, dict[str, list[str]]] = {
    "kitti": {"unit-free": [], "metric": ["--camera-height", str(KITTI_HEIGHT_M)]},
    "gopro": {"path": ["--gps", "auto"]},
    "dashcam": {"metric": ["--camera-height", str(DASHCAM_HEIGHT_M)]},
}
PEER_ARGS: dict[str, list[str]] = {"kitti": [], "gopro": []}


@dataclass(frozen=True)
class Column:
    key: str
    header: str
    fmt: str
    meaning: str


COLUMNS = (
    Column("ate_pct", "ATE%", "{:.3f}",
           "unit-free run: sim3-aligned ATE RMS, % of the ground-truth path length"),
    Column("heading_change_err_deg", "dYaw", "{:.2f}",
           "unit-free run: |yaw change first->last, estimate - ground truth| (deg)"),
    Column("heading_max_err_deg", "maxYaw", "{:.2f}",
           "unit-free run: max over frames of |yaw difference|, no alignment (deg)"),
    Column("path_err_pct", "len%", "{:+.1f}",
           f"metric run (--camera-height {KITTI_HEIGHT_M}): path length error vs ground truth"),
    Column("t_err_pct", "t_err%", "{:.2f}",
           "metric run: KITTI t_err, unaligned (n/a: path under 100 m)"),
    Column("path_err_measured_pct", "len%m", "{:+.1f}",
           "metric run: len% without the ground truth's constant-motion fill at its start "
           "(KITTI 00: poses 0-13, snippet_a: 0-11 repeat one motion exactly; not measured)"),
    Column("t_err_measured_pct", "t_err%m", "{:.2f}",
           "metric run: t_err% without that fill (KITTI's first frames every 10 after it)"),
    Column("r_err_deg_100m", "r_err", "{:.2f}",
           "metric run: KITTI r_err, deg/100 m, unaligned"),
    Column("ate_se3_m", "ATEse3", "{:.2f}", "metric run: SE3 (rigid) aligned ATE RMS (m)"),
    Column("speed_med_rel_err_pct", "v_err%", "{:.1f}",
           "metric run: median relative error of speed.csv's smoothed speed vs reference"),
    Column("speed_corr", "v_r", "{:.2f}",
           "metric run: Pearson r of the smoothed speed vs reference speed"),
    Column("gps_rms_m", "GPS_m", "{:.3f}",
           "GoPro (--gps auto, the camera from the lens settings): path RMS vs GPS5 after 2D "
           "similarity (m; karma: its GPS, 70 deg guessed)"),
    Column("imu_heading_rms_deg", "IMUyaw", "{:.2f}",
           "GoPro path run: heading RMS against the camera's own orientation CORI x IORI "
           "(deg; with --imu auto partly circular: CORI is GoPro's fusion of the same gyro; "
           "karma: against the integrated gyro)"),
    Column("gps_speed_corr", "GPS_r", "{:.2f}",
           "GoPro (the same run): Pearson r, visual vs GPS speed"),
    Column("gps_speed_lag_s", "lag_s", "{:+.2f}",
           "GoPro: the delay (s) at which the GPS speed correlates best with the visual speed "
           "(positive: the GPS's comes late; n/a: none within 0.5 s)"),
    Column("gps_speed_corr_at_lag", "GPS_r@lag", "{:.2f}",
           "GoPro: GPS_r with the GPS speed taken that much earlier (the best of the delays "
           "searched: not the issue's check, which GPS_r is)"),
    Column("median_speed_mps", "v_med", "{:.1f}",
           f"dashcam (--camera-height {DASHCAM_HEIGHT_M}, assumed): median smoothed speed, m/s"
           " (no ground truth)"),
    Column("lane_dash_mps", "v_lane", "{:.1f}",
           "dashcam: speed from the lane dashes' passing frequency x 12.19 m (US federal "
           "period), m/s"),
    Column("lane_dash_err_pct", "lane%", "{:+.0f}",
           "dashcam: v_med against v_lane, % (the assumed height and a guessed focal length)"),
    Column("wall_s", "time_s", "{:.0f}", "wall time of the row's runs (s)"),
)
# which columns each run fills
VARIANT_COLUMNS = {
    ("kitti", "unit-free"): ("ate_pct", "heading_change_err_deg", "heading_max_err_deg"),
    ("kitti", "metric"): ("path_err_pct", "t_err_pct", "path_err_measured_pct",
                          "t_err_measured_pct", "r_err_deg_100m", "ate_se3_m",
                          "speed_med_rel_err_pct", "speed_corr"),
    ("gopro", "path"): ("gps_rms_m", "imu_heading_rms_deg", "gps_speed_corr",
                        "gps_speed_lag_s", "gps_speed_corr_at_lag"),
    ("dashcam", "metric"): ("median_speed_mps", "lane_dash_mps", "lane_dash_err_pct"),
    ("kitti", "peer"): ("ate_pct", "heading_change_err_deg", "heading_max_err_deg"),
    ("gopro", "peer"): ("gps_rms_m",),
}


@dataclass
class Task:
    """One run: dashvo (a variant, a seed or None for the configuration's own) or the peer."""

    drive: Drive
    method: str  # "dashvo" | "peer"
    variant: str
    seed: int | None = None

    @property
    def label(self) -> str:
        s = "" if self.seed is None else f" seed {self.seed}"
        return f"{self.drive.name} {self.method} {self.variant}{s}"


@dataclass
class Outcome:
    task: Task
    ok: bool = False
    error: str = ""
    wall_s: float = 0.0
    metrics: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


@dataclass
class Settings:
    data: Path
    work: Path
    extra_args: list[str]
    user_config: str | None
    preset: str
    timeout: float = RUN_TIMEOUT_S
    numerics: dict[str, str] = field(default_factory=dict)  # environment of the runs


# NumPy's and OpenCV's code without AVX-512, on a machine that has it: the README's table
# was measured on one without (docs/accuracy.md, how far the figures move with the machine)
AVX2_NUMERICS = {"NPY_DISABLE_CPU_FEATURES": "X86_V4,AVX512_ICL,AVX512_SPR",
                 "OPENCV_IPP": "avx2", "OPENCV_CPU_DISABLE": "AVX512-SKX,AVX512-CLX"}


def _child_env(numerics: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ) | (numerics or {})
    env["PYTHONPATH"] = os.pathsep.join([str(DASHVO_SRC)] + (
        [env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    env.setdefault("MPLBACKEND", "Agg")
    return env


def split_extra_args(values: Sequence[str]) -> tuple[list[str], str | None, str]:
    """`--dashvo-arg` values -> (arguments without --config, the --config file or None, the
    --preset or "paper"). Each value is split like a shell line."""
    args: list[str] = []
    for v in values:
        args.extend(shlex.split(v))
    out: list[str] = []
    config, preset = None, "paper"
    i = 0
    while i < len(args):
        a = args[i]
        if a == "--config" and i + 1 < len(args):
            config, i = args[i + 1], i + 2
            continue
        if a.startswith("--config="):
            config, i = a.split("=", 1)[1], i + 1
            continue
        if a == "--preset" and i + 1 < len(args):
            preset = args[i + 1]
        elif a.startswith("--preset="):
            preset = a.split("=", 1)[1]
        out.append(a)
        i += 1
    return out, config, preset


def config_for_seed(seed: int | None, s: Settings, folder: Path) -> list[str]:
    """The --config arguments of a run: the user's file as given without a seed; with one, a
    temporary TOML `[speed] seed = N`, `[motion] seed = N`, or the user's configuration with
    those seeds (complete,
    written by dashvo.config.config_to_toml)."""
    if seed is None:
        return ["--config", s.user_config] if s.user_config else []
    path = folder / f"seed{seed}.toml"
    if s.user_config is None:
        text = f"[speed]\nseed = {seed}\n\n[motion]\nseed = {seed}\n"
    else:
        from dashvo.config import config_to_toml, load_config

        cfg = load_config(s.user_config, s.preset)
        cfg.speed.seed = cfg.motion.seed = seed
        text = config_to_toml(cfg)
    path.write_text(text, encoding="utf-8")
    return ["--config", str(path)]


def _kitti_sequence(src: Path) -> tuple[list[Path], list[str], list[str]]:
    """A KITTI-style sequence's images (in order), poses.txt lines and times.txt entries
    (10 Hz from 0 when it has none), as text."""
    files = sorted((src / "image_0").glob("*.png"))
    poses = (src / "poses.txt").read_text(encoding="utf-8").splitlines()
    times_file = src / "times.txt"
    times = (times_file.read_text(encoding="utf-8").split() if times_file.exists()
             else [f"{k / 10.0:.6e}" for k in range(len(files))])
    return files, poses, times


def _write_kitti_sequence(src: Path, dst: Path, frames: Sequence[int],
                          times: Sequence[str]) -> None:
    """`dst`: frame k of it shows `src`'s frame `frames[k]` (image_0/, symlinks; its pose in
    poses.txt) at `times[k]` (times.txt); `src`'s calibration files and speed.csv copied."""
    files, poses, _ = _kitti_sequence(src)
    (dst / "image_0").mkdir(parents=True)
    for new, old in enumerate(frames):
        (dst / "image_0" / f"{new:06d}.png").symlink_to(files[old].resolve())
    (dst / "poses.txt").write_text("".join(poses[k] + "\n" for k in frames), encoding="utf-8")
    (dst / "times.txt").write_text("".join(t + "\n" for t in times), encoding="utf-8")
    for f in src.iterdir():
        if f.is_file() and (f.name.startswith("calib") or f.name == "speed.csv"):
            shutil.copy(f, dst / f.name)


def subsample_kitti(src: Path, dst: Path, every: int) -> None:
    """A KITTI-style sequence `dst` holding every `every`-th frame of `src` from frame 0:
    image_0/ (symlinks, renumbered), poses.txt and times.txt (10 Hz when `src` has none) of
    the same frames; calibration files and speed.csv (relative to the first image, which
    is kept) copied as they are."""
    files, _, times = _kitti_sequence(src)
    keep = list(range(0, len(files), every))
    _write_kitti_sequence(src, dst, keep, [times[k] for k in keep])


def shown_at_kitti(src: Path, dst: Path, fps: float) -> None:
    """`src` as footage converted to `fps` frames/s by showing frames again (what a frame-rate
    converter does: each slot, 1/fps s apart from the first frame's time, shows the frame
    nearest its time): `dst` holds image_0/ (symlinks, one per slot), times.txt (the slots'
    times), poses.txt (the pose of the frame each slot shows), the calibration files, and a
    speed.csv: raw_0005's own (OXTS), or the speed of `src`'s poses at their own times, so
    the speed reference does not see the repeats."""
    from dashvo.speed.reference import reference_speed_from_poses

    _, _, text = _kitti_sequence(src)
    times = np.array([float(t) for t in text])
    slots = np.arange(times[0], times[-1] + 0.5 / fps, 1.0 / fps)
    shown = np.clip(np.searchsorted(times, slots), 1, len(times) - 1)
    shown -= (slots - times[shown - 1]) < (times[shown] - slots)  # the nearer of the two
    _write_kitti_sequence(src, dst, [int(k) for k in shown], [f"{t:.6e}" for t in slots])
    if not (src / "speed.csv").exists():
        poses = np.loadtxt(src / "poses.txt", ndmin=2).reshape(-1, 3, 4)
        rt, rv = reference_speed_from_poses(times, poses)
        (dst / "speed.csv").write_text(
            "time_s,speed_mps\n" + "".join(f"{t - times[0]:.6f},{v:.4f}\n"
                                            for t, v in zip(rt, rv)), encoding="utf-8")


def prepare_drives(data: Path, work: Path, drives: list[Drive], every: int,
                   shown_at: float | None) -> tuple[Path, list[Drive]]:
    """The data folder the runs read and their drives: the shared data as it is, or its
    KITTI drives on every `every`-th frame or shown at `shown_at` frames/s, made in `work`
    (their speed reference then is the unconverted poses' own, from a speed.csv)."""
    if every > 1:
        run_data = work / f"every{every}"
        for d in drives:
            subsample_kitti(data / d.path, run_data / d.path, every)
        return run_data, drives
    if shown_at is not None:
        run_data = work / f"shown_at{shown_at:g}"
        for d in drives:
            shown_at_kitti(data / d.path, run_data / d.path, shown_at)
        return run_data, [replace(d, speed_ref="csv") if d.speed_ref == "poses" else d
                          for d in drives]
    return data, drives


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[-1] if lines else "(no output)"


def _run(cmd: list[str], timeout: float, numerics: dict[str, str] | None = None
         ) -> tuple[int, str]:
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                           env=_child_env(numerics))
    except subprocess.TimeoutExpired:
        return -1, f"timed out after {timeout:.0f} s"
    return r.returncode, "" if r.returncode == 0 else _last_line(r.stderr or r.stdout)


def _ground_truth(drive: Drive, data: Path, n: int) -> Trajectory:
    """The drive's poses.txt, its first `n` poses (a run writes one pose per frame from frame
    0, so a shorter run, e.g. with --max-frames, pairs with the start of the ground truth)."""
    gt = read_trajectory(data / drive.path / "poses.txt", "kitti")
    if n < len(gt):
        gt = Trajectory(gt.poses[:n], None, gt.frame_ids[:n], gt.format, gt.path)
    return gt


def _speed_reference(drive: Drive, data: Path, est: Trajectory,
                     gt: Trajectory) -> tuple[np.ndarray, np.ndarray, str]:
    """(times, speeds, label) of a KITTI drive's reference speed on the run's clock."""
    from dashvo.speed.reference import reference_speed_from_poses

    if drive.speed_ref in ("oxts", "csv"):
        a = np.loadtxt(data / drive.path / "speed.csv", delimiter=",", skiprows=1, ndmin=2)
        t0 = float(est.times[0]) if est.times is not None else 0.0
        label = ("OXTS ground speed (speed.csv)" if drive.speed_ref == "oxts"
                 else "the unconverted poses' speed (speed.csv)")
        return a[:, 0] + t0, a[:, 1], label
    times = est.times[: len(gt)] if est.times is not None else np.arange(len(gt)) / 10.0
    rt, rv = reference_speed_from_poses(times, gt.poses[: len(times)])
    return rt, rv, "poses.txt (reference_speed_from_poses)"


def _gps_rms(video: Path, est: Trajectory) -> float:
    """Path RMS (m) against the video's own GPS, by the function `dashvo run --gps` calls."""
    from dashvo.evaluation.telemetry_check import run_gps_check

    res = run_gps_check(video, est.times, est.positions)
    return float(res["gps"]["rms_m"])


def _dashvo_metrics(task: Task, out: Path, s: Settings, o: Outcome) -> None:
    from dashvo.speed.io import read_speed_csv

    d = task.drive
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    est = read_trajectory(out / "trajectory.tum", "tum")
    m = o.metrics
    m["frames"] = summary.get("frames")
    m["unit"] = summary.get("unit")
    m["run_wall_seconds"] = summary.get("wall_seconds")
    m["motion_estimates"] = summary.get("motion_estimates")
    gaps = summary.get("tracking_gaps") or []
    m["tracking_gaps"] = len(gaps)
    if gaps:
        o.notes.append(f"{task.label}: {len(gaps)} tracking gap(s) "
                       + ", ".join(f"frames {g['start_frame']}-{g['end_frame']}" for g in gaps))
    if d.kind == "kitti":
        gt = _ground_truth(d, s.data, len(est))
        if task.variant == "unit-free":
            m.update(unit_free_metrics(gt, est))
            own = summary.get("evaluation", {}).get("ate_m", {}).get("rmse")
            _cross_check(o, "sim3 ATE (m)", m["ate_sim3_m"], own)
        else:
            m.update(metric_metrics(gt, est))
            ev = summary.get("evaluation", {})
            _cross_check(o, "se3 ATE (m)", m["ate_se3_m"], ev.get("ate_m", {}).get("rmse"))
            if summary.get("unit") != "m":
                o.notes.append(f"{task.label}: the run is not metric (unit "
                               f"{summary.get('unit')!r})")
            rt, rv, label = _speed_reference(d, s.data, est, gt)
            samples = read_speed_csv(out / "speed.csv")
            m.update(speed_metrics(samples, rt, rv))
            m["speed_reference"] = label
            m["speed_vs_ground_truth_in_summary"] = summary.get("speed", {}).get(
                "vs_ground_truth")
    elif d.kind == "gopro":
        gps = summary.get("gps", {})
        if "rms_m" not in gps:
            raise RuntimeError(f"no GPS check in summary.json: {gps.get('skipped', gps)}")
        m["gps"] = gps
        m["rotation_check"] = summary.get("rotation_check")
        rms = (m["rotation_check"] or {}).get("heading_error_rms_deg")
        m["imu_heading_rms_deg"] = math.nan if rms is None else float(rms)
        m["gps_rms_m"] = _gps_rms(s.data / d.path, est)
        _cross_check(o, "GPS RMS (m)", m["gps_rms_m"], gps.get("rms_m"), tol=1e-3)
        for key in ("speed_corr", "speed_lag_s", "speed_corr_at_lag"):
            value = gps.get(key)
            m["gps_" + key] = math.nan if value is None else float(value)
    elif d.kind == "dashcam":
        samples = read_speed_csv(out / "speed.csv")
        m["median_speed_mps"] = float(np.median([x.smoothed for x in samples]))
        m["camera_height_m"] = DASHCAM_HEIGHT_M
        m["lane_dash_mps"] = _lane_dash_speed(str(s.data / d.path))
        m["lane_dash_err_pct"] = 100.0 * (m["median_speed_mps"] / m["lane_dash_mps"] - 1.0)


@functools.cache
def _lane_dash_speed(video: str) -> float:
    """m/s at which the clip's lane dashes pass under the US federal 12.19 m period."""
    from dashvo.evaluation.lane_dashes import dash_frequency
    from dashvo.input.sources import open_source

    src = open_source(video)
    return dash_frequency((f.image for f in src), src.fps).speed()


def _cross_check(o: Outcome, what: str, mine: float, own: float | None,
                 tol: float = 1e-4) -> None:
    """Note when the bench's figure and the one in the run's summary.json disagree."""
    if own is None or not (math.isfinite(mine) and math.isfinite(own)):
        return
    if abs(mine - own) > tol * max(1.0, abs(own)):
        o.notes.append(f"{o.task.label}: {what} {mine:.4f} here, {own:.4f} in summary.json")


def _peer_metrics(task: Task, tum: Path, s: Settings, o: Outcome) -> None:
    d = task.drive
    est = read_trajectory(tum, "tum")
    if d.kind == "kitti":
        o.metrics.update(unit_free_metrics(_ground_truth(d, s.data, len(est)), est))
    elif d.kind == "gopro":
        o.metrics["gps_rms_m"] = _gps_rms(s.data / d.path, est)


def execute(task: Task, s: Settings) -> Outcome:
    """Run one task and compute its figures; every failure is caught into the Outcome."""
    o = Outcome(task)
    d = task.drive
    folder = s.work / task.label.replace(" ", "_")
    folder.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    try:
        inp = s.data / d.path
        if task.method == "dashvo":
            out = folder / "out"
            cmd = [sys.executable, "-m", "dashvo.cli.main", "run", str(inp), "--out", str(out),
                   "--quiet", *VARIANTS[d.kind][task.variant], *d.args,
                   *config_for_seed(task.seed, s, folder), *s.extra_args]
        else:
            out = folder / "peer.tum"
            cmd = [sys.executable, str(BENCH_DIR / "peer.py"), str(inp), "--out", str(out),
                   *PEER_ARGS[d.kind]]
        o.metrics["command"] = " ".join(shlex.quote(c) for c in cmd[1:])
        rc, err = _run(cmd, s.timeout, s.numerics)
        o.wall_s = time.perf_counter() - start
        if rc != 0:
            o.error = err
            return o
        if task.method == "dashvo":
            _dashvo_metrics(task, out, s, o)
        else:
            _peer_metrics(task, out, s, o)
        o.ok = True
    except Exception as exc:  # one bad run must not stop the bench
        o.error = f"{type(exc).__name__}: {exc}"
        o.wall_s = time.perf_counter() - start
    return o


def make_tasks(drives: Sequence[Drive], seeds: Sequence[int | None], peer: bool) -> list[Task]:
    """All runs, the longest drive first (better packing with --jobs > 1)."""
    order = sorted(drives, key=lambda d: d.name != "seq00_200")
    tasks = []
    for d in order:
        for seed in seeds:
            tasks += [Task(d, "dashvo", v, seed) for v in VARIANTS[d.kind]]
        if peer and d.kind in PEER_ARGS and not d.args:  # the peer has no --imu
            tasks.append(Task(d, "peer", "peer"))
    return tasks


# ------------------------------------------------------------------ the table
def _cell(col: Column, value: object) -> str:
    if value is None:
        return "—"
    if isinstance(value, str):
        return value
    v = float(value)  # type: ignore[arg-type]
    return "n/a" if not math.isfinite(v) else col.fmt.format(v)


def build_rows(drives: Sequence[Drive], seeds: Sequence[int | None],
               outcomes: Sequence[Outcome]) -> list[dict]:
    """Rows of the table: per drive, dashvo per seed (+ the range over seeds), then the peer.
    A row maps column keys to a number, NaN (n/a), "FAIL" or None (does not apply)."""
    by_key = {(o.task.drive.name, o.task.method, o.task.variant, o.task.seed): o
              for o in outcomes}
    rows: list[dict] = []
    for d in drives:
        seed_rows = []
        for seed in seeds:
            row = _row(d, "dashvo", seed, [by_key.get((d.name, "dashvo", v, seed))
                                          for v in VARIANTS[d.kind]])
            seed_rows.append(row)
        rows += seed_rows
        if len(seeds) > 1:
            rng: dict = {"drive": d.name, "method": "dashvo", "seed": "range"}
            for c in COLUMNS:
                vals = [r.get(c.key) for r in seed_rows]
                nums = [float(v) for v in vals if isinstance(v, (int, float))]
                fin = [v for v in nums if math.isfinite(v)]
                if c.key == "wall_s":
                    rng[c.key] = None
                elif any(v == "FAIL" for v in vals) and not fin:
                    rng[c.key] = "FAIL"
                elif fin:
                    rng[c.key] = (min(fin), max(fin))
                elif nums:
                    rng[c.key] = math.nan
                else:
                    rng[c.key] = None
            rows.append(rng)
        peer = by_key.get((d.name, "peer", "peer", None))
        if peer is not None:
            rows.append(_row(d, "peer", None, [peer]))
    return rows


def _row(d: Drive, method: str, seed: int | None, outs: list[Outcome | None]) -> dict:
    row: dict = {"drive": d.name, "method": method,
                 "seed": "" if seed is None else str(seed)}
    wall = 0.0
    for o in outs:
        if o is None:
            continue
        wall += o.wall_s
        for key in VARIANT_COLUMNS.get((d.kind, o.task.variant), ()):
            row[key] = o.metrics.get(key, math.nan) if o.ok else "FAIL"
    row["wall_s"] = wall
    return row


def format_table(rows: Sequence[dict]) -> str:
    """Fixed-width text table of `build_rows` rows; (lo, hi) pairs print as lo..hi (one
    number when both print alike)."""
    heads = ["drive", "method", "seed"] + [c.header for c in COLUMNS]
    body = []
    for r in rows:
        cells = [r["drive"], r["method"], r["seed"]]
        for c in COLUMNS:
            v = r.get(c.key)
            if isinstance(v, tuple):
                lo, hi = _cell(c, v[0]), _cell(c, v[1])
                cells.append(lo if lo == hi else f"{lo}..{hi}")
            else:
                cells.append(_cell(c, v))
        body.append(cells)
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h)
              for i, h in enumerate(heads)]

    def line(cells: list[str]) -> str:
        left = [cells[i].ljust(widths[i]) for i in range(3)]
        right = [cells[i].rjust(widths[i]) for i in range(3, len(cells))]
        return "  ".join(left + right).rstrip()

    out = [line(heads), "  ".join("-" * w for w in widths)]
    prev = None
    for r, b in zip(rows, body):
        if prev is not None and r["drive"] != prev:
            out.append("")
        out.append(line(b))
        prev = r["drive"]
    return "\n".join(out)


def dashvo_revision() -> str:
    """`dashvo <version>, commit <short hash>[+dirty]` of the dashvo this script imports."""
    root = DASHVO_SRC.parent
    rev = "commit unknown"
    try:
        h = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                           capture_output=True, text=True, timeout=10)
        if h.returncode == 0:
            dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                                    "--untracked-files=no"], capture_output=True, text=True,
                                   timeout=10).stdout.strip()
            rev = f"commit {h.stdout.strip()}{'+dirty' if dirty else ''}"
    except (OSError, subprocess.SubprocessError):
        pass
    return f"dashvo {dashvo.__version__}, {rev} ({DASHVO_SRC})"


def numerics_line(numerics: dict[str, str]) -> str:
    """NumPy's and OpenCV's code paths in a run with the environment `numerics` added
    (asked of a child like the runs: `python -m dashvo.numerics`): the same code and seed
    read other figures where they differ."""
    from dashvo.numerics import NumericPaths

    try:
        out = subprocess.run([sys.executable, "-m", "dashvo.numerics"], capture_output=True,
                             text=True, timeout=60, env=_child_env(numerics), check=True)
        paths = NumericPaths(**json.loads(out.stdout))
    except (OSError, subprocess.SubprocessError, ValueError, TypeError):
        return "unknown"
    env = "".join(f"; {k}={v}" for k, v in numerics.items())
    return (f"{paths.describe()}{env}; docs/accuracy.md, how far the figures move with the "
            "machine")


def _children_cpu_s() -> float:
    """User + system CPU seconds of the finished child processes (the runs)."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return float(r.ru_utime + r.ru_stime)


def _jsonable(o: object) -> object:
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.generic):
        return _jsonable(o.item())
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    names = [d.name for d in DRIVES]
    ap.add_argument("--drives", nargs="+", choices=names, default=names, metavar="DRIVE",
                    help=f"drives to run (default all: {' '.join(names)})")
    ap.add_argument("--seeds", nargs="+", type=int, metavar="N",
                    help="speed.seed and motion.seed values, one dashvo run each (default: the "
                         "config's own)")
    ap.add_argument("--dashvo-arg", action="append", default=[], metavar="ARG",
                    help="extra `dashvo run` arguments for every dashvo run, e.g. "
                         "--dashvo-arg=--config=x.toml (repeatable; split like a shell line)")
    ap.add_argument("--no-peer", action="store_true", help="leave the classic peer out")
    ap.add_argument("--json", metavar="FILE", help="save every figure and run here")
    ap.add_argument("--jobs", type=int, default=1,
                    help="runs at a time (default 1; each dashvo run uses up to 2 threads)")
    ap.add_argument("--work", metavar="DIR",
                    help="keep the run folders in DIR (default: a temporary folder, deleted)")
    ap.add_argument("--every", type=int, default=1, metavar="K",
                    help="KITTI drives only: every K-th frame (K times the motion a frame)")
    ap.add_argument("--shown-at", type=float, metavar="FPS",
                    help="KITTI drives only: converted to FPS frames/s by showing frames "
                         "again (a frame-rate converter's repeats)")
    ap.add_argument("--numerics", choices=("native", "avx2"), default="native",
                    help="the runs' NumPy and OpenCV code: this CPU's own (default) or their "
                         "AVX2 code where the CPU has AVX-512 (the README's table)")
    ap.add_argument("--timeout", type=float, default=RUN_TIMEOUT_S,
                    help=f"seconds per run (default {RUN_TIMEOUT_S:g})")
    args = ap.parse_args(argv)
    data_env = os.environ.get("DASHVO_DATA")
    if not data_env or not Path(data_env).is_dir():
        print("set DASHVO_DATA to the shared data folder", file=sys.stderr)
        return 2
    data = Path(data_env).resolve()
    numerics = AVX2_NUMERICS if args.numerics == "avx2" else {}
    extra, user_config, preset = split_extra_args(args.dashvo_arg)
    drives = [d for d in DRIVES if d.name in args.drives]
    if args.every < 1 or (args.every > 1 and any(d.kind != "kitti" for d in drives)):
        print("--every takes a whole number >= 1 and the KITTI drives only (--drives "
              "snippet_a seq00_200 raw_0005)", file=sys.stderr)
        return 2
    if args.shown_at is not None and (args.every > 1 or not args.shown_at > 0
                                      or any(d.kind != "kitti" for d in drives)):
        print("--shown-at takes frames/s > 0 and the KITTI drives only (--drives snippet_a "
              "seq00_200 raw_0005), without --every", file=sys.stderr)
        return 2
    seeds: list[int | None] = list(args.seeds) if args.seeds else [None]
    if args.seeds and user_config:  # fail now, not in every run
        from dashvo.config import load_config

        load_config(user_config, preset)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="dashvo-accuracy-") as tmp:
        work = Path(args.work).resolve() if args.work else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        run_data, drives = prepare_drives(data, work, drives, args.every, args.shown_at)
        s = Settings(run_data, work, extra, user_config, preset, args.timeout, numerics)
        tasks = make_tasks(drives, seeds, not args.no_peer)
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            outcomes = list(pool.map(lambda t: execute(t, s), tasks))
    wall = time.perf_counter() - start
    rows = build_rows(drives, seeds, outcomes)

    seed_text = ("config default (speed.seed, motion.seed as configured)" if seeds == [None]
                 else " ".join(str(x) for x in seeds))
    print(f"dashvo accuracy bench: {dashvo_revision()}")
    print(f"numerics of the runs: {numerics_line(numerics)}")
    every = f" (every {args.every}-th frame)" if args.every > 1 else ""
    if args.shown_at is not None:
        every = f" (shown at {args.shown_at:g} frames/s, frames repeated)"
    print(f"data {data}{every}; seeds: {seed_text}; extra dashvo args: "
          f"{' '.join(args.dashvo_arg) or 'none'}; jobs {args.jobs}")
    print("peer: bench/peer.py, mono-vo's method (FAST 20 + NMS, LK 21x21 maxLevel 3, "
          "re-detect below 1000, E RANSAC 0.999/1 px + recoverPose per frame), unit steps, "
          "no ground-truth scale")
    print(f"KITTI metric runs at --camera-height {KITTI_HEIGHT_M}; speed reference: poses.txt "
          "via reference_speed_from_poses (snippet_a, seq00_200), OXTS speed.csv (raw_0005), "
          "compared by dashvo.speed.reference.compare_speed")
    print("columns:")
    for c in COLUMNS:
        print(f"  {c.header:7s} {c.meaning}")
    print("cells: — does not apply, n/a not defined, FAIL run failed; range: min..max over "
          "seeds")
    print()
    print(format_table(rows))
    print()
    failed = [o for o in outcomes if not o.ok]
    for o in failed:
        print(f"FAILED {o.task.label}: {o.error}")
    notes = [n for o in outcomes for n in o.notes]
    for n in notes:
        print(f"note: {n}")
    cpu = _children_cpu_s()
    print(f"wall time {wall:.1f} s for {len(outcomes)} runs ({len(failed)} failed); CPU time "
          f"of the runs {cpu:.0f} s (user + system: less affected by other load)")
    if args.json:
        doc = {
            "dashvo": dashvo_revision(),
            "data": str(data),
            "every": args.every,
            "shown_at": args.shown_at,
            "seeds": args.seeds,
            "extra_dashvo_args": args.dashvo_arg,
            "constants": {"kitti_height_m": KITTI_HEIGHT_M, "dashcam_height_m": DASHCAM_HEIGHT_M},
            "wall_seconds": wall,
            "cpu_seconds_of_runs": cpu,
            "columns": {c.key: {"header": c.header, "meaning": c.meaning} for c in COLUMNS},
            "rows": rows,
            "runs": [{"drive": o.task.drive.name, "method": o.task.method,
                      "variant": o.task.variant, "seed": o.task.seed, "ok": o.ok,
                      "error": o.error, "wall_s": o.wall_s, "metrics": o.metrics,
                      "notes": o.notes} for o in outcomes],
        }
        Path(args.json).write_text(json.dumps(_jsonable(doc), indent=1) + "\n",
                                   encoding="utf-8")
        print(f"figures saved to {args.json}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
