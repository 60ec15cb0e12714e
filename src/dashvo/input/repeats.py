"""Frames that repeat the frame before: the same picture shown twice.

Footage converted to a higher frame rate (10 Hz shown at 12.5, 25 at 30, 15 at 30) shows
some pictures twice, and many dashcams and phones fill a frame their encoder dropped with
the one before. A repeat is not a new view: the camera did not move between its showings,
though its timestamp says time went on. Tracked as a frame, it tells every stage that the
vehicle stopped for a frame: the road reads a length of zero there and a double one next,
the speed filter takes the jumps for a poor measurement, and a run read KITTI's snippet_a
shown at 12.5 frames/s +25.5 % long where it reads +1.0 % as recorded.

A repeat is told from the footage itself, not from a threshold set for one clip: its
difference from the last frame kept is the encoder's residual, a small share of the
difference between the clip's consecutive views. Compared at a quarter of the frame's size,
where a view's change (edges moved) stays and the residual (fine, blocky) mostly averages
out: the shared clips converted and re-encoded (x264, CRF 23) differ from the frame before
by at most 0.23 of their median view's difference where a frame repeats (a repeat coded as a
key frame, from scratch; most below 0.02), by at least 0.57 where it does not.

The frames kept are timed as shown, unless the repeats come at a regular period: then the
footage was converted from a lower frame rate, its frames were taken evenly, and each was
shown at the slot nearest its time (up to half a slot early or late, so that a window's
duration was off by up to a slot: on 25 fps footage shown at 30, a fifth of a 4-frame
window). There a frame's time is read off the line through the recent frames' times as
shown against their count (`ConversionClock`).
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace

import cv2
import numpy as np

from dashvo.input.frames import Frame

# a repeat differs from the last frame kept by less than this share of the median
# difference between the recent frames kept...
RELATIVE = 0.3
# ...and by less than this (grey levels, mean absolute difference): after frames that
# moved much, one that moved little is still a view
ABSOLUTE = 1.0
# before HISTORY_MIN differences are known, only a nearly exact copy is a repeat
EXACT = 0.25
HISTORY = 15
HISTORY_MIN = 2
SCALE = 0.25  # the frames are compared at this share of their size
# a frame with less contrast than this (the standard deviation of its grey levels) is never
# a repeat: black or blank frames (a tunnel's entrance, a blackout) are no view to hold
MIN_CONTRAST = 4.0


class RepeatDetector:
    """Tells, frame by frame in order, whether an image (H, W) uint8 repeats the last image
    it kept (`is_repeat`); the images it does not call repeats are kept."""

    def __init__(self) -> None:
        self._last: np.ndarray | None = None
        self._diffs: deque[float] = deque(maxlen=HISTORY)

    def is_repeat(self, image: np.ndarray) -> bool:
        small = cv2.resize(image, None, fx=SCALE, fy=SCALE, interpolation=cv2.INTER_AREA)
        last, self._last = self._last, small
        if last is None or last.shape != small.shape:
            self._diffs.clear()
            return False
        diff = float(cv2.mean(cv2.absdiff(small, last))[0])
        if diff >= ABSOLUTE:  # a view whatever the history: most frames end here
            self._diffs.append(diff)
            return False
        if len(self._diffs) >= HISTORY_MIN:
            bound = min(ABSOLUTE, RELATIVE * float(np.median(self._diffs)))
        else:
            bound = EXACT
        if diff < bound and float(cv2.meanStdDev(small)[1][0, 0]) >= MIN_CONTRAST:
            self._last = last  # the repeat is compared no further: the view is `last`
            return True
        self._diffs.append(diff)
        return False


# repeats that show the period of a frame-rate conversion: this many in a row, their gaps
# (frames between two) no more than half as long again as each other, plus one (25 fps
# shown at 30 repeats a frame every 6 frames, or every 5 and 7 in turn as rounding falls;
# a dashcam's dropped frames, filled in, come at no such period); a gap of about twice the
# period is one repeat not found (a repeat coded as a key frame differs the most)
REGULAR_REPEATS = 4
CLOCK_HISTORY = 120  # frames kept whose times the line is fitted to, at most


class ConversionClock:
    """The time each kept frame was taken, from the times frames are shown at (s) and
    which of them are repeats; call `repeat()` or `kept(shown)` once per frame, in order."""

    def __init__(self) -> None:
        self._frames = 0  # frames seen
        self._kept_count = 0
        self._repeats: deque[int] = deque(maxlen=REGULAR_REPEATS)  # their frame numbers
        self._kept: deque[tuple[int, int, float]] = deque(maxlen=CLOCK_HISTORY)
        self._last_shown: float | None = None  # of the last frame kept, its frame number
        self._last_kept = 0
        self._last: float | None = None  # the last time given
        self.rate: float | None = None  # frames/s taken, when the last frame was timed so
        self._since: int | None = None  # the first repeat of the regular run going on

    def repeat(self) -> None:
        self._repeats.append(self._frames)
        self._frames += 1

    def regular(self) -> bool:
        """Whether the last repeats came at one period, and the next is not overdue."""
        if len(self._repeats) < self._repeats.maxlen:  # type: ignore[operator]
            return False
        gaps = np.diff(np.array(self._repeats))
        longest = 1.5 * gaps.min() + 1
        once = gaps <= longest
        twice = ~once & (gaps <= 2 * longest)  # one repeat between was not found
        return bool((once | twice).all() and twice.sum() <= 1
                    and self._frames - self._repeats[-1] <= 2 * gaps[once].max() + 1)

    def kept(self, shown: float) -> float:
        """The time the frame shown at `shown` (s) was taken."""
        slot = (None if self._last_shown is None  # the time a frame is shown for
                else (shown - self._last_shown) / (self._frames - self._last_kept))
        self._last_shown, self._last_kept = shown, self._frames
        self._kept.append((self._frames, self._kept_count, shown))
        self._frames += 1
        self._kept_count += 1
        t, self.rate = shown, None
        regular = slot is not None and slot > 0 and self.regular()
        if not regular:
            self._since = None
        elif self._since is None:
            self._since = self._repeats[0]
        if regular and self._since is not None and slot is not None:
            since = self._since
            run = np.array([(c, s) for f, c, s in self._kept if f >= since])
            if len(run) >= 3:
                b, a = np.polyfit(run[:, 0], run[:, 1], 1)
                t = float(np.clip(a + b * (self._kept_count - 1), shown - slot, shown + slot))
                self.rate = 1.0 / b if b > 0 else None
        if self._last is not None and t <= self._last:
            t = shown if shown > self._last else self._last + 1e-6
        self._last = t
        return t


class RepeatFilter:
    """Frames in order: None for a frame that repeats the last one kept, else the frame at
    the time it was taken (`ConversionClock`; as shown unless the repeats are regular)."""

    def __init__(self) -> None:
        self.detector = RepeatDetector()
        self.clock = ConversionClock()

    def __call__(self, frame: Frame) -> Frame | None:
        if self.detector.is_repeat(frame.image):
            self.clock.repeat()
            return None
        t = self.clock.kept(frame.time)
        return frame if t == frame.time else replace(frame, time=t)
