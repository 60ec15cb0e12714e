"""The batched MOSSE bank on images with known shifts."""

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
