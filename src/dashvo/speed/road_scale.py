"""The road-plane scale stage: a metric length for every motion window, a speed over time.

Driven by the pipeline (`VisualOdometry`), in this order:
- `track(frame)` every frame, on the speed thread while the VO tracks the same frame: the
  extra road points follow the road (Lucas-Kanade);
- `close_window()` at a window's last frame: the road correspondences of the window;
- `prior(R_wc)` before the window's motion is estimated: the road normal in its first camera;
- `measure(...)` with the window's motion, on the motion worker: the window's length from the
  road points in the corridor ahead (`plane.robust_length`), and what the points say about
  the road normal;
- `accept(...)`, in window order: the normal filter and the speed filter take the window, the
  road region moves with the normal, bends as the path does and loses what was seen to stand
  still (`still_mask`); returns the speed the window moved at (causal);
- `finish(frame_times)`: the smoothed speed of every frame, for the files and the final
  trajectory.

Without a camera height every length is in camera heights ("unit-free").
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import cv2
import numpy as np

from dashvo.camera.model import CameraModel
from dashvo.errors import ConfigError
from dashvo.input.frames import Frame
from dashvo.speed.config import SpeedConfig, resolve_height
from dashvo.speed.fusion import FusedSpeed, SmoothedSpeeds, SpeedFilter
from dashvo.speed.normal_filter import GroundNormalFilter
from dashvo.speed.plane import (
    LowerSurface,
    PlaneLength,
    PlaneTranslation,
    PointMotions,
    corridor_mask,
    corridor_polygon,
    ground_normal,
    moved_road_points,
    no_length,
    normal_angles,
    normal_information,
    normal_perpendicular_to,
    parallax_px,
    path_offset,
    plane_points,
    point_motions,
    robust_length,
    robust_translation,
    tangent_basis,
    tilted_pitch,
    travel_on_road,
)
from dashvo.speed.region import LensMask, grid_index, polygon_mask
from dashvo.speed.road_flow import RoadFlow, structure_tensors, texture_along
from dashvo.speed.sample import SpeedSample
from dashvo.speed.still_mask import (
    STILL_DRIFT_PX,
    STILL_HELD_S,
    STILL_NEAR_H,
    STILL_PREDICTED_PX,
    StillMask,
)
from dashvo.speed.window import RoadCorrespondences, WindowFlag, WindowPrior, WindowScale
from dashvo.trajectory.poses import rot_to_rotvec, rotvec_to_rot

# camera heights the corridor's far end may move with the path's bend before the region of
# new road points is drawn again (about a pixel there)
_REGION_BEND_H = 0.05


class RoadPlaneScale:
    """Metric (or unit-free) scale of the VO from the road plane. `camera` is at the frames'
    processing size; `camera_height` (m) makes the lengths metric; `camera_pitch_deg` (down
    positive) is the first guess of the road normal (else the first direction of travel)."""

    def __init__(self, camera: CameraModel, cfg: SpeedConfig,
                 camera_height: float | None = None, camera_pitch_deg: float | None = None):
        self.cfg = cfg.validate()
        self.pcfg = cfg.plane
        self.camera = camera
        self.height, self.height_source = resolve_height(cfg, camera_height)
        self.unit_free = self.height is None
        self.h = 1.0 if self.height is None else float(self.height)
        self.K = camera.K
        self.Kinv = np.linalg.inv(camera.K)
        self.f = 0.5 * (camera.fx + camera.fy)
        if camera_pitch_deg is not None and not -60.0 < camera_pitch_deg < 60.0:
            raise ConfigError(f"camera pitch must be between -60 and 60 degrees, "
                              f"not {camera_pitch_deg}")
        self.normal: GroundNormalFilter | None = None
        if camera_pitch_deg is not None:
            self.normal = self._normal_filter(ground_normal(math.radians(camera_pitch_deg)))
        p = self.pcfg
        self.flow = RoadFlow(camera.width, camera.height, p.max_points, p.min_distance,
                             p.quality, p.lk_window, p.lk_levels, p.fb_threshold,
                             warp=p.lk_warp, partial=p.partial_tracks,
                             retry=p.lk_retry == "on", lens=camera) \
            if p.road_flow else None
        self._lower = LowerSurface() if p.lower_surface else None
        fz = cfg.fusion
        self.speed_filter = SpeedFilter(fz.accel_noise * self.h, fz.gate, fz.reset_after,
                                        cfg.allow_reverse)
        self.windows: list[WindowScale] = []
        self.still = StillMask(camera.width, camera.height, p.still_cell, p.still_mask)
        self._manual_mask: np.ndarray | None = None
        if cfg.mask_path:
            from dashvo.speed.io import read_mask

            self._manual_mask = read_mask(cfg.mask_path, camera.width, camera.height)
        # the still cells (grown by half a cell) at image size, None while there are none:
        # what moves with the camera, for the VO's features too (FeatureTracker.exclude)
        self.still_overlay: np.ndarray | None = None
        self._region_normal: np.ndarray | None = None
        self._region_bend = 0.0
        # where the corridor (drawn with K) lies on a distorted image; None without distortion
        self._lens_mask = LensMask(camera) if camera.has_distortion else None
        self._last_time: float | None = None
        self._moving_since = -math.inf  # the end of the last window the camera stood still
        self._fitted: list[bool] = []  # whether each recent moving window had a length
        self._frame_dt = math.nan
        self.smoothed: SmoothedSpeeds | None = None
        # recent directions of travel (window time, world frame direction)
        self._travel: list[tuple[float, np.ndarray]] = []
        # recent turns: (window time, yaw about the road normal rad, length in units of h)
        self._turns: list[tuple[float, float, float]] = []
        self._update_region(ground_normal(math.radians(camera_pitch_deg or 0.0)))

    # -- per frame ------------------------------------------------------------------------

    def track(self, frame: Frame) -> None:
        """Follow the extra road points into `frame` (speed thread)."""
        if self._last_time is not None:
            self._frame_dt = frame.time - self._last_time
        self._last_time = frame.time
        if self.flow is not None:
            self.flow.track(frame.image, frame.time)

    def close_window(self, image: np.ndarray, vo_end: np.ndarray) -> RoadCorrespondences:
        """The extra road points of the window ending with `image` (the last tracked frame),
        and the texture at the VO's features `vo_end` (N, 2) px (distorted) there."""
        vo_tensor = structure_tensors(image, np.asarray(vo_end, dtype=np.float64)) \
            if self.pcfg.vo_features else np.zeros((len(vo_end), 3), np.float32)
        if self.flow is None:
            empty = np.zeros((0, 2), np.float32)
            return RoadCorrespondences(empty, empty, np.zeros((0, 3), np.float32), vo_tensor,
                                       np.ones(0))
        tracks = self.flow.close_window()
        return RoadCorrespondences(tracks.start, tracks.end, tracks.tensor, vo_tensor,
                                   tracks.fraction, tracks.origin, tracks.taken,
                                   tracks.retaken)

    # -- per window -----------------------------------------------------------------------

    def prior(self, R_wc: np.ndarray) -> WindowPrior:
        """The road as known now, seen from the camera `R_wc` that starts the next window."""
        n = None if self.normal is None else self.normal.in_camera(R_wc)
        if n is not None and self.pcfg.normal == "travel" and self._travel:
            d = np.sum([d for _, d in self._travel], axis=0)
            n = normal_perpendicular_to(n, R_wc.T @ d)
        return WindowPrior(n, np.array(R_wc, dtype=np.float64), self._curvature())

    def measure(self, R_rel: np.ndarray, direction: np.ndarray, moved: bool, still: bool,
                road: RoadCorrespondences, vo_start: np.ndarray, vo_end: np.ndarray,
                prior: WindowPrior, t0: float, t1: float) -> WindowScale:
        """One window's length from its road points. `R_rel` (3, 3) and unit `direction` (3,)
        are the window's motion as the VO estimated it (second camera in the first camera's
        frame, and the first camera's direction of travel); `moved` whether it estimated one,
        `still` whether it saw the camera stand still. `vo_start`, `vo_end` (N, 2): the VO's
        correspondences (undistorted px). Pure: runs on the motion worker."""
        p = self.pcfg
        if still:
            return WindowScale(t0, t1, 0.0, math.inf, 0, 0, WindowFlag.STILL)
        direction = np.asarray(direction, dtype=np.float64)
        known = bool(np.any(direction))
        by_direction = p.length in ("direction", "auto")
        if not moved or (p.length == "direction" and not known):
            return WindowScale(t0, t1, math.nan, math.inf, 0, 0, WindowFlag.NO_MOTION)
        # without a direction of travel (a sideways answer) the camera is taken to move ahead
        c = direction / np.linalg.norm(direction) if known else np.array([0.0, 0.0, 1.0])
        n_prior = prior.normal if prior.normal is not None else \
            ground_normal(math.atan2(-c[1], c[2]))
        n = normal_perpendicular_to(n_prior, c) if by_direction and p.normal == "motion" \
            else n_prior
        R = R_rel.T  # X2 = R X1 + T (camera 1 -> camera 2)
        t = -R @ c
        x1, x2, xy, frac, held = self._road_points(road, vo_start, vo_end, n, R, t,
                                                   prior.curvature, t1)
        pitch_deg, roll_deg = (math.degrees(a) for a in normal_angles(n))
        if len(x1) < p.min_inliers:
            return WindowScale(t0, t1, math.nan, math.inf, len(x1), 0, WindowFlag.NO_ROAD,
                               pitch_deg, roll_deg, direction=c,
                               held_xy=held[0], held_since=held[1])
        moved_px = np.linalg.norm((x2[:, :2] - x1[:, :2]) * self.f, axis=1)
        moving = moved_px >= p.min_motion_px
        x1m, x2m = x1[moving], x2[moving]
        # each point's share of the window's motion, made once for the window's fits
        all_motions = None if frac is None else point_motions(R, frac)
        fm = None if all_motions is None else all_motions.subset(moving)
        thr = p.threshold_px + p.threshold_share * moved_px[moving]
        # lengths are chosen by the points that show the translation clearly: far road moves
        # by the rotation alone and fits a length of zero as well as the true one, and so
        # does a still overlay (a hood, a timestamp) while the camera goes straight; the
        # others join the chosen length's fit
        hyp = parallax_px(x1m, x2m, R, self.f, fm) >= p.hypothesis_motion_px
        hyp_or_all = hyp if int(hyp.sum()) >= p.min_inliers else None
        est: PlaneLength | PlaneTranslation
        est = robust_length(x1m, x2m, R, t, n, self.h, self.f, thr,
                            min_inliers=p.min_inliers, allow_reverse=self.cfg.allow_reverse,
                            motions=fm, hypotheses=hyp_or_all, lower=self._lower) \
            if known else no_length(len(x1m))
        length, sigma0, T, free = est.length, est.sigma, est.length * t, t
        if not by_direction or p.length == "auto":
            tr = robust_translation(x1m, x2m, R, n_prior, self.h, self.f, thr,
                                    min_inliers=p.min_inliers, motions=fm)
            # the road's own translation replaces the essential matrix's direction where the
            # two disagree (a rotation-dominated window at low speed), if it is a motion
            # along the road: forward, and no further out of the road's plane than that
            # direction is (a walker's camera bobs) plus the disagreement allowed. Points on
            # something that moves over the road (a cyclist's shadow) can agree on a
            # translation backwards or into the road.
            tilt = math.degrees(math.asin(min(1.0, abs(float(c @ n_prior)))))
            plausible = tr.ok and travel_on_road(tr.T, R, n_prior,
                                                 tilt + p.max_direction_error_deg,
                                                 self.cfg.allow_reverse)
            off = _angle_deg(tr.T, t) if tr.ok and known else 180.0
            if plausible and (not by_direction or not est.ok
                              or off > p.max_direction_error_deg):
                est, n = tr, n_prior
                length, sigma0, T, free = tr.length, tr.sigma, tr.T, None
        if not est.ok:
            return WindowScale(t0, t1, math.nan, math.inf, len(x1), 0, WindowFlag.NO_FIT,
                               pitch_deg, roll_deg, direction=c,
                               held_xy=held[0], held_since=held[1])
        inl1, inl2 = x1m[est.mask], x2m[est.mask]
        basis = tangent_basis(n)
        delta, info, var = normal_information(inl1, inl2, R, T, n, self.h, self.f, basis,
                                              free=free,
                                              motions=None if fm is None else fm.subset(est.mask))
        n_obs = n + basis @ delta
        normal_obs = (n_obs / np.linalg.norm(n_obs), basis, info, var)
        if isinstance(est, PlaneLength) and p.road_tilt_deg > 0:
            est, n = self._tilted(est, n, basis, delta, info, var, x1m, x2m, R, t, thr,
                                  motions=fm, hypotheses=hyp_or_all)
            length, sigma0, T = est.length, est.sigma, est.length * t
            pitch_deg, roll_deg = (math.degrees(a) for a in normal_angles(n))
        sigma = math.hypot(sigma0, self.cfg.fusion.min_sigma * abs(length))
        still_xy = np.zeros((0, 2))
        moving_xy = np.zeros((0, 2))
        if xy is not None:
            # where the road moved by more than a few px, points that stayed put are on
            # something that moves with the camera
            k = len(xy)
            Q = moved_road_points(x1[:k], n, self.h, R, T,
                                  None if all_motions is None else all_motions.subset(slice(k)))
            with np.errstate(divide="ignore", invalid="ignore"):
                dest = Q[:, :2] / Q[:, 2:3]
                predicted = np.linalg.norm((x1[:k, :2] - dest) * self.f, axis=1)
                agree = (np.linalg.norm((x2[:k, :2] - dest) * self.f, axis=1)
                         < p.threshold_px + p.threshold_share * moved_px[:k])
            still_xy = xy[(predicted > STILL_PREDICTED_PX) & ~moving[:k]]
            moving_xy = xy[agree]
        return WindowScale(t0, t1, length, sigma, len(x1), est.inliers, WindowFlag.OK,
                           pitch_deg, roll_deg, est.rms_px, motion=(R, T, n),
                           normal_obs=normal_obs,
                           still_xy=still_xy, moving_xy=moving_xy, direction=c,
                           held_xy=held[0], held_since=held[1],
                           lower_surface=isinstance(est, PlaneLength) and est.lower)

    def accept(self, w: WindowScale, prior: WindowPrior) -> FusedSpeed:
        """Take a measured window, in window order: update the road normal, the speed and the
        road region. Returns the speed of the window (unit of the height per second)."""
        mid = 0.5 * (w.t0 + w.t1)
        if self.normal is None and w.direction is not None:
            pitch = math.atan2(-w.direction[1], w.direction[2])
            self.normal = self._normal_filter(prior.R_wc @ ground_normal(pitch))
        if self.normal is not None:
            self.normal.predict(mid)
            if w.normal_obs is not None:
                n_obs, basis, info, var = w.normal_obs
                self.normal.update(prior.R_wc, n_obs, basis, info, var)
        z, s = math.nan, math.nan
        if w.flag is WindowFlag.OK and w.duration > 0:
            z, s = w.measured_speed, w.sigma / w.duration
        elif w.flag is WindowFlag.STILL and w.duration > 0:
            # standing still is a measurement too: zero, as sure as a good length
            z, s = 0.0, self.cfg.fusion.still_sigma * self.h
        fused = self.speed_filter.update(mid, z, s)
        if fused.rejected:
            w.flag = WindowFlag.REJECTED
        w.speed, w.fused_sigma = fused.speed, fused.sigma
        self.windows.append(w.slim())
        if w.flag is WindowFlag.OK and w.motion is not None and w.length > 0:
            R_m, _, n_m = w.motion  # X2 = R_m X1 + T: the camera turned by R_m's inverse
            self._turns.append((mid, -float(rot_to_rotvec(R_m) @ n_m), float(w.length)))
        _expire(self._turns, mid - self.pcfg.travel_seconds)
        if w.flag is WindowFlag.OK and w.direction is not None:
            self._travel.append((mid, prior.R_wc @ w.direction))
            _expire(self._travel, mid - self.pcfg.travel_seconds)
        self.still.vote(w.still_xy, w.moving_xy)
        self._retry_if_failing(w.flag)
        if w.flag is WindowFlag.STILL:
            self._moving_since = w.t1
        elif len(w.held_xy):  # held while the camera moved all along
            self.still.vote(w.held_xy[w.held_since >= self._moving_since], np.zeros((0, 2)))
        self._predict_from(w)
        if self.normal is not None:
            self._update_region(self.normal.in_camera(prior.R_wc))
        return fused

    # -- results --------------------------------------------------------------------------

    def finish(self, frame_times: np.ndarray, frame_windows: np.ndarray) -> list[SpeedSample]:
        """Per frame: its window's measurement and the smoothed speed at the frame's time.
        `frame_windows` (N,) gives each frame's window index into the accepted windows (-1:
        none, e.g. the frames after the last window)."""
        ft = np.asarray(frame_times, dtype=np.float64)
        self.smoothed = self.speed_filter.smoothed(self.cfg.fusion.fit)
        vs = self.smoothed.speeds
        mids = np.array([0.5 * (w.t0 + w.t1) for w in self.windows])
        if len(mids) and np.isfinite(vs).any():
            ok = np.isfinite(vs)
            speed = np.interp(ft, mids[ok], vs[ok])
        else:
            speed = np.full(len(ft), math.nan)
        samples = []
        for i, t in enumerate(ft):
            k = int(frame_windows[i]) if i < len(frame_windows) else -1
            w = self.windows[k] if 0 <= k < len(self.windows) else None
            if w is None:
                samples.append(SpeedSample(float(t), math.nan, float(speed[i]), 0, "no-motion"))
                continue
            samples.append(SpeedSample(
                float(t), float(w.measured_speed), float(speed[i]), w.inliers, w.flag.value,
                window=k, sigma=float(w.sigma / w.duration) if w.duration > 0 else None,
                points=w.points, causal=float(w.speed)))
        return samples

    def describe(self) -> dict[str, Any]:
        """Settings and outcome for the summary: unit, height, normal, windows by flag."""
        flags: dict[str, int] = {}
        for w in self.windows:
            flags[w.flag.value] = flags.get(w.flag.value, 0) + 1
        ok = [w for w in self.windows if w.flag is WindowFlag.OK]
        out = {
            "method": "plane",
            "unit": "m/s" if not self.unit_free else "camera heights/s (unit-free)",
            "unit_free": self.unit_free,
            "camera_height_m": self.height,
            "height_source": self.height_source,
            "normal_source": self.pcfg.normal,
            "windows": len(self.windows),
            "window_flags": flags,
            "median_road_points": float(np.median([w.points for w in self.windows]))
            if self.windows else 0.0,
            "median_inliers": float(np.median([w.inliers for w in ok])) if ok else 0.0,
            # windows whose length is a lower surface's than the best fit's (plane.LowerSurface)
            "lower_surface_windows": sum(w.lower_surface for w in ok),
            "still_cells": int(self.still.cells().sum()),
        }
        if ok:
            out["camera_pitch_deg_median"] = round(float(np.median([w.pitch_deg for w in ok])), 3)
            out["camera_roll_deg_median"] = round(float(np.median([w.roll_deg for w in ok])), 3)
        if self.smoothed is not None:
            out["fitted_accel_noise"] = round(self.smoothed.accel_noise, 4)
            out["fitted_noise_scale"] = self.smoothed.noise_scale
        if self.normal is not None:
            out["normal_sigma_deg"] = round(self.normal.sigma_deg, 3)
            out["normal_observations"] = {"used": self.normal.accepted,
                                          "rejected": self.normal.rejected}
        return out

    def warnings(self) -> list[str]:
        """What a user should know about the scale of this run."""
        moving = [w for w in self.windows if w.flag is not WindowFlag.NO_MOTION]
        ok = [w for w in moving if w.flag is WindowFlag.OK]
        if not moving:
            return []
        if not ok:
            return ["no road was measured in any window (no road visible, or nothing on it "
                    "to track): the speed and scale are unknown, the trajectory is integrated "
                    "at unit speed"]
        out = []
        share = len(ok) / len(moving)
        if share < 0.5:
            out.append(f"the road was measured in only {len(ok)} of {len(moving)} moving "
                       f"windows ({share:.0%}); the speed is held through the others, so the "
                       "scale is uncertain")
        if self.smoothed is not None and self.smoothed.erratic:
            out.append("the road's lengths jump from window to window more than a vehicle's "
                       "speed changes (the speed filter's fit took the largest speed change "
                       "it allows): the road measurement is poor (little road in view, the "
                       "own hood or a car close ahead?) and the scale is unreliable")
        return out

    @property
    def measured(self) -> bool:
        """Whether any window had a length."""
        return any(w.flag is WindowFlag.OK for w in self.windows)

    @property
    def metric(self) -> bool:
        """Lengths in metres: a camera height was given and some window had a length."""
        return not self.unit_free and self.measured

    # -- internals ------------------------------------------------------------------------

    def _tilted(self, est: PlaneLength, n: np.ndarray, basis: np.ndarray,
                delta: np.ndarray, info: np.ndarray, var: float, x1: np.ndarray,
                x2: np.ndarray, R: np.ndarray, t: np.ndarray, thr: np.ndarray,
                rounds: int = 2, motions: PointMotions | None = None,
                hypotheses: np.ndarray | None = None) -> tuple[PlaneLength, np.ndarray]:
        """The window's length along `t` with its normal pitched by what its own road points
        say (`delta`, `info`, `var` at `n`, from `normal_information`), within
        `road_tilt_deg` of `n`: the road ahead need not run along the direction of travel
        the essential matrix gives (a slope that changes, that direction's own error).
        Returns the length and the normal used; `est` and `n` where the points cannot say.
        `motions`: each point's share of the window's motion (`plane.point_motions`),
        `hypotheses` the points whose lengths are tried (`plane.robust_length`)."""
        sigma = math.radians(self.pcfg.road_tilt_deg)
        best, n_used, d_n = est, n, delta
        for k in range(rounds):
            pitch = tilted_pitch(d_n, info, var, sigma)
            n_new = n + basis[:, 0] * pitch
            n_new /= np.linalg.norm(n_new)
            trial = robust_length(x1, x2, R, t, n_new, self.h, self.f, thr,
                                  min_inliers=self.pcfg.min_inliers,
                                  allow_reverse=self.cfg.allow_reverse, motions=motions,
                                  hypotheses=hypotheses, lower=self._lower)
            if not trial.ok:
                break
            best, n_used = trial, n_new
            if k + 1 < rounds:  # what the points say, again relative to n (the prior's centre)
                d_new, info, var = normal_information(
                    x1[trial.mask], x2[trial.mask], R, trial.length * t, n_new, self.h, self.f,
                    basis, free=t, motions=None if motions is None else motions.subset(trial.mask))
                d_n = d_new + np.array([pitch, 0.0])
        return best, n_used

    def _retry_if_failing(self, flag: WindowFlag) -> None:
        """With `lk_retry = "auto"`: once half of the last RETRY_WINDOWS windows that moved
        had no length, the road points the shifted window loses are looked for again on the
        warped frame, for the rest of the run."""
        if self.flow is None or self.pcfg.lk_retry != "auto" or self.flow.retry:
            return
        if flag in (WindowFlag.STILL, WindowFlag.NO_MOTION):
            return
        self._fitted.append(flag in (WindowFlag.OK, WindowFlag.REJECTED))
        del self._fitted[:-RETRY_WINDOWS]
        if len(self._fitted) == RETRY_WINDOWS and 2 * sum(self._fitted) <= RETRY_WINDOWS:
            self.flow.retry = True

    def _predict_from(self, w: WindowScale) -> None:
        """Predict the road points' next moves from this window's road motion (constant
        velocity): one frame's share of its rotation and translation."""
        if self.flow is None or not self.pcfg.predict:
            return
        if w.motion is None or not (w.duration > 0 and self._frame_dt > 0):
            if w.flag is not WindowFlag.OK:
                self.flow.set_prediction(None)
            return
        R, T, n = w.motion
        a = min(self._frame_dt / w.duration, 1.0)
        Rf = rotvec_to_rot(rot_to_rotvec(R) * a)
        H = self.K @ (Rf + np.outer(T * a, n) / self.h) @ self.Kinv
        self.flow.set_prediction(H / H[2, 2])

    def _curvature(self) -> float:
        """The path's recent curvature (1 / unit of h, positive turning right): the yaw about
        the road normal over the length driven in the last travel_seconds; 0 with a straight
        corridor."""
        if self.pcfg.corridor != "path" or not self._turns:
            return 0.0
        length = sum(L for _, _, L in self._turns)
        return sum(y for _, y, _ in self._turns) / length if length > 0 else 0.0

    def _normal_filter(self, n: np.ndarray) -> GroundNormalFilter:
        p = self.pcfg
        return GroundNormalFilter(n, p.normal_sigma_deg, p.normal_drift_deg, p.normal_gate)

    def _road_points(self, road: RoadCorrespondences, vo_start: np.ndarray,
                     vo_end: np.ndarray, n: np.ndarray, R: np.ndarray, t: np.ndarray,
                     curvature: float = 0.0, t1: float = math.nan) -> _RoadPoints:
        """The window's road points in the corridor that have texture along their motion
        (see `_RoadPoints`); `t1` (s) the window's end."""
        p = self.pcfg
        parts0, parts1, tensors, fracs, xy = [], [], [], [], None
        held = np.zeros(0, bool)
        since = np.zeros(0)
        if len(road.start):
            keep = self._off_overlays(road.start)
            parts0.append(self.camera.undistort_points(road.start[keep]))
            parts1.append(self.camera.undistort_points(road.end[keep]))
            tensors.append(road.tensor[keep])
            fracs.append(road.fraction[keep])
            xy = np.asarray(road.start, dtype=np.float64)[keep]
            if road.origin is not None and road.taken is not None:
                since = road.taken[keep]
                drift = np.linalg.norm(road.end[keep] - road.origin[keep], axis=1)
                held = ((road.fraction[keep] == 1.0) & (t1 - since >= STILL_HELD_S)
                        & (drift < STILL_DRIFT_PX))
                if road.retaken is not None:
                    # or lost, and taken again and again at the pixel where it stayed put
                    again = road.retaken[keep]
                    with np.errstate(invalid="ignore"):  # NaN: not taken again
                        again_held = (t1 - again >= STILL_HELD_S) & (drift < STILL_DRIFT_PX)
                    since = np.where(again_held & ~held, again, since)
                    held |= again_held
        if p.vo_features and len(vo_start):
            keep = self._off_overlays(self.camera.distort_points(vo_start))
            parts0.append(np.asarray(vo_start, dtype=np.float64)[keep])
            parts1.append(np.asarray(vo_end, dtype=np.float64)[keep])
            tensors.append(road.vo_tensor[keep])
            fracs.append(np.ones(int(keep.sum())))
        if not parts0:
            return _RoadPoints(np.zeros((0, 3)), np.zeros((0, 3)), None, None,
                               (np.zeros((0, 2)), np.zeros(0)))
        P0, P1 = np.vstack(parts0), np.vstack(parts1)
        x1 = np.c_[P0, np.ones(len(P0))] @ self.Kinv.T
        x2 = np.c_[P1, np.ones(len(P1))] @ self.Kinv.T
        keep = corridor_mask(x1, n, self.h, p.corridor_width, p.corridor_length,
                             curvature=curvature)
        if p.min_texture_along > 0:
            # a point on an edge that runs along its own motion (a lane line, whose image
            # runs towards the focus of expansion) cannot show how far it moved
            q = x1 @ R.T
            along = np.stack([t[0] - q[:, 0] / q[:, 2] * t[2], t[1] - q[:, 1] / q[:, 2] * t[2]],
                             axis=1)
            keep &= texture_along(np.vstack(tensors), along) >= p.min_texture_along
        held_at = (np.zeros((0, 2)), np.zeros(0))
        if xy is not None:
            k = len(xy)
            if held.any():
                # near road moves by several px a second at walking pace: a point there that
                # stayed put while the camera moved is on something that moves with it
                near = plane_points(x1[:k], n, self.h)[:, 2] <= STILL_NEAR_H * self.h
                held &= keep[:k] & near
                held_at = (xy[held], since[held])
            xy = xy[keep[:k]]
        frac = np.concatenate(fracs)[keep]
        return _RoadPoints(x1[keep], x2[keep], xy, None if np.all(frac == 1.0) else frac,
                           held_at)

    def _off_overlays(self, xy: np.ndarray) -> np.ndarray:
        """(N,) bool: the points (N, 2) px (distorted) outside the cells seen to stand still
        and inside the manual mask, if there is one."""
        keep = self.still.outside(xy)
        if self._manual_mask is not None and len(xy):
            keep &= self._manual_mask[grid_index(xy, self._manual_mask.shape)]
        return keep

    def _update_region(self, n: np.ndarray) -> None:
        """Where new road points are taken: the corridor for normal `n` (camera frame), minus
        the cells seen to stand still, within the manual mask when there is one."""
        if self.flow is None:
            return
        p = self.pcfg
        bend = self._curvature() * self.h  # per camera height, as the polygon is drawn
        moved = abs(path_offset(p.corridor_length, bend - self._region_bend))  # at the far end
        if (self._region_normal is not None and not self.still.changed
                and float(self._region_normal @ n) > math.cos(math.radians(0.2))
                and moved < _REGION_BEND_H):
            return
        poly = corridor_polygon(self.K, n, p.corridor_width, p.corridor_length,
                                curvature=bend)
        mask = self._lens_mask(poly) if self._lens_mask is not None \
            else polygon_mask(self.camera.width, self.camera.height, poly)
        overlay = np.zeros_like(mask)
        still = self.still.cells()
        if still.any():
            up = cv2.resize(still.astype(np.uint8), None, fx=p.still_cell, fy=p.still_cell,
                            interpolation=cv2.INTER_NEAREST)
            up = cv2.dilate(up, np.ones((3, 3), np.uint8), iterations=p.still_cell // 2)
            overlay |= up[: self.camera.height, : self.camera.width].astype(bool)
            if self.still_overlay is None or not np.array_equal(self.still_overlay, overlay):
                self.still_overlay = overlay.copy()  # a new array when the cells change
        if self._manual_mask is not None:
            overlay |= ~self._manual_mask
        self.flow.set_region(mask & ~overlay, drop=overlay)
        self._region_normal = n
        self._region_bend = bend
        self.still.changed = False


RETRY_WINDOWS = 10  # windows over which `lk_retry = "auto"` counts the lengths missed


class _RoadPoints(NamedTuple):
    """Normalised (M, 3) points at a window's start and end (or where each was last seen),
    the extra road points' start pixels among them (for the still mask; the VO's features are
    not voted on), the share of the window each spans (M,) (None when all span it whole),
    and the points held still (WindowScale's `held_xy`, `held_since`; empty when none are)."""

    x1: np.ndarray
    x2: np.ndarray
    xy: np.ndarray | None
    frac: np.ndarray | None
    held: tuple[np.ndarray, np.ndarray]


def _expire(recent: list, before: float) -> None:
    """Drop the entries of `recent` (time first, in time order) older than `before` (s)."""
    while recent and recent[0][0] < before:
        recent.pop(0)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (deg) between two directions (3,)."""
    c = float(a @ b) / max(float(np.linalg.norm(a) * np.linalg.norm(b)), 1e-12)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))
