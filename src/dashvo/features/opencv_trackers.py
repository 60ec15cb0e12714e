"""OpenCV's own per-feature trackers (`cv2.legacy.TrackerMOSSE`), for reproducing the paper.

They cannot be told where to look next, so `FeatureTracker` uses them without prediction;
`bench/trackers.py` compares them with the batched bank in `mosse.py`.
"""

from __future__ import annotations

import cv2
import numpy as np


def _legacy_mosse():
    legacy = getattr(cv2, "legacy", None)
    if legacy is not None and hasattr(legacy, "TrackerMOSSE_create"):
        return legacy.TrackerMOSSE_create()
    return cv2.legacy_TrackerMOSSE.create()  # pragma: no cover - other binding layouts


class OpenCVMosseBank:
    """One `cv2.legacy.TrackerMOSSE` per slot, with the same calls as `MosseBank`."""

    def __init__(self, capacity: int, size: int = 32):
        self.size = size
        self.trackers: list = [None] * capacity

    def init(self, slots: np.ndarray, image: np.ndarray, centres: np.ndarray) -> None:
        h = self.size / 2
        for s, (x, y) in zip(slots, centres):
            tr = _legacy_mosse()
            tr.init(image, (float(x - h), float(y - h), float(self.size), float(self.size)))
            self.trackers[s] = tr

    def track(self, slots: np.ndarray, image: np.ndarray, centres: np.ndarray,
              iterations: int = 1) -> tuple[np.ndarray, np.ndarray, None]:
        """Shift (N, 2) from `centres` and a pass/fail score (N,): inf when OpenCV reports
        success, 0 when it reports failure (it exposes no PSR)."""
        shift = np.zeros((len(slots), 2), np.float32)
        score = np.zeros(len(slots), np.float32)
        h = self.size / 2
        for i, s in enumerate(slots):
            ok, box = self.trackers[s].update(image)
            if ok:
                shift[i] = (box[0] + h - centres[i, 0], box[1] + h - centres[i, 1])
                score[i] = np.inf
        return shift, score, None

    def update(self, slots: np.ndarray, image=None, centres=None, spectra=None) -> None:
        """OpenCV's trackers update themselves inside `track`."""
