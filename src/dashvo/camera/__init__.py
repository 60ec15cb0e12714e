"""Camera model (pinhole + OpenCV distortion), camera files, calibration."""

from dashvo.camera.model import CameraModel

__all__ = ["CameraModel"]
