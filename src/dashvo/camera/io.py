"""Read and write camera files: OpenCV FileStorage YAML/JSON, ROS camera_info YAML, KITTI calib."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from dashvo.camera.model import CameraModel
from dashvo.errors import CameraError
from dashvo.validate import Range, check_finite, check_number

IMAGE_SIDE = Range(1, 65536, integer=True)  # pixels
FOCAL_PER_SIDE = Range(0.05, 100)  # focal length / larger image side: 0.05 ~ 170 deg, 100 ~ 0.6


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
    return _read_document(p, text)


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
    try:
        lines = [ln for ln in p.read_text(encoding="utf-8").splitlines() if ln.strip()]
    except (UnicodeDecodeError, OSError) as exc:
        raise CameraError(f"{p} is not a readable KITTI calib.txt (not text)") from exc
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
    check_intrinsics(str(p), K, np.zeros(5), image_size[0], image_size[1])
    return CameraModel(K, image_size[0], image_size[1], np.zeros(5), source=str(p))


def _parse_document(p: Path, text: str) -> dict:
    """The top-level map of an OpenCV FileStorage YAML/JSON or ROS camera_info YAML file.

    Parsed with PyYAML (JSON with the json module), not cv2.FileStorage: OpenCV's YAML parser
    never returns on some malformed files (found by fuzzing: the 11 bytes ' t:]\n.0--\n')."""
    import json

    import yaml

    class Loader(yaml.SafeLoader):
        pass

    # numbers as OpenCV writes and reads them: YAML 1.1 (PyYAML) takes "1e12" for a string
    Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)(?:[eE][-+]?[0-9]+)?$"
                   r"|^[-+]?\.(?:inf|Inf|INF)$|^\.(?:nan|NaN|NAN)$"), list("-+0123456789."))
    # "!!opencv-matrix" (rows, cols, dt, data) is a plain map for what is read here
    Loader.add_multi_constructor("tag:yaml.org,2002:opencv",
                                 lambda loader, _suffix, node: loader.construct_mapping(node))
    try:
        if text.lstrip().startswith("{"):
            data = json.loads(text)
        else:  # OpenCV's "%YAML:1.0" header is not a YAML directive
            body = re.sub(r"\A\s*%YAML[^\n]*\n", "", text)
            # OpenCV writes an apostrophe in a double-quoted string as \', which YAML has not
            # (a file path such as "Bob's drive.mp4" beside the intrinsics)
            data = yaml.load(body.replace("\\'", "'"), Loader=Loader)
    except (yaml.YAMLError, ValueError, RecursionError) as exc:
        raise CameraError(f"camera file {p} is not valid YAML/JSON") from exc
    if not isinstance(data, dict):
        raise CameraError(f"camera file {p} is not a YAML/JSON map of camera entries")
    return data


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _matrix(p: Path, doc: dict, *names: str) -> np.ndarray | None:
    """The first of `names` present: a list of numbers, or a map with its `data` list."""
    name = next((n for n in names if doc.get(n) is not None), None)
    if name is None:
        return None
    v = doc[name]
    if isinstance(v, dict):
        if "data" not in v:
            raise CameraError(f"camera file {p}: {name} has no data")
        v = v["data"]
    if not isinstance(v, list) or any(isinstance(x, list) for x in v):
        if isinstance(v, list) and all(isinstance(r, list) for r in v):
            v = [x for r in v for x in r]  # rows of a nested list
        else:
            raise CameraError(f"camera file {p}: {name} must be a matrix (a list of numbers, or "
                              "a map with rows, cols and data)")
    if not all(_is_number(x) for x in v):
        raise CameraError(f"camera file {p}: {name} holds a value that is not a number")
    return np.array(v, dtype=np.float64)


def _size(p: Path, doc: dict, name: str) -> int:
    """An image size entry: 0 when absent, else a whole number of pixels in range."""
    v = doc.get(name)
    if v is None:
        return 0
    if not _is_number(v):
        raise CameraError(f"camera file {p}: {name} must be a number of pixels, not {v!r}")
    return int(check_number(f"camera file {p}: {name}", v, IMAGE_SIDE, CameraError))


def _read_document(p: Path, text: str) -> CameraModel:
    doc = _parse_document(p, text)
    K = _matrix(p, doc, "camera_matrix", "K", "k")
    dist = _matrix(p, doc, "distortion_coefficients", "D", "d")
    width, height = _size(p, doc, "image_width"), _size(p, doc, "image_height")
    dm = doc.get("distortion_model")
    dist_model = dm if isinstance(dm, str) else ""
    # ROS calls the fisheye model "equidistant"
    model = "fisheye" if dist_model.lower() in ("fisheye", "equidistant") else "pinhole"
    return _build(p, K, dist, width, height, model)


def distortion_model(path: str | Path) -> str:
    """The `distortion_model` entry of a YAML/JSON camera file, or ''."""
    p = Path(path)
    try:
        dm = _parse_document(p, p.read_text(encoding="utf-8")).get("distortion_model")
    except (CameraError, OSError, UnicodeDecodeError):
        return ""
    return dm if isinstance(dm, str) else ""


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
    check_intrinsics(str(p), K.reshape(3, 3), dist, width, height)
    return CameraModel(K.reshape(3, 3), width, height, dist if dist.size else np.zeros(5),
                       source=str(p), model=model)


def check_intrinsics(name: str, K: np.ndarray, dist: np.ndarray, width: int,
                     height: int) -> None:
    """Finite intrinsics that a real camera can have for `width` x `height` images."""
    check_finite(f"{name}: camera_matrix", K, CameraError)
    check_finite(f"{name}: distortion_coefficients", dist, CameraError)
    side = max(width, height)
    for label, f in (("fx", K[0, 0]), ("fy", K[1, 1])):
        check_number(f"{name}: {label} / image size ({f:g} px / {side} px)", f / side,
                     FOCAL_PER_SIDE, CameraError)
    for label, c, n in (("cx", K[0, 2], width), ("cy", K[1, 2], height)):
        check_number(f"{name}: {label} ({c:g} px, image {n} px)", c, Range(-n, 2 * n),
                     CameraError)
    if np.any(np.abs(dist) > 1e4):
        raise CameraError(f"{name}: distortion coefficients beyond +-1e4 are not a lens")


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
