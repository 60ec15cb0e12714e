"""Relative motion between two views from tracked point pairs (METHOD.md stage 5).

OpenCV's convention: x1^T E x0 = 0 for points x0 in view 0 and x1 in view 1, with
X1 = R X0 + t. The camera's own motion, view 1 in view 0's frame, is R_rel = R^T and
c = -R^T t (unit length): that is what `MotionEstimate` returns.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from dashvo.config import MotionConfig
from dashvo.enums import StrEnum
from dashvo.motion.known_rotation import normalised_rays, squared_sampson_known
from dashvo.motion.lmeds import find_essential_lmeds, lmeds_inliers
from dashvo.motion.opencv_lmeds import find_essential_opencv_lmeds
from dashvo.motion.refine import refine_pose
from dashvo.trajectory.poses import rotation_angle_deg

# estimators run by cv2.findEssentialMat itself ("lmeds" is OpenCV's LMedS as
# dashvo.motion.opencv_lmeds computes it, "usac-lmeds" is dashvo.motion.lmeds)
_METHODS = {"ransac": cv2.RANSAC, "magsac": cv2.USAC_MAGSAC}


class MotionStatus(StrEnum):
    """What became of one window's motion estimate."""

    OK = "ok"
    STILL = "still"  # too little parallax
    SIDEWAYS = "sideways"  # translation zeroed
    FEW = "few"  # too few points
    FAILED = "failed"  # no essential matrix
    REJECTED = "rejected"  # implausible rotation
    ROTATION = "rotation"  # a known rotation (gyro prior) with too little parallax left

    @property
    def moved(self) -> bool:
        return self in (MotionStatus.OK, MotionStatus.SIDEWAYS, MotionStatus.ROTATION)

    @property
    def lost(self) -> bool:
        """No estimate at all (as opposed to standing still or sideways)."""
        return self in (MotionStatus.FEW, MotionStatus.FAILED, MotionStatus.REJECTED)


class RotationSource(StrEnum):
    """Where a window's rotation came from: the essential matrix (VO), the gyro prior
    (PRIOR), or both averaged (FUSED; dashvo.motion.prior_motion)."""

    VO = "vo"
    PRIOR = "prior"
    FUSED = "fused"


@dataclass
class MotionEstimate:
    """Camera motion from view 0 to view 1: rotation R (3, 3) (view 1 -> view 0 frame) and unit
    direction `direction` (3,) of the camera centre's move in view 0's frame (zero when held).

    status: see MotionStatus; source: where R came from; vo_rotation (3, 3): the essential
    matrix's own rotation when a prior was used (None when there was none); solved_with
    (3, 3): the rotation `direction` belongs to when it is not R (the essential matrix's,
    when the prior only turns the trajectory: `imu.use = "orientation"`); continued: the
    answer was solved again from the motion of the windows before (MotionConfig).
    """

    R: np.ndarray
    direction: np.ndarray
    status: MotionStatus
    n_points: int = 0
    inlier_ratio: float | None = None
    source: RotationSource = RotationSource.VO
    vo_rotation: np.ndarray | None = None
    solved_with: np.ndarray | None = None
    continued: bool = False  # solved from the windows' motion before (`_continue_from`)

    @property
    def geometry_rotation(self) -> np.ndarray:
        """The rotation (3, 3) that goes with `direction` in the window's own geometry."""
        return self.R if self.solved_with is None else self.solved_with

    @property
    def moved(self) -> bool:
        return self.status.moved


def hold(status: MotionStatus, n: int = 0, ratio: float | None = None) -> MotionEstimate:
    """No motion: the pose holds."""
    return MotionEstimate(np.eye(3), np.zeros(3), status, n, ratio)


