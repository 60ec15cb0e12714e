"""The camera's IMU read in camera axes: gyro rates, integrated gyro, GoPro's own orientation.

GoPro gyro axes. GYRO samples come in the order named by ORIN (HERO8+: "ZXY"; after MTRX on
HERO6/MAX: ORIO "ZXY"), older cameras say it in STNM ("Gyroscope (z,x,y)"); lowercase marks
an inverted axis. `gyro_to_camera` reorders them to GoPro's body axes (X, Y, Z) and maps
those to the OpenCV camera frame with GOPRO_TO_CAMERA: camera x = -X, y = -Z, z = -Y.
Determined on max-heromode.mp4 (docs/telemetry.md): the accelerometer reads +g on Z with
the camera upright (so y down = -Z); the conjugated CORI quaternions, read in these camera
axes, equal the integrated gyro to 0.23 deg per 4 frames (the signal is 1.4 deg), GRAV then
points along +y; and the signs of the clip's net pitch, yaw and roll agree with the VO's.
The footage is electronically stabilised: the image turns far less than the body (clip
total 40 deg vs 113 deg), so compare VO with the image orientation (CORI x IORI,
`imu_orientation(tel, "image")`), not with the raw gyro, whenever IORI is present.

The comparison with a VO run is `dashvo.evaluation.imu.gyro_heading_check`.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from dashvo.errors import InputError
from dashvo.telemetry.streams import Stream, Telemetry
from dashvo.trajectory.poses import quat_to_rot, rot_to_rotvec, rotvec_to_rot

# rows: camera x (right), y (down), z (forward) in GoPro body axes X, Y, Z
GOPRO_TO_CAMERA = np.array([[-1.0, 0.0, 0.0],
                            [0.0, 0.0, -1.0],
                            [0.0, -1.0, 0.0]])

# ("orientation", t (M,) s, R (M, 3, 3) camera-to-world in camera axes), see imu_orientation
Orientation = tuple[str, np.ndarray, np.ndarray]


def axis_matrix(order: str) -> np.ndarray:
    """GPMF axis-order string (e.g. 'ZXY', 'XzY'; lowercase = inverted) -> (3, 3) M with
    body (X, Y, Z) = M @ sample."""
    order = order.strip()
    if len(order) != 3 or sorted(order.upper()) != ["X", "Y", "Z"]:
        raise InputError(f"axis order {order!r} is not a permutation of XYZ")
    M = np.zeros((3, 3))
    for col, ch in enumerate(order):
        M["XYZ".index(ch.upper()), col] = 1.0 if ch.isupper() else -1.0
    return M


def gyro_axis_order(stream: Stream) -> str:
    """Axis order of a GYRO stream: ORIN/ORIO (after MTRX), else from STNM '(z,x,y)', else
    'ZXY' (HERO5's documented order)."""
    orin = getattr(stream, "orin", None)
    if orin:
        return str(orin)
    name = getattr(stream, "name", "") or ""
    if "(" in name and ")" in name:
        inner = name[name.index("(") + 1:name.index(")")].replace(" ", "").split(",")
        if len(inner) == 3 and all(len(a.lstrip("-")) == 1 for a in inner):
            return "".join(a[-1].lower() if a.startswith("-") else a[-1].upper() for a in inner)
    return "ZXY"


def gyro_to_camera(values: np.ndarray, order: str = "ZXY",
                   body_to_camera: np.ndarray = GOPRO_TO_CAMERA) -> np.ndarray:
    """GYRO samples (M, 3) in `order` -> angular velocity (M, 3) in camera axes (x right,
    y down, z forward)."""
    return np.asarray(values, float) @ (body_to_camera @ axis_matrix(order)).T


def sample_edges(t: np.ndarray) -> np.ndarray:
    """(M + 1,) s for sample times t (M,): each sample's rate holds from the midpoint with
    its predecessor to the midpoint with its successor (the first and last to their own
    time)."""
    t = np.asarray(t, float)
    return np.concatenate([[t[0]], (t[1:] + t[:-1]) / 2, [t[-1]]])


def rate_integral(t: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(edges (M + 1,) s, cumulative integral (M + 1, 3) rad at the edges) of body rates
    omega (M, 3) rad/s sampled at t (M,), each holding over its span of `sample_edges`."""
    edges = sample_edges(t)
    w = np.asarray(omega, float)
    return edges, np.vstack([np.zeros(3), np.cumsum(w * np.diff(edges)[:, None], axis=0)])


def integrate_gyro(t: np.ndarray, omega: np.ndarray, t_frames: np.ndarray) -> np.ndarray:
    """Orientation (K, 3, 3) at increasing `t_frames` relative to the first, from body rates
    (M, 3) rad/s sampled at times `t` (M,). Each sample's rate holds from the midpoint with
    its predecessor to the midpoint with its successor; within one frame interval the rate
    integral is taken as one rotation vector (exact to first order in the rotation per
    frame), and frames are chained: R(k+1) = R(k) exp([rv_k]x)."""
    t = np.asarray(t, float)
    tf = np.clip(np.asarray(t_frames, float), t[0], t[-1])
    edges, cum = rate_integral(t, omega)
    at = np.column_stack([np.interp(tf, edges, cum[:, d]) for d in range(3)])
    out = np.empty((len(tf), 3, 3))
    R = np.eye(3)
    out[0] = R
    for k, rv in enumerate(np.diff(at, axis=0), start=1):
        R = R @ rotvec_to_rot(rv)
        out[k] = R
    return out


def imu_orientation(tel: Telemetry, kind: str = "image") -> Orientation:
    """The camera's orientation from GoPro's own fusion, as ("orientation", t (M,), R (M,3,3))
    camera-to-world in camera axes relative to the first sample, for `gyro_heading_check`.

    kind "image": CORI x IORI, the orientation of the stabilised image (falls back to CORI
    when there is no IORI); "camera": CORI, the camera body. CORI/IORI quaternions (w, x, y,
    z) are conjugated (they rotate world into camera) and read in camera axes, see above.
    """
    c = tel.streams.get("CORI")
    if c is None or c.values is None or not len(c.values):
        raise InputError(f"{tel.source}: no CORI (camera orientation) stream")
    Q = np.array([quat_to_rot(q) for q in c.values[:, [1, 2, 3, 0]]])
    i = tel.streams.get("IORI")
    if kind == "image" and i is not None and i.values is not None and len(i.values) == len(Q):
        Q = Q @ np.array([quat_to_rot(q) for q in i.values[:, [1, 2, 3, 0]]])
    elif kind not in ("image", "camera"):
        raise InputError(f"orientation kind must be 'image' or 'camera', not {kind!r}")
    R = np.transpose(Q, (0, 2, 1))
    R = np.einsum("ji,kjl->kil", R[0], R)
    return "orientation", np.asarray(c.times, float), R


def fit_axis_mapping(rv_camera: np.ndarray, rv_body: np.ndarray) -> tuple[np.ndarray, float]:
    """Best signed axis permutation P (det +1) with rv_camera ~ P @ rv_body, for (K, 3)
    rotation vectors of the same intervals; returns (P, mean residual angle deg)."""
    best, best_cost = np.eye(3), np.inf
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            P = np.zeros((3, 3))
            for r, (c, s) in enumerate(zip(perm, signs)):
                P[r, c] = s
            if np.linalg.det(P) < 0:
                continue
            cost = float(np.linalg.norm(rv_camera - rv_body @ P.T, axis=1).mean())
            if cost < best_cost:
                best, best_cost = P, cost
    return best, math.degrees(best_cost)


def relative_rotvecs(R: np.ndarray, step: int = 1) -> np.ndarray:
    """Rotation vectors (K, 3) of R[k]^T R[k+step] for rotations (N, 3, 3)."""
    return np.array([rot_to_rotvec(R[k].T @ R[k + step]) for k in range(len(R) - step)])
