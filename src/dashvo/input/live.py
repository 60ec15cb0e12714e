"""Live sources: a capture device (`/dev/video0`) or a network stream (RTSP, HTTP, UDP, ...),
through PyAV, read once, as the frames come.

With `realtime`, frames are timed by the wall clock: the stream is decoded at its own pace on
a capture thread (an on-demand stream, such as a file served over HTTP, is played at the rate
of its timestamps, as a camera would deliver it) and the pipeline always gets the newest
frame; a frame replaced before the pipeline could take it is dropped and counted. Without it,
every frame is processed and the stream waits for the pipeline (a bounded queue).

Either way Ctrl-C ends the stream cleanly: the run finishes with the frames so far and writes
its outputs (a second Ctrl-C interrupts at once). `describe()` reports frames received,
processed and dropped, and the latency from a frame's arrival to the end of its processing.
"""

from __future__ import annotations

import math
import re
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

import numpy as np

from dashvo.errors import InputError
from dashvo.input.frames import Frame, FrameSource, cpu_cores, stream_display
from dashvo.input.prefetch import prefetch

LIVE_SCHEMES = ("rtsp", "rtsps", "rtmp", "rtmps", "http", "https", "udp", "tcp", "srt", "rtp")
_DEVICE = re.compile(r"^/dev/video\d+$")
OPEN_TIMEOUT_S = 10.0  # to connect and read the stream's header
READ_TIMEOUT_S = 10.0  # without a packet for this long, the stream has ended
_POLL_S = 0.1
_LATENCY_BIN_MS = 1.0
_LATENCY_BINS = 60_000  # a minute at 1 ms; longer latencies count in the last bin


class LiveKind(str, Enum):
    """What a live input is."""

    DEVICE = "device"  # a V4L2 capture device
    NETWORK = "network"  # a URL
    FILE = "file"  # a video file played as if live (realtime runs only)


def live_kind(path: str | Path) -> LiveKind | None:
    """The kind of live input `path` names, or None for a file or folder."""
    text = str(path)
    if _DEVICE.match(text):
        return LiveKind.DEVICE
    scheme, sep, _ = text.partition("://")
    if sep and scheme.lower() in LIVE_SCHEMES:
        return LiveKind.NETWORK
    return None


@dataclass
class LatencyStats:
    """Latencies (s) in 1 ms bins: flat memory however long the stream runs."""

    count: int = 0
    total: float = 0.0
    worst: float = 0.0
    bins: np.ndarray = field(default_factory=lambda: np.zeros(_LATENCY_BINS, np.int64))

    def add(self, seconds: float) -> None:
        self.count += 1
        self.total += seconds
        self.worst = max(self.worst, seconds)
        self.bins[min(int(seconds * 1000 / _LATENCY_BIN_MS), _LATENCY_BINS - 1)] += 1

    def quantile_ms(self, q: float) -> float:
        """Upper edge of the bin holding the q-quantile (ms)."""
        if self.count == 0:
            return math.nan
        k = int(np.searchsorted(np.cumsum(self.bins), q * self.count))
        return (k + 1) * _LATENCY_BIN_MS

    def describe(self) -> dict:
        if self.count == 0:
            return {"frames": 0}
        return {"frames": self.count, "mean_ms": round(1000 * self.total / self.count, 1),
                "p50_ms": self.quantile_ms(0.5), "p95_ms": self.quantile_ms(0.95),
                "max_ms": round(1000 * self.worst, 1)}


