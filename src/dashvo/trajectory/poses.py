"""Rigid-body helpers on NumPy arrays: rotations, quaternions, 4x4 poses, headings, paths.

Poses are camera-to-world `T_wc` (4x4); quaternions are (qx, qy, qz, qw) as in TUM files;
camera frame x right, y down, z forward (OpenCV). Each concept has one function here:
quaternion -> matrix (`quat_to_rot`), rotation interpolation (`slerp`, `interpolate_pose`,
`interpolate_rotations`), heading (`yaw_deg`, `yaw_track_deg`), distance along a path
(`path_distances`, `path_length`).
"""

from __future__ import annotations

import math

import numpy as np

# Rotation interpolation is written here rather than taken from scipy.spatial.transform: the
# interpolation runs on every frame of a run, and importing scipy.spatial (with scipy.linalg
# and scipy.sparse behind it) costs a run about 12 MB of resident memory, which matters at 4K.


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 pose from rotation (3, 3) and translation (3,)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.ravel(t)
    return T


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of the rotation (3, 3) in degrees, in [0, 180]."""
    c = (np.trace(R) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def rot_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) -> unit quaternion (qx, qy, qz, qw) with qw >= 0."""
    return rots_to_quats(R)[0]


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Quaternion(s) (..., 4) as (qx, qy, qz, qw), any length -> rotation matrices (..., 3, 3).

    One quaternion (4,) gives one (3, 3); (N, 4) gives (N, 3, 3). GoPro's (w, x, y, z) order
    is `quat_to_rot(q[..., [1, 2, 3, 0]])`. A zero or non-finite quaternion gives NaNs.
    """
    q = np.asarray(q, dtype=np.float64)
    norm = np.linalg.norm(q) if q.ndim == 1 else np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q / norm, -1, 0)
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def rotvec_to_rot(v: np.ndarray) -> np.ndarray:
    """Axis-angle vector (3,) radians -> rotation matrix (Rodrigues)."""
    theta = float(np.linalg.norm(v))
    if theta < 1e-12:
        return np.eye(3)
    k = np.asarray(v, dtype=np.float64) / theta
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * Kx + (1 - math.cos(theta)) * Kx @ Kx


def rot_to_rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> axis-angle vector (3,) radians."""
    angle = math.radians(rotation_angle_deg(R))
    if angle < 1e-12:
        return np.zeros(3)
    if abs(angle - math.pi) < 1e-6:
        # axis from the symmetric part
        M = (R + np.eye(3)) / 2
        axis = M[:, int(np.argmax(np.diag(M)))]
        return axis / np.linalg.norm(axis) * angle
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return w / (2 * math.sin(angle)) * angle


def rots_to_quats(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) (or one, (3, 3)) -> unit quaternions (N, 4) (qx, qy, qz,
    qw), qw >= 0; each from the largest of its four candidate components (Shepperd's
    method)."""
    m = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    d0, d1, d2 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    tr = d0 + d1 + d2
    # 4 |q_i|^2 for i = x, y, z, w
    cand = np.stack([1 + d0 - d1 - d2, 1 - d0 + d1 - d2, 1 - d0 - d1 + d2, 1 + tr], axis=1)
    k = np.argmax(cand, axis=1)
    s = 2.0 * np.sqrt(np.maximum(cand[np.arange(len(m)), k], 1e-300))
    a, b, c = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    p, q, r = m[:, 0, 1] + m[:, 1, 0], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1]
    quats = np.stack([
        np.stack([0.25 * s, p / s, q / s, a / s], axis=1),
        np.stack([p / s, 0.25 * s, r / s, b / s], axis=1),
        np.stack([q / s, r / s, 0.25 * s, c / s], axis=1),
        np.stack([a / s, b / s, c / s, 0.25 * s], axis=1),
    ], axis=1)[np.arange(len(m)), k]
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    return np.where(quats[:, 3:4] < 0, -quats, quats)


def _quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton products (..., 4) of quaternions (x, y, z, w)."""
    px, py, pz, pw = np.moveaxis(p, -1, 0)
    qx, qy, qz, qw = np.moveaxis(q, -1, 0)
    return np.stack([pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx,
                     pw * qz + px * qy - py * qx + pz * qw,
                     pw * qw - px * qx - py * qy - pz * qz], axis=-1)


