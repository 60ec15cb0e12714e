"""Run a frame generator on its own thread, a bounded number of items ahead of its consumer.

Decoding (PyAV, libswscale) and image reading (OpenCV) release the GIL, so the next frames
are decoded on the second core while the pipeline works on the current one. The queue is
bounded: memory stays that of `depth` frames however slow the consumer is.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterator
from typing import TypeVar

from dashvo.interrupts import wait_holding_ctrl_c

T = TypeVar("T")

_DONE = object()  # the producer's last item: the generator ended
_POLL_S = 0.1  # how often a blocked producer looks whether the consumer has gone


class _Raised:
    """An exception of the producer, carried to the consumer."""

    def __init__(self, exc: BaseException):
        self.exc = exc


# C901 (complexity) accepted: the producer thread and its shutdown read best in one place
def prefetch(  # noqa: C901
        make: Callable[[], Iterator[T]], depth: int = 4, name: str = "dashvo-decode"
) -> Iterator[T]:
    """Yield the items of `make()`, produced on a daemon thread at most `depth` ahead.

    Exceptions of the producer are raised in the consumer, where the item would have come.
    When the consumer stops early (break, close, garbage collection), the producer is told to
    stop, its generator is closed on its own thread (files and decoders are released) and the
    thread is joined.
    """
    if depth < 1:
        raise ValueError("prefetch depth must be at least 1")
    items: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    ended = threading.Event()  # the producer has closed its generator

    def put(item: object) -> bool:
        while not stop.is_set():
            try:
                items.put(item, timeout=_POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            gen = make()
            try:
                for item in gen:
                    if not put(item):
                        return
                put(_DONE)
            except BaseException as exc:  # noqa: BLE001 - handed to the consumer
                put(_Raised(exc))
            finally:
                close = getattr(gen, "close", None)
                if close is not None:
                    close()
        finally:
            ended.set()

    thread = threading.Thread(target=produce, name=name, daemon=True)
    try:
        thread.start()
        while True:
            item = items.get()
            if item is _DONE:
                return
            if isinstance(item, _Raised):
                raise item.exc
            yield item
    finally:
        stop.set()
        _wait_for(thread, ended, items)


def _wait_for(thread: threading.Thread, ended: threading.Event, items: queue.Queue) -> None:
    """Wait for a told-to-stop producer to end (within an item and a poll), a first Ctrl-C
    held until it has (dashvo.interrupts); it is waited for on `ended`, not on the thread."""
    if thread.ident is None:  # it never started
        return

    def step() -> bool:
        if ended.is_set():
            return True
        try:  # unblock a producer waiting on a full queue
            items.get_nowait()
        except queue.Empty:
            ended.wait(_POLL_S)
        return False

    wait_holding_ctrl_c(step)
    thread.join()
