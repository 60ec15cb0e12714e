"""The checks every number, rotation and time series passes where it enters dashvo.

One place for "finite and in range": command-line flags (as argparse types), the configuration
tree (`check_config`, driven by the table `CONFIG_RANGES`), camera files, trajectory, GPS and
frame-time files. A failed check is one line naming the value and the accepted range.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from dashvo.errors import ConfigError, DashvoError, FormatError

if TYPE_CHECKING:
    import numpy as np


@dataclass(frozen=True)
class Range:
    """An interval of accepted values; `integer` asks for a whole number."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False

    def __contains__(self, v: float) -> bool:
        if not math.isfinite(v):
            return False
        above = v > self.lo if self.lo_open else v >= self.lo
        below = v < self.hi if self.hi_open else v <= self.hi
        return above and below

    def describe(self) -> str:
        kind = "an integer" if self.integer else "a finite number"
        if self.lo == -math.inf and self.hi == math.inf:
            return kind
        lo = "(" if self.lo_open or self.lo == -math.inf else "["
        hi = ")" if self.hi_open or self.hi == math.inf else "]"
        return f"{kind} in {lo}{_num(self.lo)}, {_num(self.hi)}{hi}"


def _num(v: float) -> str:
    if v == math.inf:
        return "inf"
    if v == -math.inf:
        return "-inf"
    return f"{v:g}"


def check_number(name: str, value: Any, rng: Range = Range(),
                 error: type[DashvoError] = ConfigError) -> Any:
    """Return `value` if it is a number within `rng`, else raise `error` naming both."""
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if ok and rng.integer and not float(value).is_integer():
        ok = False
    if not ok or float(value) not in rng:
        raise error(f"{name} must be {rng.describe()}, not {value!r}")
    return value


def flag(lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False,
         hi_open: bool = False, integer: bool = False) -> Callable[[str], float | int]:
    """An argparse `type=` that accepts only finite numbers within the range."""
    return flag_of(Range(lo, hi, lo_open, hi_open, integer))


def flag_of(rng: Range) -> Callable[[str], float | int]:
    """An argparse `type=` that accepts only finite numbers within `rng`."""
    integer = rng.integer

    def parse(text: str) -> float | int:
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {rng.describe()}, not {text!r}") from None
        if float(value) not in rng:
            raise argparse.ArgumentTypeError(f"must be {rng.describe()}, not {text!r}")
        return value

    parse.__name__ = "integer" if integer else "number"  # argparse names the type in errors
    return parse


# Accepted ranges of the configuration tree, by dotted name. The integer bounds also bound
# the memory and time a run can take (track.patch_size 5000 asked for 24 GB, speed.max_trackers
# 100000 ran for minutes on 3 frames). A numeric setting missing here must still be finite and
# within +-DEFAULT_LIMIT. Cross-field rules stay in the config classes' validate().
DEFAULT_LIMIT = 1e9
_I = dict(integer=True)
CONFIG_RANGES: dict[str, Range] = {
    "input.process_width": Range(64, 8192, **_I),
    "input.max_frames": Range(0, 1e9, **_I),
    "input.min_frames": Range(2, 1000, **_I),
    "detect.grid_rows": Range(1, 16, **_I),
    "detect.grid_cols": Range(1, 16, **_I),
    "detect.fast_threshold": Range(1, 255, **_I),
    "detect.cell_target": Range(1, 10000, **_I),
    "detect.refill_ratio": Range(0, 1),
    "detect.min_distance": Range(0, 1000),
    "detect.max_features": Range(1, 10000, **_I),
    "detect.border": Range(0, 1000, **_I),
    "track.patch_size": Range(8, 256, **_I),
    "track.learning_rate": Range(0, 1, lo_open=True),
    "track.mosse_iterations": Range(1, 10, **_I),
    "track.psr_threshold": Range(0, 1000),
    "track.min_movement": Range(0, 1000),
    "track.max_strikes": Range(1, 1000, **_I),
    "track.history": Range(2, 10000, **_I),
    "track.fb_threshold": Range(0, 1000, lo_open=True),
    "motion.interval": Range(0, 1000, **_I),
    "motion.interval_s": Range(0, 60),
    "motion.ransac_threshold": Range(0, 100, lo_open=True),
    "motion.confidence": Range(0, 1, lo_open=True, hi_open=True),
    "motion.min_features": Range(5, 10000, **_I),
    "motion.min_parallax": Range(0, 1000),
    "motion.sideways_ratio": Range(0, 1000, lo_open=True),
    "motion.max_rotation_deg": Range(0, 180, lo_open=True),
    "speed.camera_height": Range(0, 100),
    "speed.pitch_estimates": Range(1, 1000, **_I),
    "speed.camera_pitch_deg": Range(-60, 60, lo_open=True, hi_open=True),
    "speed.horizon_row": Range(0, 1, lo_open=True, hi_open=True),
    "speed.horizon_search": Range(0, 1),
    "speed.foe_tolerance": Range(0, 1, lo_open=True),
    "speed.region_top": Range(0, 1, hi_open=True),
    "speed.region_bottom": Range(0, 1, lo_open=True),
    "speed.region_top_width": Range(0, 1, lo_open=True),
    "speed.region_bottom_width": Range(0, 1, lo_open=True),
    "speed.samples_per_frame": Range(1, 64, **_I),
    "speed.max_trackers": Range(1, 64, **_I),
    "speed.max_age": Range(2, 1000, **_I),
    "speed.patch_min": Range(8, 256, **_I),
    "speed.patch_max": Range(8, 256, **_I),
    "speed.kcf_threshold": Range(0, 1),
    "speed.min_texture": Range(0, 1e6),
    "speed.candidates": Range(1, 64, **_I),
    "speed.refine_radius": Range(0, 32, **_I),
    "speed.min_ncc": Range(-1, 1),
    "speed.baseline": Range(1, 100, **_I),
    "speed.trim": Range(0, 0.5, hi_open=True),
    "speed.quantile": Range(0, 1),
    "speed.smooth_seconds": Range(0, 60),
    "speed.max_speed": Range(0, 1e4, lo_open=True),
    "speed.max_rise": Range(0, 1000),
    "speed.seed": Range(0, 2**32 - 1, **_I),
    "imu.vo_sigma_deg": Range(0, 90, lo_open=True),
    "imu.gyro_sigma_deg": Range(0, 90, lo_open=True),
    "imu.fusion_gate": Range(0, 1000, lo_open=True),
    "imu.check_rotation_deg": Range(0, 1e6, lo_open=True),
    "imu.min_check_windows": Range(3, 1e6, **_I),
    "imu.min_mapping_cos": Range(-1, 1),
    "imu.offset_search_s": Range(0, 10),
    "imu.offset_step_s": Range(0, 1, lo_open=True),
    "imu.min_offset_corr": Range(-1, 1),
    "imu.min_offset_gain": Range(0, 1),
    "imu.bias_sigma_deg_s": Range(0, 100),
    "imu.bias_gate_deg": Range(0, 180, lo_open=True),
    "imu.bias_memory_s": Range(0, 1e9, lo_open=True),
    "imu.bias_significance": Range(0, 1000),
}
# The MOSSE bank holds max_features filters of patch_size^2 complex values, several times over.
MAX_FILTER_ELEMENTS = 2**24


