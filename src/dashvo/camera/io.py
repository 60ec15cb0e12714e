"""Read and write camera files: OpenCV FileStorage YAML/JSON, ROS camera_info YAML, KITTI calib."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from dashvo.camera.model import CameraModel
from dashvo.errors import CameraError


def read_camera(path: str | Path, image_size: tuple[int, int] | None = None) -> CameraModel:
    """Read a camera file of any supported format.

    `image_size` (width, height) is needed for KITTI `calib.txt`, which carries no image size.
    """
    p = Path(path)
    if not p.is_file():
        raise CameraError(f"camera file {p} not found")
    try:
        text = p.read_text(encoding="utf-8", errors="strict")
    except (UnicodeDecodeError, OSError) as exc:
        raise CameraError(f"camera file {p} is not a readable text file") from exc
    if _looks_like_kitti(text):
        return read_kitti_calib(p, image_size)
    if re.search(r"^\s*camera_matrix\s*:", text, re.MULTILINE) and "!!opencv-matrix" not in text:
        return _read_ros_yaml(p, text)
    return _read_filestorage(p)


def _looks_like_kitti(text: str) -> bool:
    rows = [ln.split(":", 1)[-1].split() for ln in text.splitlines() if ln.strip()]
    if not rows or re.search(r"^\s*P[0-3]\s*:", text, re.MULTILINE):
        return bool(rows)
    try:
        return all(len(r) == 12 and all(float(v) is not None for v in r) for r in rows)
    except ValueError:
        return False


def read_kitti_calib(path: str | Path, image_size: tuple[int, int] | None,
                     camera: str = "P0") -> CameraModel:
    """The intrinsics of projection matrix `camera` in a KITTI odometry `calib.txt`."""
    p = Path(path)
    mats = {}
    lines = [ln for ln in p.read_text(encoding="utf-8").splitlines() if ln.strip()]
    for i, line in enumerate(lines):
        # Keyed ("P0: ...") as in the devkit, or bare rows in P0, P1, ... order.
        key, vals = line.split(":", 1) if ":" in line else (f"P{i}", line)
        try:
            mats[key.strip()] = np.array([float(v) for v in vals.split()])
        except ValueError as exc:
            raise CameraError(f"{p}: line {key.strip()!r} has a non-number value") from exc
    if camera not in mats:
        raise CameraError(f"{p}: no {camera} projection matrix")
    if mats[camera].size != 12:
        raise CameraError(f"{p}: {camera} must have 12 values, has {mats[camera].size}")
    if image_size is None:
        raise CameraError(f"{p}: KITTI calibration carries no image size; it must come with frames")
    K = mats[camera].reshape(3, 4)[:, :3]
    return CameraModel(K, image_size[0], image_size[1], np.zeros(5), source=str(p))


def _matrix_node(node: cv2.FileNode) -> np.ndarray | None:
    if node.empty():
        return None
    if node.isMap() and not node.getNode("data").empty():
        data = node.getNode("data")
        return np.array([data.at(i).real() for i in range(data.size())], dtype=np.float64)
    if node.isSeq():
        return np.array([node.at(i).real() for i in range(node.size())], dtype=np.float64)
    m = node.mat()
    return None if m is None else np.asarray(m, dtype=np.float64).ravel()


def _read_filestorage(p: Path) -> CameraModel:
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_FORMAT_AUTO)
    except (cv2.error, SystemError) as exc:  # the binding raises SystemError on parse errors
        raise CameraError(f"camera file {p} is not valid OpenCV YAML/JSON") from exc
    try:
        if not fs.isOpened():
            raise CameraError(f"camera file {p} is not valid OpenCV YAML/JSON")
        K = _matrix_node(fs.getNode("camera_matrix"))
        if K is None:
            K = _matrix_node(fs.getNode("K"))
        dist = _matrix_node(fs.getNode("distortion_coefficients"))
        if dist is None:
            dist = _matrix_node(fs.getNode("D"))
        w, h = fs.getNode("image_width"), fs.getNode("image_height")
        width = int(w.real()) if not w.empty() else 0
        height = int(h.real()) if not h.empty() else 0
        dm = fs.getNode("distortion_model")
        dist_model = dm.string() if not dm.empty() and dm.isString() else ""
    finally:
        fs.release()
    # ROS calls the fisheye model "equidistant"
    model = "fisheye" if dist_model.lower() in ("fisheye", "equidistant") else "pinhole"
    return _build(p, K, dist, width, height, model)


def _read_ros_yaml(p: Path, text: str) -> CameraModel:
    # ROS camera_info YAML is plain YAML that FileStorage reads once it carries the YAML header.
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as tmp:
        tmp.write("%YAML:1.0\n---\n" + re.sub(r"^%YAML.*\n(---\n)?", "", text))
        tmp_path = Path(tmp.name)
    try:
        return _read_filestorage_named(tmp_path, p)
    finally:
        tmp_path.unlink(missing_ok=True)


def _read_filestorage_named(tmp: Path, shown: Path) -> CameraModel:
    try:
        cam = _read_filestorage(tmp)
    except CameraError as exc:
        raise CameraError(str(exc).replace(str(tmp), str(shown))) from None
    cam.source = str(shown)
    return cam


def _build(p: Path, K: np.ndarray | None, dist: np.ndarray | None, width: int,
           height: int, model: str = "pinhole") -> CameraModel:
    if K is None:
        raise CameraError(f"camera file {p} has no camera_matrix")
    if K.size != 9:
        raise CameraError(f"camera file {p}: camera_matrix must have 9 values, has {K.size}")
    if dist is None:
        dist = np.zeros(5)
    if model == "fisheye" and dist.size != 4:
        raise CameraError(f"camera file {p}: a fisheye model has 4 distortion coefficients, "
                          f"not {dist.size}")
    if dist.size not in (0, 4, 5, 8, 12, 14):
        raise CameraError(f"camera file {p}: distortion_coefficients has {dist.size} values "
                          "(OpenCV takes 4, 5, 8, 12 or 14)")
    if width <= 0 or height <= 0:
        raise CameraError(f"camera file {p} has no image_width / image_height")
    return CameraModel(K.reshape(3, 3), width, height, dist if dist.size else np.zeros(5),
                       source=str(p), model=model)


def write_camera(path: str | Path, cam: CameraModel, extra: dict | None = None) -> None:
    """Write `cam` as OpenCV FileStorage YAML (readable by `read_camera` and OpenCV)."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        fs.write("image_width", int(cam.width))
        fs.write("image_height", int(cam.height))
        fs.write("camera_matrix", cam.K)
        fs.write("distortion_coefficients", cam.dist.reshape(-1, 1))
        extra = dict(extra or {})
        if cam.model == "fisheye" or "distortion_model" in extra:
            fs.write("distortion_model", extra.pop("distortion_model", cam.model))
        for key, value in extra.items():
            fs.write(key, value)
    finally:
        fs.release()