class _Newest:
    """A one-frame hand-off from the capture thread: a frame not taken before the next one
    arrives is dropped."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: tuple[Frame, float] | None = None
        self._closed = False
        self._error: BaseException | None = None
        self.dropped = 0

    def put(self, frame: Frame, arrival: float) -> None:
        with self._cond:
            if self._item is not None:
                self.dropped += 1
            self._item = (frame, arrival)
            self._cond.notify()

    def close(self, error: BaseException | None = None) -> None:
        with self._cond:
            self._closed, self._error = True, error
            self._cond.notify()

    def take(self, stop: threading.Event) -> tuple[Frame, float] | None:
        """The newest frame and its arrival time; None once the stream has ended (or `stop`)."""
        with self._cond:
            while self._item is None and not self._closed and not stop.is_set():
                self._cond.wait(_POLL_S)
            item, self._item = self._item, None
            if item is None and self._error is not None:
                raise self._error
            return None if stop.is_set() and item is None else item


class LiveSource(FrameSource):
    """A capture device or network stream, decoded by PyAV; see the module's docstring.
    Frames are numbered in the order they are processed (dropped ones are not numbered), and
    timed by the stream's timestamps (the wall clock where it has none)."""

    kind = "live"

    def __init__(self, path: str, max_width: int, realtime: bool = False,
                 kind: LiveKind | None = None, autorotate: bool = True,
                 square_pixels: bool = True):
        import av

        self._av = av
        self.url = path
        self.live_kind = kind or live_kind(path) or LiveKind.NETWORK
        self.realtime = realtime
        self.received = 0  # frames decoded
        self.processed = 0  # frames the pipeline has finished with
        self.dropped = 0
        self.interrupted = False
        self.latency = LatencyStats()
        self.notes: list[str] = []
        self._used = False
        options = {"rtsp_transport": "tcp"} if path.lower().startswith("rtsp") else {}
        fmt = "v4l2" if self.live_kind is LiveKind.DEVICE else None
        if self.live_kind is LiveKind.FILE and not Path(path).is_file():
            raise InputError(f"{path} not found")
        try:
            self._container = av.open(path, format=fmt, options=options,
                                      timeout=(OPEN_TIMEOUT_S, READ_TIMEOUT_S))
        except (av.error.FFmpegError, OSError, UnicodeDecodeError) as exc:
            raise InputError(f"{path}: the stream could not be opened ({exc})") from exc
        if not self._container.streams.video:
            self._container.close()
            raise InputError(f"{path} has no video stream")
        stream = self._container.streams.video[0]
        width, height = stream.codec_context.width, stream.codec_context.height
        rate = stream.average_rate or stream.guessed_rate
        self._fps = float(rate) if rate else None
        if not width or not height:
            self._container.close()
            raise InputError(f"{path}: the video stream has no frame size")
        display = None
        if autorotate and self.live_kind is LiveKind.FILE:  # a stream is not read twice
            try:
                with av.open(path) as probe:
                    display = stream_display(stream, probe, square_pixels)
            except av.error.FFmpegError:
                pass  # read as stored; the stream's own reading says what is wrong
        if display is None:
            display = stream_display(stream, None, square_pixels)
        super().__init__(Path(path), width, height, max_width, prefetch_frames=4,
                         display=display)

    @property
    def fps(self) -> float | None:
        return self._fps

    def describe(self) -> dict:
        return super().describe() | {
            "path": self.url, "live": self.live_kind.value, "realtime": self.realtime,
            "frames_received": self.received, "frames_processed": self.processed,
            "frames_dropped": self.dropped, "interrupted": self.interrupted,
            "latency": self.latency.describe()}

    # -- reading -------------------------------------------------------------------------

    def __iter__(self) -> Iterator[Frame]:
        if self._used:
            raise InputError(f"{self.url}: a live stream can be read once")
        self._used = True
        return self._deliver()

    def _decoded(self, pace: bool) -> Iterator[tuple[Frame, float]]:
        """(frame, arrival) for every frame of the stream, on the capture thread; with `pace`,
        no frame arrives before its timestamp says (on-demand streams play in real time)."""
        av = self._av
        container = self._container
        try:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            stream.thread_count = cpu_cores()
            start = time.perf_counter()
            t0: float | None = None
            index = 0
            for frame in container.decode(stream):
                now = time.perf_counter()
                t = frame.time
                if t is None:
                    t = now - start
                if t0 is None:
                    t0 = t
                due = start + (t - t0)
                if pace and due > now:
                    time.sleep(due - now)
                    now = due
                image = frame.to_ndarray(format="gray", width=self.decode_size[0],
                                         height=self.decode_size[1], interpolation="AREA")
                self.received += 1
                yield Frame(index, float(t - t0), self.upright(image)), now
                index += 1
        except av.error.FFmpegError as exc:
            if self.received == 0:
                raise InputError(f"{self.url}: no frame could be decoded ({exc})") from exc
            self.notes.append(f"{self.url}: the stream broke off after {self.received} frames "
                              f"({exc})")
        finally:
            container.close()

    def _deliver(self) -> Iterator[Frame]:
        """The frames for the pipeline, renumbered in order of processing, with Ctrl-C ending
        the stream; the latency of a frame ends when the next one is asked for."""
        stop = threading.Event()
        restore = self._catch_interrupt(stop)
        try:
            source = self._realtime(stop) if self.realtime else prefetch(
                lambda: self._decoded(pace=False), self.prefetch_frames, "dashvo-capture")
            for frame, arrival in source:
                if stop.is_set():
                    break
                frame.index = self.processed
                yield frame
                # the pipeline asks for the next frame: this one is done
                self.processed += 1
                self.latency.add(time.perf_counter() - arrival)
                if stop.is_set():
                    break
        finally:
            restore()
            if self.dropped:
                lat = self.latency.describe()
                self.notes.append(
                    f"{self.url}: realtime: {self.dropped} of {self.received} frames dropped "
                    f"(no time to process them); latency mean {lat.get('mean_ms')} ms, "
                    f"95 % within {lat.get('p95_ms')} ms")
            if self.interrupted:
                self.notes.append(f"{self.url}: stopped by Ctrl-C after {self.processed} "
                                  "frames; the outputs hold the frames so far")

    def _realtime(self, stop: threading.Event) -> Iterator[tuple[Frame, float]]:
        """Newest-frame hand-off from a capture thread that keeps the stream's pace."""
        slot = _Newest()

        def capture() -> None:
            try:
                for item in self._decoded(pace=True):
                    if stop.is_set():
                        return
                    slot.put(*item)
                slot.close()
            except BaseException as exc:  # noqa: BLE001 - handed to the consumer
                slot.close(exc)

        thread = threading.Thread(target=capture, name="dashvo-capture", daemon=True)
        thread.start()
        try:
            while (item := slot.take(stop)) is not None:
                yield item
        finally:
            stop.set()
            # a capture thread blocked on the network ends by its read timeout, on its own
            thread.join(2.0)
            self.dropped = slot.dropped

    def _catch_interrupt(self, stop: threading.Event):
        """Make the first Ctrl-C end the stream (main thread only); returns the undo."""
        if threading.current_thread() is not threading.main_thread():
            return lambda: None
        previous = signal.getsignal(signal.SIGINT)

        def on_interrupt(signum, frame) -> None:
            self.interrupted = True
            stop.set()
            signal.signal(signal.SIGINT, previous)  # a second Ctrl-C interrupts at once

        signal.signal(signal.SIGINT, on_interrupt)
        return lambda: signal.signal(signal.SIGINT, previous)