def _slerp_quats(q0: np.ndarray, q1: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Rotations (K, 3, 3) a fraction a (K,) of the way from unit quaternions q0 to q1
    (K, 4) along the shorter geodesic: q0 * exp(a log(q0^-1 q1))."""
    conj = q0 * np.array([-1.0, -1.0, -1.0, 1.0])
    rel = _quat_mul(conj, q1)
    rel = np.where(rel[:, 3:4] < 0, -rel, rel)
    v = rel[:, :3]
    sin_half = np.linalg.norm(v, axis=1)
    half = np.arctan2(sin_half, rel[:, 3])
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = np.where(sin_half[:, None] > 1e-15, v / sin_half[:, None], 0.0)
    step = np.concatenate([axis * np.sin(a * half)[:, None], np.cos(a * half)[:, None]], axis=1)
    return quat_to_rot(_quat_mul(q0, step))


def slerp(R0: np.ndarray, R1: np.ndarray, a: float) -> np.ndarray:
    """Rotation (3, 3) a fraction `a` (0..1) of the way from R0 to R1 along the geodesic."""
    q = rots_to_quats(np.stack([R0, R1]))
    return _slerp_quats(q[:1], q[1:], np.array([float(a)]))[0]


def interpolate_pose(T0: np.ndarray, T1: np.ndarray, a: float) -> np.ndarray:
    """Pose (4, 4) a fraction `a` of the way from T0 to T1 (slerp rotation, linear
    translation)."""
    R = slerp(T0[:3, :3], T1[:3, :3], a)
    return make_pose(R, (1 - a) * T0[:3, 3] + a * T1[:3, 3])


def interpolate_rotations(t: np.ndarray, R: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    """Rotations (M, 3, 3) at increasing times t (M,) s -> (K, 3, 3) at `t_new` (K,) s by
    spherical linear interpolation between the neighbouring samples,
    clamped to the first and last sample; of samples at the same time the last counts."""
    t = np.asarray(t, float)
    R = np.asarray(R, float)
    tn = np.clip(np.asarray(t_new, float), t[0], t[-1])
    if len(t) == 1:
        return np.repeat(R[:1], len(tn), axis=0)
    keep = np.append(np.diff(t) > 0, True)  # the last of each run of equal times
    if keep.sum() == 1:
        return np.repeat(R[keep], len(tn), axis=0)
    t, q = t[keep], rots_to_quats(R[keep])
    i = np.clip(np.searchsorted(t, tn, side="right") - 1, 0, len(t) - 2)
    a = (tn - t[i]) / (t[i + 1] - t[i])
    return _slerp_quats(q[i], q[i + 1], a)


def yaw_deg(R: np.ndarray) -> float:
    """Heading (deg, in [-180, 180]) of one camera-to-world rotation (3, 3) about the world's
    vertical (-y): the angle of the optical axis in the x-z plane, positive turning right
    (toward +x). `yaw_track_deg` is the same for a sequence."""
    z = R[:, 2]
    return math.degrees(math.atan2(z[0], z[2]))


def yaw_track_deg(R: np.ndarray) -> np.ndarray:
    """Headings (K,) deg of camera-to-world rotations (K, 3, 3), as `yaw_deg` but unwrapped
    along the sequence (a turn past 180 degrees goes on to 181, not -179)."""
    z = np.asarray(R)[:, :, 2]
    return np.degrees(np.unwrap(np.arctan2(z[:, 0], z[:, 2])))


def path_distances(points: np.ndarray) -> np.ndarray:
    """(N, D) positions -> (N,) distance travelled along the polyline from the first point
    (unit of the positions; [0] for one point)."""
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def path_length(points: np.ndarray) -> float:
    """Length of the polyline through (N, D) positions, in their unit (0 for fewer than two):
    the last of `path_distances`. For poses (N, 4, 4) or (N, 3, 4), pass `poses[:, :3, 3]`.

    >>> path_length(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 5.0]]))
    6.0
    """
    p = np.asarray(points, dtype=np.float64)
    return float(path_distances(p)[-1]) if len(p) > 1 else 0.0
