"""Mip chains for cv2.remap: a texture and its halvings packed side by side in one image.

Each level is the previous one Gaussian-filtered and halved (cv2.pyrDown), so a sample at
the level matching the pixel's footprint carries no aliasing; the renderer blends two
levels (trilinear). Levels sit at columns x0[k], each with a PAD-texel border.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

PAD = 2  # texels of border around each level (wrapped or replicated)


@dataclass
class MipChain:
    """`atlas` holds level k at columns x0[k] .. x0[k] + w[k] (plus PAD border each side)."""

    atlas: np.ndarray  # uint8 (H, W)
    x0: np.ndarray  # (L,) left column of each level's interior
    w: np.ndarray  # (L,) interior width of each level
    h: np.ndarray  # (L,) interior height of each level
    wrap: bool

    @property
    def levels(self) -> int:
        return len(self.x0)


def build_mips(img: np.ndarray, wrap: bool = False, max_levels: int = 12) -> MipChain:
    """Pack `img` (H, W), 0..255, and its pyrDown levels into one uint8 atlas."""
    levels = [np.clip(np.asarray(img) + 0.5, 0, 255).astype(np.uint8)
              if np.asarray(img).dtype != np.uint8 else np.asarray(img)]
    while len(levels) < max_levels and min(levels[-1].shape) >= 8:
        border = cv2.BORDER_WRAP if wrap else cv2.BORDER_REFLECT101
        src = levels[-1]
        if wrap:
            big = cv2.copyMakeBorder(src, 4, 4, 4, 4, border)
            levels.append(cv2.pyrDown(big)[2:-2, 2:-2].copy())
        else:
            levels.append(cv2.pyrDown(src))
    mode = cv2.BORDER_WRAP if wrap else cv2.BORDER_REPLICATE
    padded = [cv2.copyMakeBorder(lv, PAD, PAD, PAD, PAD, mode) for lv in levels]
    H = padded[0].shape[0]
    W = sum(p.shape[1] for p in padded)
    atlas = np.zeros((H, W), np.uint8)
    x0, w, h = [], [], []
    x = 0
    for lv, p in zip(levels, padded):
        atlas[: p.shape[0], x: x + p.shape[1]] = p
        x0.append(x + PAD)
        w.append(lv.shape[1])
        h.append(lv.shape[0])
        x += p.shape[1]
    return MipChain(atlas, np.array(x0, np.float32), np.array(w, np.float32),
                    np.array(h, np.float32), wrap)
