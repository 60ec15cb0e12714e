"""The pipeline's worker threads are stopped only once their work has ended, even when a
Ctrl-C lands during the wait (a thread inside OpenCV at interpreter exit aborts the process)."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest
from conftest import ctrl_c_to_main_thread

from dashvo.pipeline import _stop_worker


def test_ctrl_c_during_the_wait_is_raised_after_the_running_job_has_ended(ctrl_c_raises):
    ex = ThreadPoolExecutor(1, thread_name_prefix="dashvo-test-worker")
    ended = threading.Event()

    def job() -> None:
        time.sleep(0.2)
        ctrl_c_to_main_thread()  # Ctrl-C while the main thread waits for this job
        time.sleep(0.5)
        ended.set()

    ex.submit(job)
    with pytest.raises(KeyboardInterrupt):
        _stop_worker(ex)
    assert ended.is_set()
    assert not any(t.name.startswith("dashvo-test-worker") for t in threading.enumerate())


def test_a_second_ctrl_c_stops_the_wait_at_once(ctrl_c_raises):
    ex = ThreadPoolExecutor(1)
    ended = threading.Event()

    def job() -> None:
        for _ in range(2):
            time.sleep(0.2)
            ctrl_c_to_main_thread()
        time.sleep(1.0)
        ended.set()

    ex.submit(job)
    with pytest.raises(KeyboardInterrupt):
        _stop_worker(ex)
    assert not ended.is_set()  # the wait ended before the job
    ex.shutdown()
    assert ended.is_set()


def test_stopped_without_interrupt_after_its_jobs():
    ex = ThreadPoolExecutor(1)
    done: list[int] = []
    for i in range(3):
        ex.submit(lambda i=i: (time.sleep(0.05), done.append(i)))
    _stop_worker(ex)
    assert done == [0, 1, 2]
    with pytest.raises(RuntimeError):
        ex.submit(lambda: None)  # shut down


_CHILD = """
import signal, sys, threading
from concurrent.futures import ThreadPoolExecutor
import cv2, numpy as np
from dashvo.pipeline import _stop_worker
signal.signal(signal.SIGINT, signal.default_int_handler)
img = np.zeros((2000, 2000), np.uint8)
def job():
    for i in range(150):  # short OpenCV calls, each releasing and taking back the GIL
        cv2.blur(img, (151, 151))
        if i == 10:  # Ctrl-C while the main thread waits for this job
            signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
ex = ThreadPoolExecutor(1)
ex.submit(job)
try:
    _stop_worker(ex)
except KeyboardInterrupt:
    print("interrupted", file=sys.stderr)
"""


def test_the_interpreter_exits_cleanly_after_a_ctrl_c_during_the_stop():
    """What CI saw from a batch worker: with ThreadPoolExecutor.shutdown in place of
    `_stop_worker`, this child aborts ("terminate called without an active exception",
    SIGABRT): its job's thread takes the GIL back inside OpenCV while the interpreter
    finalizes."""
    proc = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip() == "interrupted", proc.stderr
