"""Features that follow themselves: a correlation filter, a position history and strikes each.

Per frame (METHOD.md stage 4): predict every live feature from its own recent motion, track it
with its MOSSE filter, fall back to a MedianFlow-style forward-backward Lucas-Kanade check when
the filter's peak is weak, strike features that fail or do not move, delete those with too many
strikes or outside the frame, then refill the grid cells that run short (stage 3).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from dashvo.config import DetectConfig, TrackConfig
from dashvo.features.detect import make_grid, refill
from dashvo.features.mosse import MosseBank
from dashvo.features.opencv_trackers import OpenCVMosseBank
from dashvo.speed.region import grid_index

# Lucas-Kanade of the fallback: window (px), pyramid levels, stop criteria
_LK_WINDOW = (21, 21)
_LK_LEVELS = 3
_LK_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
_NEVER = -(10**9)


@dataclass
class TrackStats:
    """What one frame's tracking did: counts of features by outcome."""

    tracked: int = 0  # followed by their correlation filter
    fallback: int = 0  # recovered by the forward-backward LK fallback
    failed: int = 0
    still: int = 0  # tracked but moved less than the minimum
    deleted: int = 0
    detected: int = 0
    live: int = 0
    detect_seconds: float = 0.0


class FeatureTracker:
    """Live features in slots with their MOSSE filters and position histories.

    Call `process(image, frame_index)` once per frame, in order; then `correspondences(n)`
    gives the positions of the features tracked without failure over the last n frames.
    """

    def __init__(self, width: int, height: int, detect: DetectConfig, track: TrackConfig):
        self.width, self.height = width, height
        self.dcfg, self.tcfg = detect, track
        cap = detect.max_features
        self.cells = make_grid(width, height, detect.grid_rows, detect.grid_cols,
                               detect.fast_threshold, detect.cell_target, detect.border)
        self.bank: MosseBank | OpenCVMosseBank
        if track.tracker == "opencv-mosse":
            self.bank = OpenCVMosseBank(cap, track.patch_size)
        else:
            self.bank = MosseBank(cap, track.patch_size, track.learning_rate)
        self.alive = np.zeros(cap, bool)
        self.active = np.zeros(cap, bool)
        self.pos = np.zeros((cap, 2), np.float32)
        self.vel = np.zeros((cap, 2), np.float32)
        self.hist = np.zeros((cap, track.history, 2), np.float32)
        self.birth = np.zeros(cap, np.int64)
        self.last_bad = np.full(cap, _NEVER, np.int64)
        self.strikes = np.zeros(cap, np.int32)
        self.ids = np.full(cap, -1, np.int64)
        self._next_id = 0
        self._prev: np.ndarray | None = None
        self.frame = -1
        self.excluded: np.ndarray | None = None  # (H, W) bool: no features taken or kept
        self._allowed: np.ndarray | None = None  # its complement as FAST's uint8 mask

    def exclude(self, mask: np.ndarray | None) -> None:
        """Take and keep no features where `mask` (H, W) bool is set (None: anywhere): parts
        of the image that move with the camera (the own hood, a timestamp), which the
        road-plane scale sees stand still while the road flows past. Their features tell the
        essential matrix that the camera did not turn, and on a curve they win: a synthetic
        drive with a hood over its bottom fifth read 6.5 m of sim3 ATE with them, 0.4 m
        without (README)."""
        self.excluded = None if mask is None or not mask.any() else np.asarray(mask, bool)
        if self.excluded is None:
            self._allowed = None
            return
        self._allowed = (~self.excluded).astype(np.uint8) * 255
        slots = np.flatnonzero(self.alive)
        gone = slots[self.excluded[grid_index(self.pos[slots], self.excluded.shape)]]
        self.alive[gone] = False
        self.active[gone] = False

    # -- per frame ---------------------------------------------------------------------------
    def process(self, image: np.ndarray, frame_index: int) -> TrackStats:
        """Track live features into `image`, apply strikes and deletions, refill short cells."""
        stats = TrackStats()
        self.frame = frame_index
        slots = np.flatnonzero(self.alive)
        if len(slots) and self._prev is not None:
            self._track(image, slots, stats)
        self._record(np.flatnonzero(self.alive))
        t0 = time.perf_counter()
        self._refill(image, stats)
        stats.detect_seconds = time.perf_counter() - t0
        self._prev = image
        stats.live = int(self.alive.sum())
        return stats

    def _track(self, image: np.ndarray, slots: np.ndarray, stats: TrackStats) -> None:
        t = self.tcfg
        old = self.pos[slots]
        # OpenCV's trackers search around their last box: they cannot take a prediction.
        predict = t.predict and t.tracker == "mosse"
        guess = old + self.vel[slots] if predict else old.copy()
        shift, psr, spectra = self.bank.track(slots, image, guess, t.mosse_iterations)
        new = guess + shift
        ok = psr >= t.psr_threshold
        via_fallback = np.zeros(len(slots), bool)
        if t.fallback == "medianflow" and not ok.all():
            bad = np.flatnonzero(~ok)
            assert self._prev is not None  # features are tracked from a previous frame
            rec, good = self._forward_backward(self._prev, image, old[bad], guess[bad])
            new[bad[good]] = rec[good]
            ok[bad[good]] = True
            via_fallback[bad[good]] = True
        inside = ((new[:, 0] >= 0) & (new[:, 0] < self.width)
                  & (new[:, 1] >= 0) & (new[:, 1] < self.height))
        moved = np.linalg.norm(new - old, axis=1)
        still = ok & (moved < t.min_movement)
        strike = ~ok | still
        # Failed features hold their predicted position; their window is broken.
        new = np.where(ok[:, None], new, guess)
        self.pos[slots] = new
        self.vel[slots] = np.where(ok[:, None], new - old, self.vel[slots])
        self.active[slots] = ~strike
        self.strikes[slots] += strike
        self.last_bad[slots[~ok]] = self.frame
        margin = t.patch_size // 4
        inside &= ((new[:, 0] >= margin) & (new[:, 0] < self.width - margin)
                   & (new[:, 1] >= margin) & (new[:, 1] < self.height - margin))
        dead = (self.strikes[slots] > t.max_strikes) | ~inside
        self.alive[slots[dead]] = False
        self.active[slots[dead]] = False
        keep = ~dead
        relearn = keep & via_fallback
        update = keep & ok & ~via_fallback
        self.bank.update(slots[update], image, new[update],
                         spectra=None if spectra is None else spectra[update])
        self.bank.init(slots[relearn], image, new[relearn])
        stats.tracked = int((ok & ~via_fallback).sum())
        stats.fallback = int(via_fallback.sum())
        stats.failed = int((~ok).sum())
        stats.still = int(still.sum())
        stats.deleted = int(dead.sum())

    def _forward_backward(self, prev: np.ndarray, cur: np.ndarray, pts: np.ndarray,
                          guess: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """MedianFlow's failure test on single points: LK forward, LK back, FB error small."""
        p0 = pts.reshape(-1, 1, 2).astype(np.float32)
        p1 = guess.reshape(-1, 1, 2).astype(np.float32).copy()
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(
            prev, cur, p0, p1, winSize=_LK_WINDOW, maxLevel=_LK_LEVELS, criteria=_LK_CRITERIA,
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        p0r, st2, _ = cv2.calcOpticalFlowPyrLK(
            cur, prev, p1, p0.copy(), winSize=_LK_WINDOW, maxLevel=_LK_LEVELS,
            criteria=_LK_CRITERIA, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
        fb = np.linalg.norm((p0r - p0).reshape(-1, 2), axis=1)
        good = (st1.ravel() == 1) & (st2.ravel() == 1) & (fb < self.tcfg.fb_threshold)
        return p1.reshape(-1, 2), good

    def _record(self, slots: np.ndarray) -> None:
        self.hist[slots, self.frame % self.tcfg.history] = self.pos[slots]

    def _refill(self, image: np.ndarray, stats: TrackStats) -> None:
        d = self.dcfg
        live = self.pos[self.alive]
        pts = refill(image, self.cells, live, d.refill_ratio, d.min_distance, d.max_features,
                     self._allowed)
        if len(pts) == 0:
            return
        free = np.flatnonzero(~self.alive)[: len(pts)]
        pts = pts[: len(free)]
        self.bank.init(free, image, pts)
        self.alive[free] = True
        self.active[free] = True
        self.pos[free] = pts
        self.vel[free] = self._neighbour_velocity(pts)
        self.birth[free] = self.frame
        self.last_bad[free] = _NEVER
        self.strikes[free] = 0
        self.ids[free] = np.arange(self._next_id, self._next_id + len(free))
        self._next_id += len(free)
        self.hist[free, self.frame % self.tcfg.history] = pts
        stats.detected = len(free)

    def _neighbour_velocity(self, pts: np.ndarray, k: int = 5) -> np.ndarray:
        """A new feature's first prediction: the median motion of its k nearest active
        neighbours (image motion varies smoothly over a rigid scene)."""
        src = np.flatnonzero(self.alive & self.active)
        if len(src) == 0 or not self.tcfg.predict:
            return np.zeros_like(pts)
        d2 = ((pts[:, None, :] - self.pos[src][None]) ** 2).sum(axis=2)
        kk = min(k, len(src))
        nearest = np.argpartition(d2, kk - 1, axis=1)[:, :kk]
        return np.median(self.vel[src][nearest], axis=1).astype(np.float32)

    # -- queries -----------------------------------------------------------------------------
    @property
    def image(self) -> np.ndarray | None:
        """The last frame processed (H, W) uint8."""
        return self._prev

    def correspondences(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Features tracked without failure over the last `n` frames: (ids, pts then, pts now),
        each (M,) / (M, 2) float32 pixels."""
        f = self.frame
        ok = self.alive & (self.birth <= f - n) & (self.last_bad <= f - n)
        slots = np.flatnonzero(ok)
        h = self.tcfg.history
        return self.ids[slots], self.hist[slots, (f - n) % h], self.hist[slots, f % h]
