"""dashvo: monocular visual odometry for dashcam, GoPro and robot footage."""

__version__ = "0.1.0"
