"""Which code paths NumPy and OpenCV take on this machine for their arithmetic.

The same video and seed give different trajectories on machines whose CPUs differ: NumPy
and OpenCV pick SIMD code at run time (NumPy's AVX-512 loops for exp, log, arctan, ...,
its sorts' order of equal keys; OpenCV's IPP in its AVX-512 or AVX2 build), and a
trajectory, built from thousands of such results, goes its own way once one decision of
a robust fit flips. On 24 December the same code read snippet_a's ATE 0.103 % with that
code off (NPY_DISABLE_CPU_FEATURES=X86_V4,AVX512_ICL,AVX512_SPR, OPENCV_IPP=avx2) and
0.132 % with it on (docs/accuracy.md). summary.json records the paths a run took;
`python -m dashvo.numerics` prints those of a fresh process as JSON.
"""

from __future__ import annotations

import importlib
import json
from dataclasses import asdict, dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class NumericPaths:
    """NumPy's version and the SIMD targets of its run-time dispatch this CPU takes (e.g.
    ["X86_V3", "X86_V4", "AVX512_ICL"]; None where NumPy does not say), OpenCV's version,
    its own dispatched CPU features ("*AVX2 *AVX512-SKX ...") and its IPP build ("ippIP
    AVX-512F/CD/BW/DQ/VL (k0) ...", or None without IPP)."""

    numpy: str
    numpy_simd: list[str] | None
    opencv: str
    opencv_cpu: str
    opencv_ipp: str | None

    def to_dict(self) -> dict:
        return asdict(self)

    def describe(self) -> str:
        """One line: "NumPy 2.4.6 (SIMD X86_V3 X86_V4), OpenCV 5.1.0 (IPP ippIP ... (k0) ...)"."""
        simd = "unknown" if self.numpy_simd is None else " ".join(self.numpy_simd) or \
            "baseline only"
        return (f"NumPy {self.numpy} (SIMD {simd}), OpenCV {self.opencv} "
                f"(IPP {self.opencv_ipp or 'off'})")


def numeric_paths() -> NumericPaths:
    """The code paths of this process (see the module's docstring)."""
    return NumericPaths(np.__version__, _numpy_simd(), cv2.__version__,
                        cv2.getCPUFeaturesLine().strip(), _ipp())


def _numpy_simd() -> list[str] | None:
    # NumPy has no public API for its dispatch (np.show_runtime() only prints); these two
    # names are what show_runtime() itself reads
    try:
        umath = importlib.import_module("numpy._core._multiarray_umath")
    except ImportError:
        return None
    found = getattr(umath, "__cpu_features__", None)
    dispatch = getattr(umath, "__cpu_dispatch__", None)
    if found is None or dispatch is None:
        return None
    return [name for name in dispatch if found.get(name)]


def _ipp() -> str | None:
    try:
        return str(cv2.ipp.getIppVersion()) if cv2.ipp.useIPP() else None
    except (AttributeError, cv2.error):
        return None


__all__ = ["NumericPaths", "numeric_paths"]

if __name__ == "__main__":  # `python -m dashvo.numerics`: the paths a fresh process takes
    print(json.dumps(numeric_paths().to_dict()))
