"""Road features for the plane scale: corners in the road region, followed by pyramidal
Lucas-Kanade from frame to frame, collected per motion window.

The VO's own features sit mostly on buildings, cars and kerbs; on smooth or shaded asphalt
its FAST corners are few. Here corners are taken with a low threshold inside the road region
only (Shi-Tomasi, spread by a minimum distance) and tracked with a forward-backward check.
A window's correspondences are the positions, at its first and last frame, of the points that
survived the whole window; survivors carry on into the next window, which is topped up with
new corners on its first frame. With `partial`, a point lost within a window gives its last
position too, with the share of the window it was followed (`plane.point_motions`). With
`warp` (`speed.plane.lk_warp`) a point is followed on the frame before warped by the road's
predicted motion, so that its patch is compared with one shaped as it will be (near road
stretches by tens of percent a frame at 10 Hz).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import cv2
import numpy as np

from dashvo.camera.model import CameraModel
from dashvo.speed.region import grid_index
from dashvo.speed.still_mask import RetakenSpots

_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)


class WindowTracks(NamedTuple):
    """The road points of one window: pixel positions at its first frame and at the last
    frame each was followed to (M, 2) float32, their structure tensors where they were taken
    (M, 3) float32 (see `structure_tensors`), and the share of the window each spans (M,):
    1 for the points followed to its end, which come first. `origin` (M, 2) float32: where
    each point was taken (windows before, for the points carried on), at time `taken` (M,) s.
    `retaken` (M,) s: for a point taken at a pixel where corners were taken again and again
    (`still_mask.RetakenSpots`), the time that began; NaN for the others."""

    start: np.ndarray
    end: np.ndarray
    tensor: np.ndarray
    fraction: np.ndarray
    origin: np.ndarray
    taken: np.ndarray
    retaken: np.ndarray


class RoadFlow:
    """Road points of the current window. `track(image)` once per frame, in order;
    `close_window()` at the last frame of each window; `set_region(mask)` whenever the road
    region changes. Holds two images (the last frame and a window start). Positions are the
    images' pixels; with a distorted `lens` the prediction's homography is of ideal pixels
    and is taken through it."""

    def __init__(self, width: int, height: int, max_points: int = 120,
                 min_distance: float = 8.0, quality: float = 0.01, window: int = 21,
                 levels: int = 3, fb_threshold: float = 0.5, border: int = 8,
                 warp: bool = False, partial: bool = True, retry: bool = False,
                 lens: CameraModel | None = None):
        self.width, self.height = width, height
        self.max_points = max_points
        self.min_distance = min_distance
        self.quality = quality
        self.fb_threshold = fb_threshold
        self.border = border
        self.warp = warp  # follow on the frame before warped by the prediction
        self.partial = partial  # keep the points lost within a window, as far as they went
        self.retry = retry  # look for the points lost on the frame warped by the prediction
        # the camera whose distortion lies between the pixels followed and the prediction's
        # ideal (pinhole) pixels; None: none
        self.lens = lens if lens is not None and lens.has_distortion else None
        self._lk: dict[str, Any] = dict(winSize=(window, window), maxLevel=levels,
                                        criteria=_CRITERIA)
        self.region: np.ndarray | None = None  # (H, W) uint8, 255 = road
        self.pts = np.zeros((0, 2), np.float32)
        self.start = np.zeros((0, 2), np.float32)
        self.vel = np.zeros((0, 2), np.float32)
        self.tensor = np.zeros((0, 3), np.float32)  # structure tensor where each was taken
        self.age = np.zeros(0, np.int64)  # frames each point has been followed in this window
        self.origin = np.zeros((0, 2), np.float32)  # where each point was taken
        self.taken = np.zeros(0, np.float64)  # and when (s)
        # points lost within this window: start, last position, frames followed, tensor,
        # origin, time taken, retaken
        self._lost: list[tuple[np.ndarray, ...]] = []
        self._times: list[float] = []  # the window's frame times so far (its first frame's on)
        self._frames = 0  # frames tracked
        self.prediction: np.ndarray | None = None  # (3, 3) road homography, frame to frame
        self._warp: np.ndarray | None = None  # the prediction as one homography of the pixels
        self._roi = (0, 0, width, height)  # x0, y0, x1, y1 of the part of the frames tracked
        self._prev: np.ndarray | None = None
        self._seed_pending = True
        self._drop: np.ndarray | None = None  # (H, W) bool: points there go at the next frame
        self._spots = RetakenSpots(width, height)
        self.retaken = np.zeros(0, np.float64)  # see WindowTracks

    def set_prediction(self, H: np.ndarray | None) -> None:
        """Where road points go from one frame to the next: a (3, 3) homography of ideal
        (pinhole) pixels (the road's recent motion), or None to predict each point from its
        own last motion."""
        self.prediction = None if H is None else np.asarray(H, dtype=np.float64)
        self._warp = self.prediction
        if self.prediction is not None and self.lens is not None:
            self._warp = self._distorted_homography(self.prediction)

    def _distorted_homography(self, H: np.ndarray) -> np.ndarray:
        """The homography of distorted pixels closest to the ideal pixels' `H` over the part
        of the frames tracked (a lens's warp is no homography; this one moves the frame
        before for the warped search, while each point's prediction is exact)."""
        assert self.lens is not None
        x0, y0, x1, y1 = self._roi
        gx, gy = np.meshgrid(np.linspace(x0, x1 - 1, 8), np.linspace(y0, y1 - 1, 8))
        grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
        moved = self._through(H, grid)
        ok = np.isfinite(moved).all(axis=1)
        if ok.sum() < 4:
            return H
        Hd, _ = cv2.findHomography(grid[ok], moved[ok], 0)
        return H if Hd is None else Hd

    def set_region(self, mask: np.ndarray | None, margin: int = 48,
                   drop: np.ndarray | None = None) -> None:
        """Where new road points may be taken: (H, W) bool, or None for nowhere. Points are
        followed within the region's bounding box grown by `margin` px (Lucas-Kanade builds
        its pyramids on that part of the frames only). The points followed now that lie in
        `drop` (H, W) bool (the own hood, once it is seen to stand still) are let go at the
        next frame: they would be followed for ever and take the places of road points."""
        if drop is not None and drop.any():
            self._drop = drop
        if mask is None or not mask.any():
            self.region = None
            self._roi = (0, 0, self.width, self.height)
            return
        self.region = mask.astype(np.uint8) * 255
        x, y, w, h = cv2.boundingRect(self.region)
        self._roi = (max(x - margin, 0), max(y - margin, 0), min(x + w + margin, self.width),
                     min(y + h + margin, self.height))

    def track(self, image: np.ndarray, time: float | None = None) -> None:
        """Follow the points into `image` (H, W) uint8 taken at `time` (s; None: frames are
        evenly spaced); first top up the window that opened on the previous frame."""
        if self._drop is not None:
            self._let_go(self._drop)
        t = float(self._frames + 1) if time is None else float(time)
        if self._prev is not None and self._seed_pending:
            self._seed(self._prev, self._times[-1])
        if self._prev is not None and len(self.pts):
            self._follow(self._prev, image)
        elif self._prev is None:
            self._seed(image, t)
        self._prev = image
        self._frames += 1
        self._times.append(t)

    def close_window(self) -> WindowTracks:
        """The road points of the window that ends at the last tracked frame: those followed
        through it, then (with `partial`) those lost in it after one frame or more, at their
        last position, with the share of the window's time they span. That frame opens the
        next window."""
        starts, ends, tensors = [self.start], [self.pts], [self.tensor]
        origins, taken, retaken = [self.origin], [self.taken], [self.retaken]
        fracs = [np.ones(len(self.pts))]
        times = np.asarray(self._times)
        span = times[-1] - times[0] if len(times) > 1 else 0.0
        for start, end, age, tensor, origin, t, again in self._lost if span > 0 else []:
            starts.append(start)
            ends.append(end)
            tensors.append(tensor)
            fracs.append((times[age] - times[0]) / span)
            origins.append(origin)
            taken.append(t)
            retaken.append(again)
        out = WindowTracks(np.vstack(starts).astype(np.float32),
                           np.vstack(ends).astype(np.float32),
                           np.vstack(tensors).astype(np.float32), np.concatenate(fracs),
                           np.vstack(origins).astype(np.float32), np.concatenate(taken),
                           np.concatenate(retaken))
        self.start = self.pts.copy()
        self.age = np.zeros(len(self.pts), np.int64)
        self._lost = []
        self._times = self._times[-1:]
        self._seed_pending = True
        return out

    def _let_go(self, drop: np.ndarray) -> None:
        """Stop following the points that lie in `drop` (H, W) bool."""
        self._drop = None
        if not len(self.pts):
            return
        self._keep(~drop[grid_index(self.pts, drop.shape)])

    def _keep(self, keep: np.ndarray) -> None:
        """Keep the points `keep` (M,) bool of every per-point array."""
        self.pts, self.start, self.vel = self.pts[keep], self.start[keep], self.vel[keep]
        self.tensor, self.age = self.tensor[keep], self.age[keep]
        self.origin, self.taken = self.origin[keep], self.taken[keep]
        self.retaken = self.retaken[keep]

    def _follow(self, prev: np.ndarray, image: np.ndarray) -> None:
        x0, y0, x1, y1 = self._roi
        off = np.array([x0, y0], np.float32)
        prev, image = prev[y0:y1, x0:x1], image[y0:y1, x0:x1]
        h, w = prev.shape
        predicted, ok = self._predicted()
        if predicted is not None and self.warp:
            at, placed = self._in_warped()
            ok &= placed
            start = np.where(ok[:, None], at, self.pts).astype(np.float32) - off
            guess = np.where(ok[:, None], predicted, self.pts).astype(np.float32) - off
            p1, good = self._search(self._warped(prev, off), image, start, guess)
            good &= ok  # a point the warp cannot place is not looked for
        else:
            moved = self.pts + self.vel
            if predicted is not None:
                moved = np.where(ok[:, None], predicted, moved)
            p1, good = self._search(prev, image, self.pts - off,
                                    moved.astype(np.float32) - off)
            again = ~good & ok
            if self.retry and predicted is not None and again.any():
                # looked for again on the warped frame: near road that stretched too much
                # for the shifted window (most of it at highway speed); the points found
                # keep the plain search's answer
                at, placed = self._in_warped()
                again &= placed
                start = at[again].astype(np.float32) - off
                guess = predicted[again].astype(np.float32) - off
                p1[again], good[again] = self._search(self._warped(prev, off), image, start,
                                                      guess)
        b = self.border
        good = (good
                & (p1[:, 0] >= b) & (p1[:, 0] < w - b) & (p1[:, 1] >= b) & (p1[:, 1] < h - b))
        p1 = p1 + off
        lost_here = ~good & (self.age >= 1)
        if self.partial and lost_here.any():  # as far as they were followed in this window
            self._lost.append((self.start[lost_here], self.pts[lost_here], self.age[lost_here],
                               self.tensor[lost_here], self.origin[lost_here],
                               self.taken[lost_here], self.retaken[lost_here]))
        self.vel = p1 - self.pts
        self.pts = p1.astype(np.float32)
        self._keep(good)
        self.age += 1

    def _in_warped(self) -> tuple[np.ndarray, np.ndarray]:
        """Where each point's patch lies on the warped frame before ((N, 2) px), and whether
        the warp placed it (N,) bool. Without a lens, the prediction itself; through one,
        where the warp's homography of pixels puts the point (its patch moved with it), which
        the point's exact prediction is only near."""
        assert self._warp is not None
        at = _moved(self._warp, self.pts)
        return at, np.isfinite(at).all(axis=1)

    def _warped(self, prev: np.ndarray, off: np.ndarray) -> np.ndarray:
        """The frame before (its part at `off`), moved as the road is predicted to move: each
        point's patch then looks as it will in the next frame (nearer road grows and shears
        from frame to frame, which Lucas-Kanade's shifted window does not model), and only
        the prediction's error is left to find."""
        assert self._warp is not None
        h, w = prev.shape
        shift = np.array([[1, 0, off[0]], [0, 1, off[1]], [0, 0, 1]], np.float64)
        return cv2.warpPerspective(prev, np.linalg.inv(shift) @ self._warp @ shift,
                                   (w, h), flags=cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_REPLICATE)

    def _search(self, src: np.ndarray, image: np.ndarray, start: np.ndarray, guess: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
        """Lucas-Kanade from `start` (N, 2) px in `src` to `image`, searched from `guess`
        (N, 2), with the forward-backward check: positions (N, 2) and whether found (N,)."""
        p0 = np.ascontiguousarray(start, np.float32).reshape(-1, 1, 2)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(src, image, p0,
                                              np.array(guess, np.float32).reshape(-1, 1, 2),
                                              flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **self._lk)
        good = st1.ravel() == 1
        if self.fb_threshold > 0:  # 0: no backward check (half the cost)
            back, st2, _ = cv2.calcOpticalFlowPyrLK(image, src, p1, p0.copy(),
                                                    flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                                                    **self._lk)
            fb = np.linalg.norm((back - p0).reshape(-1, 2), axis=1)
            good &= (st2.ravel() == 1) & (fb < self.fb_threshold)
        return p1.reshape(-1, 2), good

    def _predicted(self) -> tuple[np.ndarray | None, np.ndarray]:
        """Where the prediction puts each point in the next frame ((N, 2) px, or None without
        a prediction), and whether it could (N,) bool: in front of the camera."""
        if self.prediction is None:
            return None, np.zeros(len(self.pts), bool)
        g = self._through(self.prediction, self.pts)
        return g, np.isfinite(g).all(axis=1)

    def _through(self, H: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """(N, 2) px: the pixels `pts` (N, 2) moved by the ideal pixels' homography `H`,
        through the lens when there is one; NaN where the move leaves the camera's front."""
        if self.lens is None:
            return _moved(H, pts)
        return self.lens.distort_points(_moved(H, self.lens.undistort_points(pts)))

    def _seed(self, image: np.ndarray, time: float) -> None:
        self._seed_pending = False
        need = self.max_points - len(self.pts)
        if self.region is None or need <= 0:
            return
        mask = self.region.copy()
        r = int(round(self.min_distance))
        for x, y in self.pts:
            cv2.circle(mask, (int(x), int(y)), r, 0, -1)
        # corners only where the region is: its bounding box (plus the corner window's margin)
        x0, y0, w, h = cv2.boundingRect(mask)
        if w == 0 or h == 0:
            return
        m = 3
        x0, y0 = max(x0 - m, 0), max(y0 - m, 0)
        x1, y1 = min(x0 + w + 2 * m, mask.shape[1]), min(y0 + h + 2 * m, mask.shape[0])
        new = cv2.goodFeaturesToTrack(image[y0:y1, x0:x1], need, self.quality,
                                      self.min_distance, mask=mask[y0:y1, x0:x1], blockSize=5)
        if new is None:
            return
        new = new.reshape(-1, 2).astype(np.float32) + np.array([x0, y0], np.float32)
        self.vel = np.vstack([self.vel, self._neighbour_velocity(new)]).astype(np.float32)
        self.pts = np.vstack([self.pts, new])
        self.start = np.vstack([self.start, new])
        self.age = np.concatenate([self.age, np.zeros(len(new), np.int64)])
        self.origin = np.vstack([self.origin, new])
        self.taken = np.concatenate([self.taken, np.full(len(new), time)])
        self.retaken = np.concatenate([self.retaken, self._spots.take(new, time)])
        self.tensor = np.vstack([self.tensor, structure_tensors(image, new)]).astype(np.float32)

    def _neighbour_velocity(self, new: np.ndarray, k: int = 5) -> np.ndarray:
        """A new point's first prediction: the median motion of its nearest tracked points."""
        if len(self.pts) == 0:
            return np.zeros_like(new)
        d2 = ((new[:, None, :] - self.pts[None]) ** 2).sum(axis=2)
        kk = min(k, len(self.pts))
        nearest = np.argpartition(d2, kk - 1, axis=1)[:, :kk]
        return np.median(self.vel[nearest], axis=1)


def _moved(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(N, 2): the points `pts` (N, 2) moved by the homography `H` (3, 3); NaN where the
    move takes a point behind the camera."""
    q = np.c_[pts, np.ones(len(pts))] @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(q[:, 2:3] > 0, q[:, :2] / q[:, 2:3], np.nan)


def structure_tensors(image: np.ndarray, pts: np.ndarray, half: int = 4) -> np.ndarray:
    """(N, 3) structure tensor (sum gx^2, sum gx gy, sum gy^2, grey levels^2) of the
    (2 half + 1)^2 patch at each point (N, 2) px of `image` (H, W): how much texture the patch
    has in each direction (a point on a straight edge has it across the edge only)."""
    if len(pts) == 0:
        return np.zeros((0, 3), np.float32)
    h, w = image.shape
    xi = np.clip(np.round(pts[:, 0]).astype(int), half + 1, w - half - 2)
    yi = np.clip(np.round(pts[:, 1]).astype(int), half + 1, h - half - 2)
    off = np.arange(-half - 1, half + 2)
    patch = image[(yi[:, None, None] + off[None, :, None]),
                  (xi[:, None, None] + off[None, None, :])].astype(np.float32)
    gx = 0.5 * (patch[:, 1:-1, 2:] - patch[:, 1:-1, :-2])
    gy = 0.5 * (patch[:, 2:, 1:-1] - patch[:, :-2, 1:-1])
    return np.stack([(gx * gx).sum((1, 2)), (gx * gy).sum((1, 2)), (gy * gy).sum((1, 2))],
                    axis=1)


def texture_along(tensors: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(N,) share of each patch's strongest texture that lies along `directions` (N, 2) (unit
    or not): d^T S d / (|d|^2 lambda_max(S)); 1 where the patch can be followed along d as well
    as it can be followed at all, 0 on an edge that runs along d."""
    a, b, c = tensors[:, 0], tensors[:, 1], tensors[:, 2]
    dx, dy = directions[:, 0], directions[:, 1]
    along = a * dx * dx + 2 * b * dx * dy + c * dy * dy
    lam_max = 0.5 * (a + c) + np.sqrt(0.25 * (a - c) ** 2 + b * b)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = along / ((dx * dx + dy * dy) * lam_max)
    return np.where(np.isfinite(r), r, 0.0)
