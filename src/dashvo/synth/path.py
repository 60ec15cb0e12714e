"""The drive: a road centre line with straights and turns, and a camera moving along it.

World frame = first camera frame (x right, y down, z forward); the ground is the plane
y = +height. Heading psi turns the forward axis towards +x: forward = (sin psi, 0, cos psi).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DS = 0.05  # centre-line sampling step, metres


@dataclass
class RoadLine:
    """Centre line sampled every DS metres: `xz` (N, 2), heading `psi` (N,) rad, `s` (N,) m."""

    xz: np.ndarray
    psi: np.ndarray
    s: np.ndarray

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (M, 2) and headings (M,) at arc lengths `s` (M,)."""
        x = np.interp(s, self.s, self.xz[:, 0])
        z = np.interp(s, self.s, self.xz[:, 1])
        return np.stack([x, z], 1), np.interp(s, self.s, self.psi)

    def offset(self, s: np.ndarray, d: float) -> np.ndarray:
        """Points (M, 2) at lateral offset `d` (m, + right) of the centre line."""
        p, psi = self.at(s)
        return p + d * np.stack([np.cos(psi), -np.sin(psi)], 1)


@dataclass
class Drive:
    """Camera motion: per frame time (s), pose T_wc (4x4), speed (m/s), arc length (m)."""

    times: np.ndarray
    poses: np.ndarray
    speeds: np.ndarray
    s: np.ndarray
    road: RoadLine
    lane_offset: float
    height: float


def yaw_rotation(psi: float) -> np.ndarray:
    """Camera-to-world rotation for heading `psi` (level camera)."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def make_road(rng: np.random.Generator, length: float, start_xz: np.ndarray,
              scale: float = 1.0) -> RoadLine:
    """A centre line of `length` m: straights of 30-110 m and turns of 40-100 deg (radius
    14-40 m), alternating in direction mostly so the drive stays compact; straights and radii
    times `scale` (a faster road: the same turn rates at `scale` times the speed)."""
    kappa: list[float] = []
    side = rng.choice([-1.0, 1.0])
    total = 0.0
    first = True
    while total < length + 50:
        straight = (rng.uniform(30, 110) if not first else rng.uniform(40, 60)) * scale
        first = False
        kappa += [0.0] * int(straight / DS)
        angle = math.radians(rng.uniform(40, 100))
        radius = rng.uniform(14, 40) * scale
        arc = angle * radius
        n = int(arc / DS)
        # smooth entry/exit: curvature ramps over a quarter of the arc (clothoid-like)
        ramp = np.minimum(1.0, np.minimum(np.arange(n) + 1, n - np.arange(n)) / (0.25 * n))
        kappa += list(side * ramp / radius)
        total += straight + arc
        side = -side if rng.random() < 0.75 else side
    curv = np.asarray(kappa)
    psi = np.concatenate([[0.0], np.cumsum(curv[:-1] * DS)])
    step = np.stack([np.sin(psi), np.cos(psi)], 1) * DS
    xz = start_xz + np.concatenate([[np.zeros(2)], np.cumsum(step[:-1], 0)])
    return RoadLine(xz, psi, np.arange(len(psi)) * DS)


def speed_profile(rng: np.random.Generator, times: np.ndarray, scale: float = 1.0
                  ) -> np.ndarray:
    """Speeds (m/s) between about 5 and 14 m/s times `scale`, changing smoothly every few
    seconds."""
    knots_t = np.arange(0.0, times[-1] + 8.0, rng.uniform(4, 7))
    knots_v = rng.uniform(6.0, 13.0, len(knots_t)) * scale
    knots_v[0] = rng.uniform(7.0, 10.0) * scale
    v = np.interp(times, knots_t, knots_v)
    # smooth with a moving average of ~2 s
    k = max(1, int(round(2.0 / max(times[1] - times[0], 1e-3)))) if len(times) > 1 else 1
    pad = np.pad(v, (k, k), mode="edge")
    return np.convolve(pad, np.ones(2 * k + 1) / (2 * k + 1), mode="same")[k:-k]


def make_drive(rng: np.random.Generator, duration: float, fps: float, height: float = 1.5,
               lane_offset: float = 1.75, speed_scale: float = 1.0) -> Drive:
    """Camera at `height` m in the right lane (`lane_offset` m right of the centre line);
    `speed_scale` multiplies the speeds and the road's straights and radii (2.5: a highway
    at 15-33 m/s with the turn rates of the town drive)."""
    n = max(3, int(round(duration * fps)))
    times = np.arange(n) / fps
    speeds = speed_profile(rng, times, speed_scale)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (speeds[1:] + speeds[:-1]) / fps)])
    s += 20.0  # start 20 m into the road: there is road behind the camera too
    road = make_road(rng, float(s[-1]) + 80.0, np.array([-lane_offset, -20.0]), speed_scale)
    cam_xz, psi = road.at(s)
    cam_xz = cam_xz + lane_offset * np.stack([np.cos(psi), -np.sin(psi)], 1)
    # the road starts straight for 40+ m, so the first camera sits at x = 0, z = 0
    poses = np.tile(np.eye(4), (n, 1, 1))
    for i in range(n):
        poses[i, :3, :3] = yaw_rotation(float(psi[i]))
    poses[:, 0, 3] = cam_xz[:, 0]
    poses[:, 2, 3] = cam_xz[:, 1]
    # the first camera is on the first straight: its pose is the identity (world frame)
    poses[0] = np.eye(4)
    return Drive(times, poses, speeds, s, road, lane_offset, height)