def check_config(cfg: Any, prefix: str = "") -> None:
    """Every number in the dataclass tree `cfg` finite and in its CONFIG_RANGES range."""
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        name = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            check_config(value, name + ".")
            continue
        default = Range(-DEFAULT_LIMIT, DEFAULT_LIMIT, integer=isinstance(value, int))
        rng = CONFIG_RANGES.get(name, default)
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                check_number(name, v, rng)
    d, t = getattr(cfg, "detect", None), getattr(cfg, "track", None)
    if d is not None and t is not None and d.max_features * t.patch_size**2 > MAX_FILTER_ELEMENTS:
        raise ConfigError(f"detect.max_features x track.patch_size^2 must be at most "
                          f"{MAX_FILTER_ELEMENTS} (memory), not {d.max_features} x "
                          f"{t.patch_size}^2")


def check_finite(name: str, a: np.ndarray, error: type[DashvoError] = FormatError) -> np.ndarray:
    """`a` if every value is finite, else `error` naming the first bad index."""
    import numpy as np

    a = np.asarray(a, dtype=np.float64)
    bad = ~np.isfinite(a)
    if bad.any():
        i = np.unravel_index(int(np.argmax(bad)), a.shape)
        raise error(f"{name}: value {a[i]} at {list(map(int, i))} is not finite")
    return a


def check_times(name: str, t: np.ndarray, error: type[DashvoError] = FormatError,
                strict: bool = True) -> np.ndarray:
    """Times (N,) s: finite and increasing (strictly unless `strict` is False)."""
    import numpy as np

    t = check_finite(name, np.asarray(t, dtype=np.float64).ravel(), error)
    if len(t) and np.abs(t).max() > MAX_TIME_S:
        raise error(f"{name}: time {t[np.argmax(np.abs(t))]:g} s is beyond +-{MAX_TIME_S:g} s")
    d = np.diff(t)
    bad = (d <= 0) if strict else (d < 0)
    if bad.any():
        i = int(np.argmax(bad))
        raise error(f"{name}: times must increase; time {i + 2} ({t[i + 1]:g}) follows "
                    f"{t[i]:g}")
    return t


ROTATION_TOLERANCE = 1e-3
MAX_TIME_S = 1e12  # seconds; Unix time in s is ~1.7e9, in ns (not converted) ~1.7e18
MAX_POSITION = 1e9  # metres (or units) from the origin; Earth-centred coordinates are ~6.4e6


def check_positions(name: str, p: np.ndarray, error: type[DashvoError] = FormatError
                    ) -> np.ndarray:
    """(N, 3) positions: finite and within MAX_POSITION of the origin."""
    import numpy as np

    p = check_finite(name, p, error)
    if p.size and np.abs(p).max() > MAX_POSITION:
        raise error(f"{name}: a position lies {np.abs(p).max():g} from the origin, beyond "
                    f"{MAX_POSITION:g}")
    return p


def check_rotations(name: str, R: np.ndarray, error: type[DashvoError] = FormatError,
                    tol: float = ROTATION_TOLERANCE) -> np.ndarray:
    """(N, 3, 3) rotation matrices: finite, orthonormal within `tol`, determinant +1."""
    import numpy as np

    R = check_finite(name, np.asarray(R, dtype=np.float64).reshape(-1, 3, 3), error)
    off = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R) if len(R) else np.zeros(0)
    bad = (off > tol) | (det <= 0)
    if bad.any():
        i = int(np.argmax(bad))
        raise error(f"{name}: pose {i + 1} has a rotation that is not orthonormal "
                    f"(|R^T R - I| = {off[i]:.3g}, det {det[i]:.3g}; tolerance {tol:g})")
    return R
