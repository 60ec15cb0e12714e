"""The MOSSE bank's FFTs: scipy's pocketfft, loaded without scipy.fft.

On the bank's float32 batches (200 patches of 32 px a call, several calls a frame) numpy.fft
takes 5 to 10 times as long as scipy.fft. But `import scipy.fft` loads scipy.special with it:
25 MB of a run's resident memory (a tenth of a 4K run's peak) and 0.6 s of its start. The
transforms themselves are one pybind11 module that needs NumPy only, `pypocketfft`; it is
loaded here from scipy's own files (0.5 MB); where scipy keeps it elsewhere, scipy.fft's
rfft2, ifft and irfft are called instead. Either way it is the same compiled code, called the
same way: the numbers are scipy's bit for bit (tests/test_mosse.py). ducc0, the
same author's successor library, was measured too: as fast and as light, but its rounding
differs, and the figures of bench/accuracy.py move with the tracks (one seed's GoPro speed
correlation 0.63 -> 0.28): a change of numbers that buys nothing here.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
from pathlib import Path
from types import ModuleType

import numpy as np


def _load_pocketfft() -> ModuleType | None:
    """scipy's `pypocketfft` extension from its file, or None where scipy keeps it elsewhere."""
    spec = importlib.util.find_spec("scipy")  # finds the package without importing it
    for folder in (spec.submodule_search_locations or []) if spec else []:
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = Path(folder) / "fft" / "_pocketfft" / f"pypocketfft{suffix}"
            if not path.is_file():
                continue
            # the last part of the name selects the module's init function, PyInit_pypocketfft
            loader = importlib.machinery.ExtensionFileLoader("dashvo_fft.pypocketfft", str(path))
            ext = importlib.util.spec_from_file_location(loader.name, path, loader=loader)
            if ext is None:
                continue
            try:
                module = importlib.util.module_from_spec(ext)
                loader.exec_module(module)
            except ImportError:
                continue
            return module
    return None


_pfft = _load_pocketfft()
SOURCE = "scipy files" if _pfft is not None else "scipy.fft"


def forward_rfft2(patches: np.ndarray) -> np.ndarray:
    """Half spectra (N, s, s // 2 + 1) complex64 of real patches (N, s, s) float32: what
    scipy.fft.rfft2(patches, workers=1) gives."""
    x = np.asarray(patches, dtype=np.float32)
    if _pfft is None:
        import scipy.fft

        return scipy.fft.rfft2(x, workers=1)
    return _pfft.r2c(x, (1, 2), True, 0, None, 1)


def inverse_rfft2(spectra: np.ndarray, size: int, overwrite: bool = False) -> np.ndarray:
    """(N, size, size) float32 responses from half spectra (N, size, size // 2 + 1) complex64:
    scipy.fft.irfft2's numbers, in its own two steps (a complex inverse along axis 1, then the
    real inverse along axis 2), as scipy.fft.ifft and irfft take them. Called as irfft2, scipy
    1.17 took 2.8 times as long on the bank's batches. For a power-of-two `size` the numbers
    are irfft2's bit for bit (its one scaling by 1 / size^2 and these two by 1 / size are
    exact); for other sizes they agree to rounding. `overwrite`: `spectra` is a temporary the
    first step may write its result into."""
    spectra = np.asarray(spectra, dtype=np.complex64)
    if _pfft is None:
        import scipy.fft

        rows = scipy.fft.ifft(spectra, axis=1, workers=1, overwrite_x=overwrite)
        return scipy.fft.irfft(rows, n=size, axis=2, workers=1, overwrite_x=True)
    rows = _pfft.c2c(spectra, (1,), False, 2, spectra if overwrite else None, 1)
    return _pfft.c2r(rows, (2,), size, False, 2, None, 1)
