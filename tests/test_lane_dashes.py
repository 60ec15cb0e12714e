"""The lane-dash speed reference: a synthetic road at a known speed, and the real highway clip."""

from __future__ import annotations

import numpy as np
import pytest

from dashvo.errors import InputError
from dashvo.evaluation.lane_dashes import US_FEDERAL_PERIOD_M, dash_frequency


def road_frames(speed: float, fps: float = 25.0, n: int = 200, period: float = 12.192,
                dash: float = 3.048, seed: int = 0):
    """Grey frames (360, 640) of a flat road seen from 1.4 m (f = 700 px): a broken line 1.8
    m left, a solid one 1.8 m right, moving at `speed` m/s, with sensor noise."""
    rng = np.random.default_rng(seed)
    h, f, W, H, cy = 1.4, 700.0, 640, 360, 170.0
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    below = v > cy + 2
    Z = np.where(below, h * f / np.maximum(v - cy, 1e-6), 1e9)
    X = (u - W / 2) * Z / f
    width = 0.15
    for k in range(n):
        travelled = speed * k / fps
        img = np.full((H, W), 70.0)
        img[~below] = 170.0  # sky
        broken = below & (np.abs(X + 1.8) < width / 2) & (((Z + travelled) % period) < dash)
        solid = below & (np.abs(X - 1.8) < width / 2)
        img[broken | solid] = 230.0
        yield np.clip(img + rng.normal(0, 6, img.shape), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("speed", [14.0, 22.0, 31.0])
def test_the_passing_frequency_of_a_synthetic_road_gives_its_speed(speed):
    r = dash_frequency(road_frames(speed), 25.0)
    assert r.speed(US_FEDERAL_PERIOD_M) == pytest.approx(speed, rel=0.02)
    assert r.peak_share > 0.2 and r.rows > 10


def test_a_road_without_a_broken_line_is_an_error_not_a_speed():
    frames = (np.where(f > 200, 70, f).astype(np.uint8) for f in road_frames(20.0))
    with pytest.raises(InputError, match="no broken lane line"):
        dash_frequency(frames, 25.0)


def test_a_street_without_periodic_dashes_is_an_error(data_dir):
    """KITTI seq00_200, a residential street: bright things pass, but at no one rate."""
    from dashvo.input.sources import open_source

    frames = (f.image for f in open_source(data_dir / "kitti" / "seq00_200"))
    with pytest.raises(InputError, match="no periodic lane dashes"):
        dash_frequency(frames, 10.0)


def test_too_few_frames_are_an_error():
    with pytest.raises(InputError, match="too few"):
        dash_frequency(road_frames(20.0, n=40), 25.0)


def test_the_highway_clip_passes_dashes_at_a_steady_rate(data_dir):
    """solidWhiteRight.mp4: 2.07 Hz over the whole clip and over its reversed frames; 25.3
    m/s under the federal 40 ft period (30.3 m/s under California's 48 ft)."""
    from dashvo.input.sources import open_source

    frames = [f.image for f in open_source(data_dir / "dashcam" / "solidWhiteRight.mp4")]
    r = dash_frequency(frames, 25.0)
    assert 2.0 < r.hz < 2.15 and r.peak_share > 0.2
    assert dash_frequency(frames[::-1], 25.0).hz == pytest.approx(r.hz, abs=0.01)
    assert 24.0 < r.speed() < 26.5