def choose_heuristic(R1: np.ndarray, R2: np.ndarray, t: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The paper's choice among decomposeEssentialMat's four (R, ±t) candidates: the smaller
    rotation, then the translation that moves the camera forward (+z)."""
    R = R1 if rotation_angle_deg(R1) <= rotation_angle_deg(R2) else R2
    c = -R.T @ t.ravel()
    if c[2] < 0:
        c = -c
    return R, c


def spread_mask(pts: np.ndarray, per_bucket: int) -> np.ndarray:
    """Mask (N,) keeping at most `per_bucket` of the points (N, 2) in each square bucket.

    The bucket's side is the spacing N points would have if spread evenly over their bounding
    box, sqrt(area / N): where features are no denser than that nothing is dropped, a dense
    cluster keeps only `per_bucket` points per bucket (the first ones in input order)."""
    n = len(pts)
    if n == 0:
        return np.zeros(0, bool)
    lo = pts.min(axis=0)
    span = np.maximum(pts.max(axis=0) - lo, 1.0)
    side = max(float(np.sqrt(span[0] * span[1] / n)), 1.0)
    ij = ((pts - lo) // side).astype(np.int64)
    key = ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1]
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    starts = np.r_[0, np.flatnonzero(np.diff(sorted_key)) + 1]
    rank = np.arange(n) - np.repeat(starts, np.diff(np.r_[starts, n]))
    keep = np.zeros(n, bool)
    keep[order[rank < per_bucket]] = True
    return keep


def spread_points(p0: np.ndarray, p1: np.ndarray, cfg: MotionConfig
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The correspondences (M, 2) the robust fit sees: with `spread = "bucket"` at most
    `bucket_max` per bucket (a dense cluster must not outvote the scene, MotionConfig), all
    of them otherwise or when too few would be left."""
    if cfg.spread == "bucket":
        keep = spread_mask(p0, cfg.bucket_max)
        if keep.sum() >= max(cfg.min_features, 5):
            return p0[keep], p1[keep]
    return p0, p1


def _essential(p0: np.ndarray, p1: np.ndarray, K: np.ndarray, cfg: MotionConfig
               ) -> tuple[np.ndarray, np.ndarray] | None:
    """The essential matrix (3, 3) of (N, 2) pixel positions and its inlier mask (N,) bool,
    by the configured estimator; None when there is none."""
    try:
        if cfg.estimator == "usac-lmeds":
            E, inl = find_essential_lmeds(p0, p1, K, cfg.lmeds_hypotheses, cfg.confidence,
                                          cfg.seed)
        else:
            # OpenCV draws its samples from a generator of its own, seeded the same every
            # call: another seed gives it the points in another order, hence other samples
            order = (np.arange(len(p0)) if cfg.seed == 0
                     else np.random.default_rng(cfg.seed).permutation(len(p0)))
            inl = np.ones(len(p0), bool)
            if cfg.estimator == "lmeds":
                found = find_essential_opencv_lmeds(p0[order], p1[order], K, cfg.confidence)
                if found is None:
                    return None
                E, mask_in_order = found
                inl[order] = mask_in_order
            else:
                E, mask = cv2.findEssentialMat(p0[order], p1[order], K,
                                               method=_METHODS[cfg.estimator],
                                               prob=cfg.confidence,
                                               threshold=cfg.ransac_threshold)
                if E is None or E.shape[0] < 3:
                    return None
                E = E[:3]
                if mask is not None:
                    inl[order] = mask.ravel().astype(bool)
    except cv2.error:  # the five-point solver asserts on degenerate samples (solvePoly)
        return None
    return (E, inl) if E is not None else None


def _select_pose(E: np.ndarray, q0: np.ndarray, q1: np.ndarray, K: np.ndarray,
                 cfg: MotionConfig) -> tuple[np.ndarray, np.ndarray]:
    """The pose (R (3, 3) view 0 -> view 1, camera centre c (3,) in view 0's frame, not
    normalised) of essential matrix `E` over its inliers `q0`, `q1` (M, 2) px: by the
    driving heuristics or cheirality, refined when configured."""
    if cfg.selection == "cheirality":
        _, R, t, _ = cv2.recoverPose(E, q0, q1, K)
    else:
        R1, R2, t = cv2.decomposeEssentialMat(E)
        R, c = choose_heuristic(R1, R2, t)
        t = -R @ c
    if cfg.refine and len(q0) >= 6:
        R, t = refine_pose(R, t, q0, q1, K)
    c = -R.T @ np.ravel(t)
    if cfg.selection == "heuristic":
        c = c if c[2] >= 0 else -c
        if cfg.allow_reverse:
            # The heuristic cannot tell reversing from driving forward: cheirality decides.
            _, Rc, tc, _ = cv2.recoverPose(E, q0, q1, K)
            if (-Rc.T @ tc.ravel())[2] < 0:
                c = -c
    return R, c


@dataclass(frozen=True)
class MotionContext:
    """What the windows before say of the next one's motion: the last measured rotation `R`
    (3, 3) (view 1 -> view 0, as `MotionEstimate.R`) and the recent direction of travel
    `direction` (3,) unit, in the camera's frame (a camera fixed to a vehicle sees it stay
    put)."""

    R: np.ndarray
    direction: np.ndarray


def _refined_from(R0: np.ndarray, c0: np.ndarray, p0: np.ndarray, p1: np.ndarray,
                  x0: np.ndarray, x1: np.ndarray, K: np.ndarray, min_points: int,
                  rounds: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The pose refined from (R0 view 0 -> view 1, centre c0) over the points (M, 2) px it
    fits (within 2 px, or twice its median), `rounds` times with the points the last round's
    pose fits, and all points' squared Sampson errors (M,) under it; None when fewer than
    `min_points` fit."""
    R, c = R0, c0
    f2 = K[0, 0] ** 2
    err = squared_sampson_known(x0, x1, R.T, c)
    for _ in range(rounds):
        near = err * f2 <= max(4.0, 4.0 * float(np.median(err)) * f2)
        if near.sum() < min_points:
            return None
        R, t = refine_pose(R, -R @ c, p0[near], p1[near], K)
        c = -R.T @ np.ravel(t)
        err = squared_sampson_known(x0, x1, R.T, c)
    return R, c, err


def _continue_from(context: MotionContext, R: np.ndarray, c: np.ndarray, p0: np.ndarray,
                   p1: np.ndarray, K: np.ndarray, cfg: MotionConfig
                   ) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Where the answer (R view 0 -> view 1, centre c) jumps away from the motion the
    windows before had (`context`): the pose refined from that motion, and from the answer's
    rotation with that direction of travel (the rotation and a sideways move trade against
    each other), over the points (M, 2) px each fits. Of those that explain all points nearly
    as well as the answer (median squared Sampson error within `cfg.continuity_error_ratio`
    times the answer's) or within `cfg.continuity_fit_px`, the one nearest the context's
    rotation, with its inlier ratio; None when neither does (see MotionConfig)."""
    if cfg.continuity_error_ratio <= 0:
        return None
    R_prev, c_prev = context.R.T, np.asarray(context.direction, dtype=np.float64)
    swing = float(np.degrees(np.arccos(np.clip(
        c @ c_prev / (np.linalg.norm(c) * np.linalg.norm(c_prev) + 1e-12), -1.0, 1.0))))
    if (rotation_angle_deg(R @ R_prev.T) <= cfg.continuity_rotation_deg
            and swing <= cfg.continuity_direction_deg):
        return None
    x0, x1 = normalised_rays(p0, K), normalised_rays(p1, K)
    answer = float(np.median(squared_sampson_known(x0, x1, R.T, c)))
    limit = max(cfg.continuity_error_ratio * answer, cfg.continuity_fit_px ** 2 / K[0, 0] ** 2)
    fits = [f for f in (_refined_from(R0, c_prev, p0, p1, x0, x1, K, max(cfg.min_features, 6))
                        for R0 in (R_prev, R))
            if f is not None and float(np.median(f[2])) <= limit]
    if not fits:
        return None
    # where the points cannot tell the fits apart, the one that turns least away from the
    # windows before
    R_new, c_new, err = min(fits, key=lambda f: rotation_angle_deg(f[0] @ R_prev.T))
    return R_new, c_new, float(lmeds_inliers(err).mean())


def estimate_motion(pts0: np.ndarray, pts1: np.ndarray, K: np.ndarray, cfg: MotionConfig,
                    context: MotionContext | None = None) -> MotionEstimate:
    """Motion between views from (N, 2) pixel positions of the same features (undistorted).
    `context`: the motion of the windows before (continuity, see MotionConfig)."""
    n = len(pts0)
    if n < max(cfg.min_features, 5):
        return hold(MotionStatus.FEW, n)
    p0 = np.ascontiguousarray(pts0, dtype=np.float64).reshape(-1, 2)
    p1 = np.ascontiguousarray(pts1, dtype=np.float64).reshape(-1, 2)
    if np.median(np.linalg.norm(p1 - p0, axis=1)) < cfg.min_parallax:
        return hold(MotionStatus.STILL, n)
    p0, p1 = spread_points(p0, p1, cfg)
    found = _essential(p0, p1, K, cfg)
    if found is None:
        return hold(MotionStatus.FAILED, n)
    E, inl = found
    ratio = float(inl.mean())
    R, c = _select_pose(E, p0[inl], p1[inl], K, cfg)
    continued = False
    if context is not None:
        again = _continue_from(context, R, c, p0, p1, K, cfg)
        if again is not None:
            (R, c, ratio), continued = again, True
            if cfg.selection == "heuristic" and c[2] < 0 and not cfg.allow_reverse:
                c = -c
    if rotation_angle_deg(R) > cfg.max_rotation_deg:
        return hold(MotionStatus.REJECTED, n, ratio)
    c = c / (np.linalg.norm(c) + 1e-12)
    status = MotionStatus.OK
    if abs(c[0]) > cfg.sideways_ratio * abs(c[2]):
        c = np.zeros(3)
        status = MotionStatus.SIDEWAYS
    return MotionEstimate(R.T.copy(), c, status, n, ratio, continued=continued)
