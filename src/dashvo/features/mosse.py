"""A bank of MOSSE correlation filters (Bolme et al., CVPR 2010), one per feature, run in batch.

Why not `cv2.legacy.TrackerMOSSE`: it cannot be told where to look (no prediction, so 10 Hz
footage with tens of pixels of motion loses it), it reports integer-pixel positions, gives no
confidence (PSR), and 200 separate Python calls per frame cost more than the whole batch here.
The maths is the same: the filter H* = A / B with A = G . conj(F), B = F . conj(F), learnt with a
running average, and a track is lost when the peak-to-sidelobe ratio of the response is low.
"""

from __future__ import annotations

import cv2
import numpy as np

from dashvo.features.fft import forward_rfft2, inverse_rfft2

_EPS = 1e-5
# log(1 + v) of every grey level: patches of a uint8 image are whole grey levels, so Bolme's
# log is a table look-up (bit for bit what np.log1p gives on them)
_LOG_LUT = np.log1p(np.arange(256, dtype=np.float32))


def cosine_window(size: int) -> np.ndarray:
    """(size, size) float32 Hann window that tapers patch borders before the FFT."""
    w = np.hanning(size).astype(np.float32)
    return np.outer(w, w)


def gaussian_target(size: int, sigma: float) -> np.ndarray:
    """Real FFT of the desired response, a Gaussian peak at the patch centre:
    (size, size // 2 + 1) complex64."""
    r = np.arange(size, dtype=np.float32) - size // 2
    g = np.exp(-(r[:, None] ** 2 + r[None, :] ** 2) / (2 * sigma * sigma)).astype(np.float32)
    return forward_rfft2(g[None])[0]


