"""Procedural textures (NumPy/OpenCV): multi-scale noise, paving, facades, bark, foliage.

All functions take a seeded `np.random.Generator` and return float32 images in 0..255
unless stated otherwise.
"""

from __future__ import annotations

import cv2
import numpy as np


def value_noise(rng: np.random.Generator, shape: tuple[int, int], cell: float) -> np.ndarray:
    """Smooth noise (zero mean, std ~1) with features about `cell` texels wide."""
    h, w = shape
    gh, gw = max(2, int(h / cell) + 2), max(2, int(w / cell) + 2)
    g = rng.standard_normal((gh, gw)).astype(np.float32)
    big = cv2.resize(g, (int(gw * cell), int(gh * cell)), interpolation=cv2.INTER_CUBIC)
    out = big[:h, :w]
    out *= np.float32(1.0 / max(float(out[::7, ::7].std()), 1e-6))
    return out


def octave_noise(rng: np.random.Generator, shape: tuple[int, int],
                 cells: tuple[float, ...], amps: tuple[float, ...]) -> np.ndarray:
    """Sum of value noise at several scales (`cells` texels) with amplitudes `amps`."""
    out = np.zeros(shape, np.float32)
    for c, a in zip(cells, amps):
        n = value_noise(rng, shape, c)
        n *= np.float32(a)
        out += n
    return out


def periodic_noise(rng: np.random.Generator, size: int, wavelengths: tuple[float, ...],
                   amps: tuple[float, ...]) -> np.ndarray:
    """Tileable (periodic) noise of size x size: band-passed white noise by FFT."""
    fy = np.fft.fftfreq(size)[:, None]
    fx = np.fft.fftfreq(size)[None, :]
    f = np.sqrt(fx**2 + fy**2)
    out = np.zeros((size, size), np.float32)
    for wl, a in zip(wavelengths, amps):
        f0 = 1.0 / wl
        filt = np.exp(-0.5 * ((f - f0) / (0.5 * f0)) ** 2)
        spec = np.fft.fft2(rng.standard_normal((size, size))) * filt
        n = np.real(np.fft.ifft2(spec)).astype(np.float32)
        out += a * n / max(float(n.std()), 1e-9)
    return out


def aggregate_detail(rng: np.random.Generator, size: int = 1024) -> np.ndarray:
    """Tileable road/pavement grain (1 cm texels): stones, pits and speckle, mean ~1.0.

    Multiplies the coarse ground colour; values about 0.55..1.45.
    """
    n = periodic_noise(rng, size, (3.0, 8.0, 24.0, 90.0), (0.5, 0.8, 0.6, 0.5))
    stones = periodic_noise(rng, size, (14.0,), (1.0,))
    stones = np.where(stones > 1.0, 0.35, 0.0) + np.where(stones < -1.2, -0.3, 0.0)
    d = 1.0 + 0.2 * n + stones
    return np.clip(d, 0.45, 1.6).astype(np.float32)


def paving(rng: np.random.Generator, shape: tuple[int, int], texel: float,
           tile: float = 0.4) -> np.ndarray:
    """Paving slabs on a raster of `texel` m: a random grey per slab, dark joints."""
    n = max(2, int(round(tile / texel)))
    h, w = shape
    slabs = rng.uniform(95, 155, (h // n + 1, w // n + 1)).astype(np.float32)
    img = cv2.resize(slabs, (slabs.shape[1] * n, slabs.shape[0] * n),
                     interpolation=cv2.INTER_NEAREST)[:h, :w].copy()
    img[::n, :] = 70.0
    img[:, ::n] = 70.0
    return img


def facade(rng: np.random.Generator, width: int, height: int, texel: float) -> np.ndarray:
    """A building front `height` x `width` texels (`texel` m): wall blocks, windows, doors.

    Row 0 is the top of the band; the bottom row is at ground level.
    """
    base = rng.uniform(110, 190)
    img = np.full((height, width), base, np.float32)
    img += octave_noise(rng, (height, width), (40.0, 6.0, 1.5), (8.0, 6.0, 5.0))
    # stone blocks / bricks
    bw, bh = int(rng.uniform(0.35, 0.9) / texel), int(rng.uniform(0.15, 0.35) / texel)
    bw, bh = max(bw, 4), max(bh, 3)
    rows = np.arange(height)[:, None] // bh
    cols = (np.arange(width)[None, :] + (rows % 2) * (bw // 2)) // bw
    hsh = (rows * 92821 + cols * 68917) % 41
    img += (hsh - 20).astype(np.float32) * rng.uniform(0.4, 1.0)
    mortar = (np.arange(height)[:, None] % bh == 0) | (
        (np.arange(width)[None, :] + (rows % 2) * (bw // 2)) % bw == 0)
    img[mortar] -= rng.uniform(25, 45)
    # windows on floors of ~3 m
    floor_h = rng.uniform(2.8, 3.4)
    bay = rng.uniform(2.5, 4.5)
    win_w, win_h = rng.uniform(0.9, 1.6), rng.uniform(1.2, 1.8)
    n_floors = int(height * texel / floor_h)
    for f in range(n_floors):
        y_bot = height - int((f * floor_h + (0.9 if f else 0.4)) / texel)
        y_top = y_bot - int((win_h if f else 2.2) / texel)
        x = rng.uniform(0.3, 1.0)
        while (x + bay) * 1.0 < width * texel:
            x0, x1 = int(x / texel), int((x + (win_w if f else rng.uniform(1.0, 2.4))) / texel)
            if rng.random() < 0.9 and y_top > 0:
                glass = rng.uniform(25, 80)
                cv2.rectangle(img, (x0 - 2, y_top - 2), (x1 + 2, y_bot + 2), 215.0, -1)
                cv2.rectangle(img, (x0, y_top), (x1, y_bot), glass, -1)
                mid = (x0 + x1) // 2
                cv2.line(img, (mid, y_top), (mid, y_bot), 180.0, 1)
                if rng.random() < 0.5:  # a reflection
                    cv2.line(img, (x0 + 1, y_bot - 2), (x1 - 1, y_top + 2), glass + 50, 2)
            x += bay
    return np.clip(img, 0, 255)


def bark(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """Tree bark / pole: dark vertical streaks and knots."""
    img = 70 + octave_noise(rng, (height, width), (2.0, 6.0), (10.0, 8.0))
    streak = value_noise(rng, (1, width), 2.0)
    img += 18 * streak
    return np.clip(img, 0, 255)


def foliage(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """Tree canopy: many leaf blobs of different greys on a dark base."""
    img = np.full((height, width), 55.0, np.float32)
    n = int(width * height / 30)
    xs = rng.integers(0, width, n)
    ys = rng.integers(0, height, n)
    rs = rng.integers(1, 5, n)
    gs = rng.uniform(30, 150, n)
    for x, y, r, g in zip(xs, ys, rs, gs):
        cv2.circle(img, (int(x), int(y)), int(r), float(g), -1)
    return np.clip(img + octave_noise(rng, (height, width), (1.5,), (6.0,)), 0, 255)


def concrete(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """Kerb stones: light concrete blocks of ~1 m with joints."""
    img = 165 + octave_noise(rng, (height, width), (1.5, 8.0), (9.0, 6.0))
    return np.clip(img, 0, 255)
