"""Sub-pixel refinement of a tracked point by normalised cross-correlation (pure arrays).

OpenCV's KCF reports whole pixels and is pulled towards the centre of its search window; road
points often move only a pixel or two a frame, so both errors bias the speed low. The point's
patch from the previous frame is matched around KCF's answer (+- `radius` px) and the peak
of the correlation is located to a fraction of a pixel with a parabola in x and y.
"""

from __future__ import annotations

import cv2
import numpy as np


def cut_patch(image: np.ndarray, x: float, y: float, size: int) -> np.ndarray:
    """(size, size) float32 patch centred at sub-pixel (x, y) px (border pixels replicated)."""
    return cv2.getRectSubPix(image, (size, size), (float(x), float(y))).astype(np.float32)


def _parabola(a: float, b: float, c: float) -> float:
    a, b, c = float(a), float(b), float(c)
    denom = a - 2.0 * b + c
    if abs(denom) < 1e-9:
        return 0.0
    return min(max(0.5 * (a - c) / denom, -0.5), 0.5)


def refine(image: np.ndarray, template: np.ndarray, x: float, y: float,
           radius: int = 2) -> tuple[float, float, float]:
    """Best match (x, y px, NCC score) of `template` (t, t) float32 in `image` within `radius`
    px of (x, y). The position is sub-pixel; when the peak lies on the edge of the search area
    the whole-pixel peak is returned."""
    t = template.shape[0]
    search = cut_patch(image, x, y, t + 2 * radius)
    res = cv2.matchTemplate(search, template, cv2.TM_CCOEFF_NORMED)
    _, score, _, (px, py) = cv2.minMaxLoc(res)
    dx, dy = float(px - radius), float(py - radius)
    if 0 < px < res.shape[1] - 1:
        dx += _parabola(res[py, px - 1], res[py, px], res[py, px + 1])
    if 0 < py < res.shape[0] - 1:
        dy += _parabola(res[py - 1, px], res[py, px], res[py + 1, px])
    return x + dx, y + dy, float(score)
