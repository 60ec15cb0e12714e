"""The batched MOSSE bank on images with known shifts."""

import subprocess
import sys

import cv2
import numpy as np

from dashvo.config import TrackConfig
from dashvo.features.mosse import MosseBank, extract_patches

PSR_FAIL = TrackConfig().psr_threshold


def texture(h=240, w=320, seed=0):
    rng = np.random.default_rng(seed)
    img = rng.uniform(0, 255, (h // 8, w // 8)).astype(np.float32)
    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_CUBIC)  # blobs ~8 px: a hard case
    return np.clip(img + rng.normal(0, 4, (h, w)), 0, 255).astype(np.uint8)


def shifted(img, dx, dy):
    M = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(img, M, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REFLECT)


def test_extract_patches_centres_on_point():
    img = np.arange(100 * 100, dtype=np.float32).reshape(100, 100)
    p = extract_patches(img, np.array([[40.0, 30.0]]), 8)
    assert p.shape == (1, 8, 8)
    assert p[0, 4, 4] == img[30, 40]


def test_recovers_subpixel_shifts():
    img = texture()
    pts = np.array([[80.0, 80.0], [160.0, 120.0], [240.0, 150.0]], np.float32)
    bank = MosseBank(8, size=32)
    slots = np.arange(3)
    bank.init(slots, img, pts)
    for dx, dy in [(2.3, -1.6), (-4.0, 3.5), (0.4, 0.2)]:
        shift, psr, _ = bank.track(slots, shifted(img, dx, dy), pts, iterations=3)
        assert np.all(psr > PSR_FAIL)  # tracked, not failed
        assert np.abs(shift - [dx, dy]).max() < 0.25, shift


def test_low_psr_on_unrelated_content():
    """PSR separates a real match from none: every matching patch passes the failure
    threshold; on unrelated content nearly all fail (a random texture can, rarely, correlate)."""
    img = texture(seed=1)
    other = texture(seed=2)
    rng = np.random.default_rng(3)
    pts = np.c_[rng.uniform(40, 280, 20), rng.uniform(40, 200, 20)].astype(np.float32)
    bank = MosseBank(20, size=32)
    bank.init(np.arange(20), img, pts)
    _, psr_same, _ = bank.track(np.arange(20), img, pts)
    _, psr_other, _ = bank.track(np.arange(20), other, pts)
    assert np.all(psr_same > 2 * PSR_FAIL)
    assert np.mean(psr_other < PSR_FAIL) >= 0.9


def test_fast_paths_give_the_same_numbers_bit_for_bit():
    """The table look-up log, the repeated maps and the real-divisor division are speed-ups
    only: the numbers are those of np.log1p, broadcast maps and numpy's complex division."""
    from dashvo.features.mosse import cosine_window, divide_by_real, preprocess

    img = texture()
    rng = np.random.default_rng(4)
    pts = np.c_[rng.uniform(-5, 325, 60), rng.uniform(-5, 245, 60)].astype(np.float32)
    patches = extract_patches(img, pts, 32)
    assert patches.dtype == np.uint8
    off = np.arange(32, dtype=np.float32) - 16
    mx = np.broadcast_to(pts[:, 0, None, None] + off[None, None, :], (60, 32, 32))
    my = np.broadcast_to(pts[:, 1, None, None] + off[None, :, None], (60, 32, 32))
    ref = cv2.remap(img, np.ascontiguousarray(mx).reshape(-1, 32),
                    np.ascontiguousarray(my).reshape(-1, 32), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REFLECT).reshape(60, 32, 32)
    assert np.array_equal(patches, ref)
    w = cosine_window(32)
    assert np.array_equal(preprocess(patches, w), preprocess(patches.astype(np.float32), w))
    A = (rng.normal(size=(60, 32, 17)) + 1j * rng.normal(size=(60, 32, 17))).astype(np.complex64)
    B = rng.uniform(1e-3, 50, (60, 32, 17)).astype(np.float32)
    assert np.array_equal(divide_by_real(A, B), A / B)


def test_transforms_are_scipys_bit_for_bit():
    """The bank's FFTs are a loading and a speed-up only: scipy.fft's rfft2 exactly, and for
    the power-of-two sizes irfft2's numbers exactly (for another size, the same to rounding),
    over batch sizes and magnitudes; the inverse leaves its input alone unless told."""
    import scipy.fft as sfft

    from dashvo.features.fft import forward_rfft2, inverse_rfft2

    rng = np.random.default_rng(7)
    for size in (16, 32, 64):
        for n in (1, 3, 200):
            scale = np.float32(10.0 ** rng.uniform(-3, 5))
            x = (rng.normal(size=(n, size, size)) * scale).astype(np.float32)
            F = forward_rfft2(x)
            assert F.dtype == np.complex64 and np.array_equal(F, sfft.rfft2(x, workers=1))
            X = ((rng.normal(size=(n, size, size // 2 + 1))
                  + 1j * rng.normal(size=(n, size, size // 2 + 1))) * scale).astype(np.complex64)
            kept = X.copy()
            got = inverse_rfft2(X, size)
            assert np.array_equal(X, kept)
            assert got.dtype == np.float32 and got.shape == (n, size, size)
            assert np.array_equal(got, sfft.irfft2(X, s=(size, size)))
            assert np.array_equal(inverse_rfft2(X, size, overwrite=True), got)
    X = (rng.normal(size=(5, 24, 13)) + 1j * rng.normal(size=(5, 24, 13))).astype(np.complex64)
    ref = sfft.irfft2(X, s=(24, 24))
    assert np.allclose(inverse_rfft2(X, 24), ref, rtol=0, atol=1e-6 * np.abs(ref).max())


def test_transforms_load_without_scipy_fft():
    """In this install the transforms come from scipy's files, not through scipy.fft (which
    would load scipy.special: 25 MB): where scipy moves them, this fails rather than a run
    silently growing."""
    code = ("import sys; from dashvo.features import fft; "
            "print(fft.SOURCE, sorted(m for m in sys.modules if m.startswith('scipy')))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "scipy files []"


def test_transforms_without_the_light_path_are_the_same(monkeypatch):
    """Where scipy keeps its pocketfft elsewhere, scipy.fft is called: the same numbers."""
    from dashvo.features import fft

    rng = np.random.default_rng(11)
    x = rng.normal(size=(7, 32, 32)).astype(np.float32)
    X = (rng.normal(size=(7, 32, 17)) + 1j * rng.normal(size=(7, 32, 17))).astype(np.complex64)
    light = fft.forward_rfft2(x), fft.inverse_rfft2(X, 32), fft.inverse_rfft2(X.copy(), 32, True)
    monkeypatch.setattr(fft, "_pfft", None)
    assert np.array_equal(fft.forward_rfft2(x), light[0])
    assert np.array_equal(fft.inverse_rfft2(X, 32), light[1])
    assert np.array_equal(fft.inverse_rfft2(X.copy(), 32, True), light[2])
