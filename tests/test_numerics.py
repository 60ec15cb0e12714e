"""The code paths NumPy and OpenCV take are recorded, and follow the environment that
chooses them (dashvo.numerics)."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import cv2
import numpy as np
import pytest

import dashvo
from dashvo.numerics import numeric_paths
from dashvo.options import RunOptions


def _paths_with(**env: str) -> dict:
    """`python -m dashvo.numerics` with `env` added to this one's environment."""
    out = subprocess.run([sys.executable, "-m", "dashvo.numerics"], env=os.environ | env,
                         capture_output=True, text=True, timeout=120, check=True)
    return json.loads(out.stdout)


def test_the_paths_name_the_libraries_in_use():
    n = numeric_paths()
    assert n.numpy == np.__version__ and n.opencv == cv2.__version__
    assert "SSE" in n.opencv_cpu or "NEON" in n.opencv_cpu
    assert n.numpy_simd is None or all(isinstance(t, str) for t in n.numpy_simd)
    assert n.describe().startswith(f"NumPy {np.__version__} (SIMD ")
    assert f"OpenCV {cv2.__version__} (IPP " in n.describe()


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"),
                    reason="NumPy's X86_V3/V4 targets and OpenCV's IPP exist on x86-64 only")
def test_the_paths_follow_the_environment_that_chooses_them():
    here = _paths_with()
    off = _paths_with(NPY_DISABLE_CPU_FEATURES="X86_V4,AVX512_ICL,AVX512_SPR",
                      OPENCV_IPP="sse42")
    assert not {"X86_V4", "AVX512_ICL", "AVX512_SPR"} & set(off["numpy_simd"])
    assert set(off["numpy_simd"]) <= set(here["numpy_simd"])
    if here["opencv_ipp"] is not None:
        assert "SSE4.2" in off["opencv_ipp"] and off["opencv_ipp"] != here["opencv_ipp"]


def test_a_run_records_its_paths(data_dir):
    r = dashvo.run(data_dir / "kitti/snippet_a", options=RunOptions(max_frames=12))
    assert r.summary()["numerics"] == numeric_paths().to_dict()