def extract_patches(image: np.ndarray, centres: np.ndarray, size: int) -> np.ndarray:
    """(N, size, size) patches centred on `centres` (N, 2) (x, y), bilinear, one remap for all;
    of the image's dtype (a uint8 image gives whole grey levels)."""
    n = len(centres)
    if n == 0:
        return np.empty((0, size, size), image.dtype)
    off = np.arange(size, dtype=np.float32) - size // 2
    c = np.asarray(centres, dtype=np.float32)
    # a patch's columns share their x, its rows their y: one row (column) each, repeated
    mx = np.repeat((c[:, 0, None] + off)[:, None, :], size, axis=1)
    my = np.repeat((c[:, 1, None] + off)[:, :, None], size, axis=2)
    out = cv2.remap(image, mx.reshape(n * size, size), my.reshape(n * size, size),
                    cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return out.reshape(n, size, size)


def divide_by_real(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A / B for complex64 A and float32 B of one shape, as numpy's complex division computes
    it (Smith's method on a real divisor: each part times 1 / B), without its scalar loop."""
    rec = np.reciprocal(B)
    out = np.empty_like(A)
    np.multiply(A.real, rec, out=out.real)
    np.multiply(A.imag, rec, out=out.imag)
    return out


def preprocess(patches: np.ndarray, window: np.ndarray) -> np.ndarray:
    """Log, zero mean / unit variance per patch, cosine window (Bolme's preprocessing):
    (N, s, s) float32 from uint8 or float patches."""
    p: np.ndarray
    if patches.dtype == np.uint8:
        n, h, w = patches.shape
        p = cv2.LUT(patches.reshape(n * h, w), _LOG_LUT).reshape(n, h, w)
    else:
        p = np.log1p(patches.astype(np.float32, copy=False))
    p -= p.mean(axis=(1, 2), keepdims=True)
    p /= p.std(axis=(1, 2), keepdims=True) + _EPS
    p *= window
    return p


class MosseBank:
    """MOSSE filters for a variable set of features, stored in slots.

    `init(slots, image, centres)` learns new filters; `track(slots, image, centres)` correlates
    each slot's filter with the patch at its (predicted) centre and returns the peak shift and
    PSR; `update(slots, image, centres)` blends in the appearance at the new positions.
    """

    def __init__(self, capacity: int, size: int = 32, learning_rate: float = 0.125,
                 sigma: float = 2.0, reg: float = 0.01):
        self.size = size
        self.rate = learning_rate
        self.reg = reg
        self.window = cosine_window(size)
        self.G = gaussian_target(size, sigma)
        # Patches are real, so half spectra (rfft2) carry everything.
        self.A = np.zeros((capacity, size, size // 2 + 1), np.complex64)
        self.B = np.zeros((capacity, size, size // 2 + 1), np.float32)

    def _spectra(self, image: np.ndarray, centres: np.ndarray) -> np.ndarray:
        patches = preprocess(extract_patches(image, centres, self.size), self.window)
        return forward_rfft2(patches)

    def init(self, slots: np.ndarray, image: np.ndarray, centres: np.ndarray) -> None:
        """Learn fresh filters for `slots` from the patches at `centres` (N, 2)."""
        if len(slots) == 0:
            return
        F = self._spectra(image, centres)
        energy = (F.real**2 + F.imag**2).astype(np.float32)
        self.A[slots] = self.G[None] * np.conj(F)
        # Regularise with a fraction of the mean energy so a single training patch gives a
        # smooth filter rather than an inverse filter.
        self.B[slots] = energy + self.reg * energy.mean(axis=(1, 2), keepdims=True)

    def track(self, slots: np.ndarray, image: np.ndarray, centres: np.ndarray,
              iterations: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Shift (N, 2) from `centres` to the response peak (sub-pixel), PSR (N,) and the
        spectra (N, s, s//2+1) of the patches at the last iterate (reusable by `update`).

        Each iteration re-centres the patch on the peak found so far: the cosine window biases
        a single correlation toward the patch centre, and re-centring removes that bias.
        """
        n = len(slots)
        s = self.size
        if n == 0:
            return (np.empty((0, 2), np.float32), np.empty(0, np.float32),
                    np.empty((0, s, s // 2 + 1), np.complex64))
        H = divide_by_real(self.A[slots], self.B[slots])
        total = np.zeros((n, 2), np.float32)
        rounds = max(1, iterations)
        for i in range(rounds):
            F = self._spectra(image, centres + total)
            resp = inverse_rfft2(F * H, s, overwrite=True)
            last = i == rounds - 1
            step, psr = self._peak(resp, with_psr=last)
            total += step
            if last and i > 0:
                # A real peak stays put when re-centred on; one that jumps is noise.
                psr[np.abs(step).max(axis=1) > 1.0] = 0.0
        return total, psr, F

    def _peak(self, resp: np.ndarray, with_psr: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Sub-pixel peak offset from the patch centre (N, 2) and PSR (N,) of responses (the
        PSR only `with_psr`: an iteration before the last needs the peak alone)."""
        n, s, _ = resp.shape
        flat = resp.reshape(n, -1)
        idx = flat.argmax(axis=1)
        py, px = np.divmod(idx, s)
        peak = flat[np.arange(n), idx]
        rows = np.arange(n)

        def parabola(prev: np.ndarray, mid: np.ndarray, nxt: np.ndarray) -> np.ndarray:
            den = prev - 2 * mid + nxt
            return np.where(np.abs(den) > 1e-9, 0.5 * (prev - nxt) / np.where(den == 0, 1, den), 0)

        dx = np.clip(parabola(resp[rows, py, (px - 1) % s], peak, resp[rows, py, (px + 1) % s]),
                     -0.5, 0.5)
        dy = np.clip(parabola(resp[rows, (py - 1) % s, px], peak, resp[rows, (py + 1) % s, px]),
                     -0.5, 0.5)
        shift = np.stack([px + dx - s // 2, py + dy - s // 2], axis=1).astype(np.float32)
        if not with_psr:
            return shift, np.empty(0, np.float32)
        return shift, self._psr(resp, py, px, peak)

    @staticmethod
    def _psr(resp: np.ndarray, py: np.ndarray, px: np.ndarray, peak: np.ndarray) -> np.ndarray:
        """Peak-to-sidelobe ratio with an 11x11 exclusion window around the peak."""
        n, s, _ = resp.shape
        half = 5
        r = np.arange(-half, half + 1)
        wy = (py[:, None] + r[None]) % s
        wx = (px[:, None] + r[None]) % s
        win = resp[np.arange(n)[:, None, None], wy[:, :, None], wx[:, None, :]]
        total = resp.sum(axis=(1, 2)) - win.sum(axis=(1, 2))
        total2 = (resp**2).sum(axis=(1, 2)) - (win**2).sum(axis=(1, 2))
        m = s * s - win.shape[1] * win.shape[2]
        mean = total / m
        std = np.sqrt(np.maximum(total2 / m - mean**2, 1e-12))
        return ((peak - mean) / std).astype(np.float32)

    def update(self, slots: np.ndarray, image: np.ndarray | None = None,
               centres: np.ndarray | None = None, spectra: np.ndarray | None = None) -> None:
        """Running-average update of the filters with the appearance at `centres` in `image`,
        or with `spectra` already computed there (as returned by `track`)."""
        if len(slots) == 0 or self.rate <= 0:
            return
        if spectra is None:
            if image is None or centres is None:
                raise ValueError("update needs the image and centres, or their spectra")
            spectra = self._spectra(image, centres)
        F = spectra
        r = self.rate
        # in place, term by term as (1 - r) * A + r * (G conj(F)): the same numbers, fewer
        # temporaries
        new = self.G[None] * np.conj(F)  # this order: complex products round by it
        new *= r
        A = self.A[slots]
        A *= 1 - r
        A += new
        self.A[slots] = A
        energy = F.real**2
        energy += F.imag**2
        energy += self.reg * energy.mean(axis=(1, 2), keepdims=True)
        energy *= r
        B = self.B[slots]
        B *= 1 - r
        B += energy
        self.B[slots] = B
