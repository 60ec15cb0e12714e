"""The decode thread: same items in the same order, errors where they belong, no thread left."""

from __future__ import annotations

import threading
import time

import pytest
from conftest import ctrl_c_to_main_thread

from dashvo.input.prefetch import prefetch


def _threads() -> int:
    return sum(t.name == "dashvo-decode" for t in threading.enumerate())


def test_items_in_order_and_thread_gone():
    assert list(prefetch(lambda: iter(range(100)), depth=3)) == list(range(100))
    assert _threads() == 0


def test_producer_runs_at_most_depth_ahead():
    made: list[int] = []

    def gen():
        for i in range(50):
            made.append(i)
            yield i

    it = prefetch(gen, depth=2)
    assert next(it) == 0
    time.sleep(0.3)
    # one taken, two queued, one made and waiting for room
    assert len(made) <= 4
    it.close()


def test_error_of_the_producer_comes_where_the_item_would():
    def gen():
        yield 1
        yield 2
        raise ValueError("damaged")

    it = prefetch(gen)
    assert next(it) == 1 and next(it) == 2
    with pytest.raises(ValueError, match="damaged"):
        next(it)
    assert _threads() == 0


def test_early_stop_closes_the_producer_on_its_thread():
    closed = threading.Event()

    def gen():
        try:
            i = 0
            while True:
                yield i
                i += 1
        finally:
            closed.set()

    for i in prefetch(gen, depth=2):
        if i == 5:
            break
    assert closed.wait(2.0)
    assert _threads() == 0


def test_depth_must_be_positive():
    with pytest.raises(ValueError):
        list(prefetch(lambda: iter([1]), depth=0))


def test_ctrl_c_while_the_producer_stops_is_raised_after_it_has_ended(ctrl_c_raises):
    """A Ctrl-C during the wait for the producer is raised only once it has ended: the caller
    never goes on with it still running (dashvo.interrupts)."""
    stopping = threading.Event()

    def gen():
        yield 0
        stopping.wait(5.0)  # the consumer has stopped: it now waits for this item to end
        ctrl_c_to_main_thread()  # Ctrl-C lands in that wait
        time.sleep(0.5)
        yield 1

    it = prefetch(gen, depth=1)
    assert next(it) == 0
    with pytest.raises(KeyboardInterrupt):
        threading.Timer(0.2, stopping.set).start()
        it.close()
    assert _threads() == 0


def test_a_second_ctrl_c_stops_the_wait_for_the_producer_at_once(ctrl_c_raises):
    stopping = threading.Event()
    ended = threading.Event()

    def gen():
        yield 0
        stopping.wait(5.0)
        for _ in range(2):
            ctrl_c_to_main_thread()
            time.sleep(0.2)
        time.sleep(1.0)
        ended.set()
        yield 1

    it = prefetch(gen, depth=1)
    assert next(it) == 0
    threading.Timer(0.2, stopping.set).start()
    with pytest.raises(KeyboardInterrupt):
        it.close()
    assert not ended.is_set()  # the wait ended before the producer
    assert ended.wait(5.0)
    end = time.monotonic() + 5.0
    while _threads() and time.monotonic() < end:  # it then stops on its own
        time.sleep(0.05)
    assert _threads() == 0
