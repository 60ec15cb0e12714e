"""Waiting for a thread's work to end across a Ctrl-C.

A thread that takes the GIL back inside OpenCV while the interpreter exits aborts the
process ("terminate called without an active exception"), so after a Ctrl-C the pipeline
waits for its threads' work to end before it lets the interrupt go on. The waits are on
Events and Futures, never on the threads themselves: a Thread.join (or is_alive, or
ThreadPoolExecutor.shutdown) that a KeyboardInterrupt interrupts marks the thread as ended
while it still runs (CPython 3.11, threading.py, bpo-45274).
"""

from __future__ import annotations

from collections.abc import Callable


def wait_holding_ctrl_c(step: Callable[[], bool]) -> None:
    """Call `step` (a short wait that returns True once the work has ended) until it returns
    True. A first Ctrl-C meanwhile is held and raised after that; a second is raised at once
    (the user insists, and a network read may block for its timeout)."""
    held: KeyboardInterrupt | None = None
    while True:
        try:
            if step():
                break
        except KeyboardInterrupt as exc:
            if held is not None:
                raise
            held = exc
    if held is not None:
        raise held
