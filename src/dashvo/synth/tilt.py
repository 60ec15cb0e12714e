"""Camera pitch and roll: a level rendering warped by the homography of a pure rotation.

Rotating a camera about its centre maps its image by H = K_level R_tilt K^-1, exactly; so a
tilted frame is rendered level on a larger canvas (the column ray casting needs a level
camera) and warped. Pitch is positive looking down, roll positive clockwise in the image.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from dashvo.synth.render import Renderer, add_noise, noise_bank
from dashvo.synth.scene import Scene


def tilt_rotation(pitch: float, roll: float) -> np.ndarray:
    """Actual camera axes in the level camera's frame (x right, y down, z forward), rad."""
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    R_pitch = np.array([[1.0, 0, 0], [0, cp, sp], [0, -sp, cp]])
    R_roll = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1.0]])
    return R_pitch @ R_roll


def camera_tilt(rng: np.random.Generator, n: int, fps: float, pitch_deg: float,
                shake_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame pitch and roll (rad): constant `pitch_deg` plus smooth bumps of at most
    `shake_deg` (pitch) and half of it (roll), a few per second."""
    t = np.arange(n) / fps

    def bumps() -> np.ndarray:
        if shake_deg <= 0:
            return np.zeros(n)
        knots = np.arange(0, t[-1] + 1.0, 0.3)
        x = np.interp(t, knots, rng.uniform(-1, 1, len(knots)))
        return x / max(1.0, float(np.abs(x).max()))

    pitch = np.radians(pitch_deg + shake_deg * bumps())
    roll = np.radians(0.5 * shake_deg * bumps())
    return pitch, roll


class TiltedRenderer:
    """Renders frames of `width` x `height` with intrinsics K for level poses and tilts."""

    def __init__(self, scene: Scene, K: np.ndarray, width: int, height: int,
                 cam_height: float, max_pitch: float, max_roll: float,
                 noise_sigma: float = 1.0):
        self.K = np.asarray(K, np.float64)
        self.Kinv = np.linalg.inv(self.K)
        self.size = (width, height)
        corners = np.array([[0, 0, 1], [width - 1, 0, 1], [0, height - 1, 1],
                            [width - 1, height - 1, 1], [(width - 1) / 2, 0, 1],
                            [(width - 1) / 2, height - 1, 1]], float)
        mx = my = 0.0
        for p in (-max_pitch, max_pitch):
            for r in (-max_roll, max_roll):
                q = (self.K @ tilt_rotation(p, r) @ self.Kinv @ corners.T).T
                q = q[:, :2] / q[:, 2:3]
                mx = max(mx, -q[:, 0].min(), q[:, 0].max() - (width - 1))
                my = max(my, -q[:, 1].min(), q[:, 1].max() - (height - 1))
        self.mx, self.my = int(math.ceil(mx)) + 3, int(math.ceil(my)) + 3
        self.K_level = self.K.copy()
        self.K_level[0, 2] += self.mx
        self.K_level[1, 2] += self.my
        self.level = Renderer(scene, self.K_level, width + 2 * self.mx, height + 2 * self.my,
                              cam_height, noise_sigma=0.0)
        self.noise = noise_sigma
        self.bank = noise_bank(width, height, noise_sigma)

    def render(self, level_pose: np.ndarray, R_tilt: np.ndarray,
               frame_seed: int | None = None) -> np.ndarray:
        """(H, W) uint8 frame of the camera with rotation R_level @ R_tilt."""
        big = self.level.render_float(level_pose)
        H = self.K_level @ R_tilt @ self.Kinv
        img = cv2.warpPerspective(big, H, self.size, flags=cv2.INTER_LINEAR
                                  | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        if self.noise > 0:
            add_noise(img, self.bank, frame_seed)
        return np.clip(img + 0.5, 0, 255).astype(np.uint8)
