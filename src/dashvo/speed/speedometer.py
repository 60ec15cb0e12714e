"""The visual speedometry stage: Monte Carlo road points, KCF tracking, flat-ground speed.

Per frame: track the live road points (KCF, search window moved to the predicted row), drop
those that fail, leave the road region or grow too old, turn each survivor's row change over
up to `baseline` frames into a forward speed with the flat-ground model, combine them (median by
default, the paper's maximum as an option), smooth with a causal moving average, then sample
new random road points. Memory: the live points plus, per frame, its time and the rows its
speed came from (for `finish`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dashvo.camera.model import CameraModel
from dashvo.errors import ConfigError
from dashvo.input import Frame
from dashvo.speed.combine import (
    CausalMovingAverage,
    centred_moving_average,
    combine_speeds,
    fill_carried,
    fit_rate_and_shift,
)
from dashvo.speed.config import CombineMethod, HorizonSource, SpeedConfig, resolve_height
from dashvo.speed.ground import GroundModel, pitch_from_horizon
from dashvo.speed.horizon import FoeHorizon, HorizonEstimator
from dashvo.speed.region import (
    clip_mask,
    mask_coords,
    polygon_mask,
    sample_points,
    texture_score,
    trapezoid_corners,
)
from dashvo.speed.road_tracker import RoadTracker, fast_kcf_patch
from dashvo.speed.sample import SpeedSample


@dataclass
class _RoadPoint:
    tracker: RoadTracker
    born: int
    rows: deque = field(default_factory=deque)  # (time s, undistorted row px)
    speed: float = float("nan")  # last speed of this point, unit of height per second
    xy: deque = field(default_factory=deque)  # undistorted (x, y) px, same times as `rows`


class Speedometer:
    """Forward speed from the road ahead, one `update` per frame in order.

    `camera` is at the processing size of the frames. `camera_height` (m) makes the speed
    metric; without it (and without `cfg.camera_height` or `cfg.height_preset`) the speed is in
    camera heights per second ("unit-free"). `camera_pitch_deg` (positive = tilted down) sets
    the horizon when `cfg.horizon` is "auto" or "pitch"; with "auto" and no pitch the horizon
    starts at the principal point and moves to the focus of expansion of the road points once
    that settles (or to a pitch given later by `set_pitch`).
    """

    def __init__(self, camera: CameraModel, cfg: SpeedConfig, camera_height: float | None = None,
                 camera_pitch_deg: float | None = None):
        self.cfg = cfg.validate()
        self.camera = camera
        self._distorted = camera.has_distortion
        self.height, self.height_source = resolve_height(cfg, camera_height)
        pitch_deg, self.horizon_source = _resolve_pitch(cfg, camera, camera_pitch_deg)
        self._pitch_given = camera_pitch_deg is not None
        self.pitch_deg = pitch_deg
        self.ground = GroundModel(camera.fy, camera.cy, 1.0, math.radians(pitch_deg))
        self.unit_free = self.height is None
        self._horizon_est: HorizonEstimator | None = None
        if cfg.horizon == HorizonSource.ESTIMATE:
            span = cfg.horizon_search * camera.height
            vh = self.ground.horizon_row
            self._horizon_est = HorizonEstimator(vh - span, vh + span)
            self.horizon_source = f"estimated from road points (prior: {self.horizon_source})"
        self._foe: FoeHorizon | None = None
        self._foe_frame: int | None = None  # frame at which the FOE horizon was first used
        if cfg.horizon == HorizonSource.FOE or (cfg.horizon == HorizonSource.AUTO
                                                and camera_pitch_deg is None):
            span = cfg.horizon_search * camera.height
            vh = self.ground.horizon_row
            self._foe = FoeHorizon(vh - span, vh + span, cfg.foe_tolerance * camera.height)
            self._prior_source = self.horizon_source
        self._prior_horizon = self.ground.horizon_row
        self._estimate_every = 2 if self._foe is not None else 5  # frames between estimates
        self._scale = 1.0 if self.height is None else self.height
        self._rng = np.random.default_rng(cfg.seed)
        self._coords: np.ndarray | None = None
        self._mask: np.ndarray | None = None
        self.region_corners: np.ndarray | None = None
        self._points: list[_RoadPoint] = []
        self._smoother = CausalMovingAverage(cfg.smooth_seconds)
        self._last_speed = float("nan")  # last smoothed speed (height units / s)
        self._last_time: float | None = None
        self._frame = -1
        # for finish(), per frame: its time, frame interval, and the rows behind its speed,
        # (n, 4) float32 of v0, v1, dt, v_previous for n road points (no image is kept)
        self._times: list[float] = []
        self._meas: list[np.ndarray] = []
        self._dt: list[float] = []
        self._frame_meas: list[tuple[float, float, float, float]] = []

    # -- public -------------------------------------------------------------------------

    def update(self, frame: Frame) -> SpeedSample:
        """Track, measure and resample for `frame`; its causal speed sample."""
        image = frame.image
        if self._mask is None:
            self._setup_region(image.shape[1], image.shape[0])
        self._frame += 1
        dt_frame = None if self._last_time is None else frame.time - self._last_time
        speeds = self._track(image, frame.time, dt_frame)
        if self.cfg.combine == CombineMethod.FIT:
            raw = self._fit_speed(dt_frame)
            if not np.isfinite(raw):  # too few points to fit: their median
                raw = combine_speeds(speeds, CombineMethod.MEDIAN)
        else:
            raw = combine_speeds(speeds, self.cfg.combine, self.cfg.trim, self.cfg.quantile)
        if np.isfinite(raw) and not self.cfg.allow_reverse:
            raw = max(raw, 0.0)
        ok = bool(np.isfinite(raw))
        smoothed = self._smoother.push(frame.time, raw if ok else None)
        if not np.isfinite(smoothed):
            smoothed = self._last_speed
        if np.isfinite(smoothed):
            self._last_speed = smoothed
        self._sample(image, frame.time)
        est = self._horizon_est or self._foe
        if est is not None and self._frame % self._estimate_every == self._estimate_every - 1:
            vh = est.estimate()
            if vh is not None and self._foe is not None:
                if self._foe_frame is None:
                    self._foe_frame = self._frame
                self.horizon_source = (f"focus of expansion of the road points (used from frame "
                                       f"{self._foe_frame}; before: {self._prior_source})")
            if vh is not None:
                self._move_horizon(math.degrees(pitch_from_horizon(vh, self.camera.fy,
                                                                   self.camera.cy)))
        self._last_time = frame.time
        raw_out = raw if ok else (smoothed if np.isfinite(smoothed) else 0.0)
        sm_out = smoothed if np.isfinite(smoothed) else 0.0
        sample = SpeedSample(frame.time, raw_out * self._scale, sm_out * self._scale,
                             int(np.isfinite(speeds).sum()), "ok" if ok else "carried")
        self._times.append(sample.time)
        self._meas.append(np.array(self._frame_meas, dtype=np.float32).reshape(-1, 4))
        self._dt.append(float("nan") if dt_frame is None else dt_frame)
        return sample

    def finish(self) -> list[SpeedSample]:
        """All frames again, for speed.csv: every frame's speed recomputed from the rows it
        was measured from with the final horizon (the horizon may have moved while running:
        `set_pitch`, "foe", "estimate"), and smoothed with a centred moving average (same
        window, no latency); frames before the first measurement get the first speed. The
        pipeline integrates with the causal speeds from update() instead."""
        if not self._times:
            return []
        t = np.array(self._times)
        raw = np.array([self._recompute(m, dt) for m, dt in zip(self._meas, self._dt,
                                                                 strict=True)])
        n = [int(np.isfinite(self._point_speeds(m)).sum()) for m in self._meas]
        valid = np.isfinite(raw)
        centred = centred_moving_average(t, raw, valid, self.cfg.smooth_seconds)
        # Frames before the first measurement take the median of the first few: a single
        # early outlier would otherwise set the speed of the whole start.
        first = raw[valid][:5]
        lead = float(np.median(first)) if len(first) else None
        centred = fill_carried(centred, lead) * self._scale
        raw_filled = fill_carried(np.where(valid, raw, np.nan)) * self._scale
        return [
            SpeedSample(float(t[i]), float(raw_filled[i]), float(centred[i]), n[i],
                        "ok" if valid[i] else "carried")
            for i in range(len(t))
        ]

    def _point_speeds(self, m: np.ndarray) -> np.ndarray:
        """Speeds (height units/s) of one frame's measurements `m` (n, 4) with the current
        horizon; NaN where out of bounds."""
        if len(m) == 0:
            return np.zeros(0)
        s = self.ground.speed(m[:, 0].astype(np.float64), m[:, 1].astype(np.float64),
                              m[:, 2].astype(np.float64))
        return np.where(np.abs(s) <= self.cfg.max_speed, s, np.nan)

    def _recompute(self, m: np.ndarray, dt: float) -> float:
        cfg = self.cfg
        raw = float("nan")
        if cfg.combine == CombineMethod.FIT and len(m) and np.isfinite(dt) and dt > 0:
            k, _ = fit_rate_and_shift(m[:, 3].astype(np.float64), m[:, 1].astype(np.float64),
                                      self.ground.horizon_row)
            if np.isfinite(k) and abs(k * self.ground.f / dt) <= cfg.max_speed:
                raw = k * self.ground.f / dt
        if not np.isfinite(raw):
            method = CombineMethod.MEDIAN if cfg.combine == CombineMethod.FIT else cfg.combine
            raw = combine_speeds(self._point_speeds(m), method, cfg.trim, cfg.quantile)
        if np.isfinite(raw) and not cfg.allow_reverse:
            raw = max(raw, 0.0)
        return raw

    def set_pitch(self, pitch_deg: float, source: str = "essential matrix") -> bool:
        """Move the horizon to a camera pitch (deg, positive = tilted down) found while running,
        e.g. from the direction of travel of the essential matrices: the pitch is
        `degrees(atan2(-t_y, t_z))` of the camera-frame translation direction. Applies only
        with `horizon = "auto"` and no pitch given at construction; returns whether it did.
        The road region is moved only if the new horizon reaches into it."""
        if self.cfg.horizon != HorizonSource.AUTO or self._pitch_given:
            return False
        self._foe = None  # a pitch from the motion estimates wins over the road points' FOE
        if not -60.0 < pitch_deg < 60.0:
            raise ConfigError(f"camera pitch must be between -60 and 60 degrees, not {pitch_deg}")
        self._move_horizon(float(pitch_deg))
        # Speeds measured with the old horizon are not speeds under this one: predicted from,
        # they send every point's search astray, and with every point lost the speed is never
        # measured again (the final pass recomputes them all with this horizon).
        self._last_speed = float("nan")
        self._smoother = CausalMovingAverage(self.cfg.smooth_seconds)
        for p in self._points:
            p.speed = float("nan")
        self.horizon_source = f"camera pitch {pitch_deg:.2f} deg from {source}"
        return True

    def _move_horizon(self, pitch_deg: float) -> None:
        """Use a new camera pitch. The road region is set up again only when the new horizon
        reaches into it (a region moved up towards the horizon measured worse on KITTI)."""
        self.pitch_deg = pitch_deg
        self.ground = GroundModel(self.camera.fy, self.camera.cy, 1.0, math.radians(pitch_deg))
        if self._mask is not None and self.ground.horizon_row + 2 > self._row_lo:
            h, w = self._mask.shape
            self._setup_region(w, h)

    @property
    def metric(self) -> bool:
        """Speeds in m/s: a camera height was given."""
        return not self.unit_free

    def warnings(self) -> list[str]:
        """The KCF speedometry has nothing to warn about beyond its summary."""
        return []

    def describe(self) -> dict[str, Any]:
        """Settings that `speed_summary` reports: unit, height and horizon sources, region."""
        return {
            "unit": "m/s" if not self.unit_free else "camera heights/s (unit-free)",
            "unit_free": self.unit_free,
            "camera_height_m": self.height,
            "height_source": self.height_source,
            "horizon_source": self.horizon_source if self._foe is None or self._foe_frame
            is not None else f"{self.horizon_source} (focus of expansion did not settle)",
            "horizon_row_px": round(self.ground.horizon_row, 2),
            "prior_horizon_row_px": round(self._prior_horizon, 2),
            "camera_pitch_deg": self.pitch_deg,
            "combine": self.cfg.combine,
            "smooth_seconds": self.cfg.smooth_seconds,
            "region": self.cfg.region,
            "region_corners_px": None if self.region_corners is None
            else np.round(self.region_corners, 1).tolist(),
            "max_trackers": self.cfg.max_trackers,
        }

    # -- internals ----------------------------------------------------------------------

    def _setup_region(self, width: int, height: int) -> None:
        cfg = self.cfg
        self.camera.check_frame_size(width, height)
        # KCF's search window (2 patches; 2.5 with a margin) must stay inside the image: rows
        # replicated past the border are constant down a column, and a point there sticks.
        margin = int(np.ceil(1.25 * cfg.patch_max)) + 1
        if cfg.region == "mask":
            from dashvo.speed.io import read_mask

            mask = read_mask(cfg.mask_path, width, height)
        else:
            self.region_corners = trapezoid_corners(
                width, height, self.ground.horizon_row, self.camera.cx, cfg.region_top,
                cfg.region_bottom, cfg.region_top_width, cfg.region_bottom_width)
            mask = polygon_mask(width, height, self.region_corners)
        self._mask = clip_mask(mask, self.ground.horizon_row, margin)
        self._coords = mask_coords(self._mask)
        if len(self._coords) == 0:
            raise ConfigError("speed road region holds no pixel below the horizon")
        rows = self._coords[:, 1]
        self._row_lo, self._row_hi = float(rows.min()), float(rows.max())

    def _inside(self, xy: np.ndarray) -> bool:
        x, y = int(round(xy[0])), int(round(xy[1]))
        mask = self._mask
        assert mask is not None  # the region is set up before any road point
        h, w = mask.shape
        return 0 <= x < w and 0 <= y < h and bool(mask[y, x])

    def _undistort(self, xy: np.ndarray) -> tuple[float, float]:
        if self._distorted:
            u = self.camera.undistort_points(xy.reshape(1, 2))[0]
            return float(u[0]), float(u[1])
        return float(xy[0]), float(xy[1])

    def _predict(self, p: _RoadPoint, dt: float | None) -> np.ndarray:
        """Where the point should be in this frame: its row moved by the ground distance the
        point's own last speed (else the current smoothed speed) covers in `dt`."""
        xy = p.tracker.position
        if not self.cfg.predict or dt is None or dt <= 0:
            return xy
        s = p.speed if np.isfinite(p.speed) else self._last_speed
        if not np.isfinite(s) or s <= 0:
            return xy
        x, y = self._undistort(xy)  # the ground model is a pinhole's: ideal pixels
        z = self.ground.distance(y)
        if not math.isfinite(z):
            return xy
        z_next = max(z - s * dt, 0.3 * z)
        v_next = self.ground.row(z_next)
        vh = self.ground.horizon_row
        x_next = self.camera.cx + (x - self.camera.cx) * (v_next - vh) / max(y - vh, 1.0)
        ideal = np.array([x_next, v_next])
        if self._distorted:
            return self.camera.distort_points(ideal.reshape(1, 2))[0]
        return ideal

    def _track(self, image: np.ndarray, time: float, dt: float | None) -> np.ndarray:
        cfg = self.cfg
        speeds: list[float] = []
        alive: list[_RoadPoint] = []
        self._frame_meas = []
        for p in self._points:
            if self._frame - p.born >= cfg.max_age:
                continue
            guess = self._predict(p, dt)
            if not self._inside(guess):
                continue  # expected to leave the region (or its search window the image)
            before = p.tracker.position.copy()
            if not p.tracker.update(image, guess):
                continue
            xy = p.tracker.position
            if not self._inside(xy):
                continue
            if not cfg.allow_reverse and xy[1] < before[1] - cfg.max_rise:
                continue  # a road point ahead moves down the image when driving forward
            u = self._undistort(xy)
            p.rows.append((time, u[1]))
            p.xy.append(u)
            while len(p.rows) > cfg.baseline + 1:
                p.rows.popleft()
                p.xy.popleft()
            t0, v0 = p.rows[0]
            t1, v1 = p.rows[-1]
            if t1 > t0:
                self._frame_meas.append((v0, v1, t1 - t0, p.rows[-2][1]))
            s = float(self.ground.speed(v0, v1, t1 - t0)) if t1 > t0 else math.nan
            if math.isfinite(s) and abs(s) <= cfg.max_speed:
                p.speed = s
                speeds.append(s)
            if self._foe is not None and len(p.xy) >= 2:
                self._foe.add(*p.xy[0], *p.xy[-1])
            if self._horizon_est is not None and t1 > t0:
                # speed changes little within half a second: one group per 0.5 s
                self._horizon_est.add(int(time // 0.5), v0, v1, t1 - t0)
            alive.append(p)
        self._points = alive
        return np.array(speeds, dtype=np.float64)

    def _fit_speed(self, dt: float | None) -> float:
        """Speed from the frame's one-step row changes with a common row shift fitted out
        (the camera pitching between frames moves every row alike)."""
        if dt is None or dt <= 0:
            return float("nan")
        pairs = [(p.rows[-2][1], p.rows[-1][1]) for p in self._points
                 if len(p.rows) >= 2 and p.born < self._frame]
        if not pairs:
            return float("nan")
        a = np.array(pairs)
        k, _ = fit_rate_and_shift(a[:, 0], a[:, 1], self.ground.horizon_row)
        if not np.isfinite(k):
            return float("nan")
        # k = s dt / (f h) for pitch 0 (h = 1 here); pitch changes the model little near it
        s = k * self.ground.f / dt
        return s if abs(s) <= self.cfg.max_speed else float("nan")

    def _patch_size(self, y: float) -> int:
        cfg = self.cfg
        span = max(self._row_hi - self._row_lo, 1.0)
        a = min(max((y - self._row_lo) / span, 0.0), 1.0)
        patch = int(round(cfg.patch_min + a * (cfg.patch_max - cfg.patch_min)))
        return fast_kcf_patch(patch, cfg.patch_min, cfg.patch_max)

    def _sample(self, image: np.ndarray, time: float) -> None:
        cfg = self.cfg
        room = min(cfg.samples_per_frame, cfg.max_trackers - len(self._points))
        if room <= 0:
            return
        assert self._coords is not None  # the region is set up before any road point
        candidates = sample_points(self._coords, cfg.candidates * room, self._rng)
        added = 0
        for x, y in candidates:
            if added >= room:
                break
            patch = self._patch_size(y)
            if texture_score(image, x, y, patch // 2) < cfg.min_texture:
                continue
            tracker = RoadTracker(image, x, y, patch, cfg.kcf_threshold, cfg.refine_radius,
                                  cfg.min_ncc)
            point = _RoadPoint(tracker, self._frame)
            u = self._undistort(tracker.position)
            point.rows.append((time, u[1]))
            point.xy.append(u)
            self._points.append(point)
            added += 1


def _resolve_pitch(cfg: SpeedConfig, camera: CameraModel,
                   camera_pitch_deg: float | None) -> tuple[float, str]:
    if cfg.horizon == HorizonSource.ROW:
        row = cfg.horizon_row * (camera.height - 1)
        pitch = math.degrees(pitch_from_horizon(row, camera.fy, camera.cy))
        return pitch, f"configured row {cfg.horizon_row:g} of the image height"
    if cfg.horizon == HorizonSource.PRINCIPAL:
        return 0.0, "principal point"
    given = camera_pitch_deg if camera_pitch_deg is not None else None
    if cfg.horizon == HorizonSource.PITCH:
        pitch = given if given is not None else cfg.camera_pitch_deg
        return float(pitch), f"camera pitch {pitch:g} deg"
    if given is not None:
        return float(given), f"camera pitch {given:g} deg"
    return 0.0, "principal point"


def make_speedometer(camera: CameraModel, cfg: SpeedConfig, camera_height: float | None = None,
                     camera_pitch_deg: float | None = None) -> Speedometer:
    """The speedometry stage for frames of `camera`'s size (same arguments as Speedometer)."""
    return Speedometer(camera, cfg, camera_height, camera_pitch_deg)
