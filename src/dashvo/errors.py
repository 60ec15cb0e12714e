"""One exception family: the CLI turns any DashvoError into a one-line message and exit code 2."""


class DashvoError(Exception):
    """Base of every error dashvo reports to a user."""


class InputError(DashvoError):
    """A video, image folder or sequence cannot be opened or decoded."""


class CameraError(DashvoError):
    """A camera file is missing, malformed, or does not match the frames."""


class ConfigError(DashvoError):
    """A configuration file or option is invalid."""


class TrackingError(DashvoError):
    """The footage gives the pipeline nothing to work with (blank frames, too few frames)."""


class OutputError(DashvoError):
    """An output location cannot be used (exists and not empty, not writable)."""


class FormatError(DashvoError):
    """A trajectory, telemetry or GPS file is not in a format dashvo can read."""
