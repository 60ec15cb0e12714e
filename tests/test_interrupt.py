"""Ctrl-C: exit code 130, one line, no traceback (also from synth's worker pool and from the run
inside demo), and the output folder as it was before."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from conftest import sigint_as_in_a_terminal


def _start(*args: str) -> subprocess.Popen:
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.Popen([sys.executable, "-m", "dashvo.cli.main", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=sigint_as_in_a_terminal)


def _wait_for(proc: subprocess.Popen, text: str, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    for line in proc.stdout:  # pragma: no branch - ends at the line or at exit
        if text in line or time.monotonic() > end:
            return


def test_ctrl_c_in_synth_worker_pool(tmp_path):
    out = tmp_path / "drive"
    proc = _start("synth", "--out", str(out), "--duration", "60", "--workers", "2", "--quiet")
    time.sleep(3.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert len(err.strip().splitlines()) == 1 and err.strip().endswith("interrupted"), err
    assert not out.exists()


def test_ctrl_c_in_the_run_inside_demo(tmp_path):
    out = tmp_path / "demo"
    proc = _start("demo", "--out", str(out), "--duration", "12", "--fps", "10")
    _wait_for(proc, "demo: dashvo run")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and err.strip().endswith("interrupted")
    assert not out.exists()
