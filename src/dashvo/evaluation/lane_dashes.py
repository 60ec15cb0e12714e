"""An independent speed for highway footage: how often the dashes of a broken lane line pass.

A broken lane line repeats at a fixed period on the road (the US federal standard is a 10 ft
dash and a 30 ft gap, 12.19 m; California 12 + 36 ft, 14.63 m; Germany's motorways 6 + 12 m,
18 m), so the brightness of any image pixel it sweeps over is periodic in time at speed /
period — whatever the camera, its height or focal length. This module finds that frequency;
the speed is the period (a local standard, the caller's knowledge) times it.

The pixels swept by the dashes are found from the clip itself: in the lower half of the image,
pixels that are bright in some frames and road-dark in most (a solid line is bright most of
the time, the road never). Their brightness, averaged per image row, gives one signal a row;
the power spectra of all rows, summed, peak at the passing frequency. No tool in the field
does this for a plain video (lane detectors find the lines, not their period), hence our own.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from dashvo.errors import InputError

US_FEDERAL_PERIOD_M = 12.192  # 10 ft dash + 30 ft gap (MUTCD 3A.06)
MIN_PEAK_SHARE = 0.2  # periodic dashes measured 0.3-0.8; streets without them ~0.1
MAX_FRAMES = 3000  # the reference holds a small grey copy of every frame (~65 kB each)


@dataclass(frozen=True)
class DashFrequency:
    """The passing frequency of lane dashes: `hz` (1/s), the share of the summed spectrum's
    power within 5 % of it (`peak_share`; periodic dashes: well above 0.1, noise: near the
    band's width share), the image rows that carried dashes and the frames used."""

    hz: float
    peak_share: float
    rows: int
    frames: int

    def speed(self, period_m: float = US_FEDERAL_PERIOD_M) -> float:
        """Speed (m/s) for dashes repeating every `period_m` metres."""
        return self.hz * period_m


def dash_frequency(frames: Iterable[np.ndarray], fps: float, *, scale: float = 0.5,
                   min_hz: float = 0.3, max_hz: float | None = None,
                   min_contrast: float = 60.0) -> DashFrequency:
    """The frequency at which lane dashes pass, from grey frames (H, W) uint8 at `fps`.

    `scale` shrinks the frames' lower half before it is kept; the search band is `min_hz`
    to `max_hz` (default: 0.4 x fps, below the frame rate's aliasing). `min_contrast`: grey
    levels a dash must be brighter than the road. InputError when the clip is too short,
    shows no broken line, or no periodic one (a town street without lane markings).
    """
    if fps <= 0:
        raise InputError(f"frame rate must be positive, not {fps}")
    lower = []
    for img in frames:
        g = np.asarray(img)
        if g.ndim != 2:
            raise InputError(f"frames must be grey (H, W), got shape {g.shape}")
        half = g[g.shape[0] // 2:]
        lower.append(cv2.resize(half, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA))
        if len(lower) > MAX_FRAMES:
            raise InputError(f"the lane-dash reference takes at most {MAX_FRAMES} frames")
    n = len(lower)
    if n < 2 * fps / min_hz:  # two periods of the slowest frequency searched
        raise InputError(f"{n} frames are too few for a passing frequency of {min_hz} Hz "
                         f"at {fps:g} fps (at least {int(np.ceil(2 * fps / min_hz))})")
    G = np.asarray(lower, dtype=np.float32)  # (n, h, w)
    road = np.median(G, axis=0)
    bright = G - road > min_contrast
    share = bright.mean(axis=0)
    # swept by dashes: bright in some frames, road in most (a dash is 1/4 of its period)
    swept = (share > 2.0 / n) & (share < 0.5)
    rows = np.flatnonzero(swept.sum(axis=1) >= 2)
    if len(rows) < 3:
        raise InputError("no broken lane line found (no pixels bright in some frames and "
                         "dark in most)")
    signals = np.stack([G[:, r, swept[r]].mean(axis=1) for r in rows])  # (rows, n)
    signals -= signals.mean(axis=1, keepdims=True)
    size = 1 << int(np.ceil(np.log2(16 * n)))  # zero padding: a fine frequency grid
    power = (np.abs(np.fft.rfft(signals * np.hanning(n), size, axis=1)) ** 2).sum(axis=0)
    freq = np.fft.rfftfreq(size, 1.0 / fps)
    hi = 0.4 * fps if max_hz is None else max_hz
    band = (freq >= min_hz) & (freq <= hi)
    if not band.any():
        raise InputError(f"no frequency between {min_hz} and {hi} Hz at {fps:g} fps")
    k = int(np.flatnonzero(band)[np.argmax(power[band])])
    near = band & (np.abs(freq - freq[k]) <= 0.05 * freq[k])
    share_near = float(power[near].sum() / power[band].sum())
    edge = k in (int(np.flatnonzero(band)[0]), int(np.flatnonzero(band)[-1]))
    if edge or share_near < MIN_PEAK_SHARE:
        raise InputError(f"no periodic lane dashes: the brightest frequency ({freq[k]:.2f} Hz) "
                         f"holds {share_near:.0%} of the power"
                         f"{' at the edge of the band searched' if edge else ''}")
    return DashFrequency(float(freq[k]), share_near, int(len(rows)), n)
