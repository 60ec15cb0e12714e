"""The scale-out executor: every job a Ray task (`pip install "dashvo[ray]"`).

`address`: None or "local" starts a Ray instance on this machine with `workers` CPUs (or uses
the one this process has already started); "auto" joins the cluster running here (`ray start
--head`); "HOST:PORT" or "ray://HOST:PORT" a remote one. Each task takes one CPU and writes
its run folder itself, so the batch folder and the inputs must be at the same path on every
node. Frame counts come back through a small actor (no CPU of its own), once a second per run.
"""

from __future__ import annotations

import logging
import socket
import time
from typing import Any

from dashvo.batch.events import Events, Task, run_guarded, throttled
from dashvo.batch.job import Job, JobOutcome, Outcome
from dashvo.errors import DashvoError

STOP_WAIT_S = 20.0
# ray.init retries an address that does not answer for minutes: a plain TCP connect first
REACH_TIMEOUT_S = 5.0


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise DashvoError('--ray needs Ray: pip install "dashvo[ray]"') from None
    return ray


class _Frames:
    """The latest (done, total) frames of each running job (a Ray actor)."""

    def __init__(self) -> None:
        self.latest: dict[int, tuple[int, int | None]] = {}

    def put(self, index: int, done: int, total: int | None) -> None:
        self.latest[index] = (done, total)

    def take(self) -> dict[int, tuple[int, int | None]]:
        out, self.latest = self.latest, {}
        return out


def _execute(index: int, job: Job, frames: Any) -> JobOutcome:
    def send(done: int, total: int | None) -> None:
        frames.put.remote(index, done, total)

    return run_guarded(job, throttled(send, every_s=1.0))


class RayPool:
    """Run tasks as Ray tasks; `run` blocks until every task has ended."""

    def __init__(self, address: str | None, workers: int):
        self.address = None if address in (None, "local") else address
        self.workers = max(1, workers)

    def _connect(self, ray: Any) -> bool:
        """Start or join Ray; True when this call did (and so shuts it down after)."""
        if ray.is_initialized():
            return False
        kwargs: dict[str, Any] = dict(include_dashboard=False, logging_level=logging.ERROR,
                                      log_to_driver=False, configure_logging=True)
        if self.address is None:
            kwargs["num_cpus"] = self.workers
        elif self.address != "auto":
            check_reachable(self.address)
        try:
            ray.init(address=self.address, **kwargs)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = self.address or "a local instance"
            raise DashvoError(f"cannot start or reach Ray at {where}: "
                              f"{' '.join(str(exc).split())}") from exc
        return True

    def run(self, tasks: list[Task], events: Events) -> None:
        """Run every task on Ray, reporting progress and outcomes to `events`."""
        ray = _import_ray()
        started = self._connect(ray)
        remote = ray.remote(num_cpus=1, max_retries=0)(_execute)
        refs: dict[Any, int] = {}
        try:
            frames = ray.remote(num_cpus=0)(_Frames).remote()
            refs = {remote.remote(i, job, frames): i for i, job in tasks}
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1, timeout=0.5)
                for i, (n, total) in ray.get(frames.take.remote()).items():
                    if i in refs.values():
                        events.progress(i, n, total)
                for ref in done:
                    events.finished(refs.pop(ref), self._outcome(ray, ref))
        except KeyboardInterrupt:
            self._interrupt(ray, refs, events)
            raise
        finally:
            if started:
                ray.shutdown()

    @staticmethod
    def _outcome(ray: Any, ref: Any) -> JobOutcome:
        try:
            return ray.get(ref)
        except ray.exceptions.TaskCancelledError:
            return JobOutcome(Outcome.INTERRUPTED, "interrupted")
        except ray.exceptions.RayError as exc:  # a worker or node died under it
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            return JobOutcome(Outcome.FAILED, f"Ray task failed: {first}")

    def _interrupt(self, ray: Any, refs: dict[Any, int], events: Events) -> None:
        """Ctrl-C: cancel every task (a running one puts its folder back), wait for them."""
        for ref in refs:
            ray.cancel(ref, force=False)
        end = time.monotonic() + STOP_WAIT_S
        while refs and time.monotonic() < end:
            done, _ = ray.wait(list(refs), num_returns=len(refs), timeout=0.5)
            for ref in done:
                events.finished(refs.pop(ref), self._outcome(ray, ref))
        for i in refs.values():
            events.finished(i, JobOutcome(Outcome.INTERRUPTED, "interrupted"))


def host_port(address: str) -> tuple[str, int]:
    """(host, port) of a Ray address "HOST:PORT" or "ray://HOST:PORT" (Ray's client port
    10001 when a ray:// address gives none); DashvoError when it is not one."""
    rest = address[len("ray://"):] if address.startswith("ray://") else address
    host, sep, port = rest.rpartition(":")
    if not sep:
        if address.startswith("ray://") and rest:
            return rest, 10001
        raise DashvoError(f"Ray address {address!r} is not HOST:PORT, ray://HOST:PORT, "
                          "auto or local")
    host = host.strip("[]")  # an IPv6 literal
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise DashvoError(f"Ray address {address!r} is not HOST:PORT, ray://HOST:PORT, "
                          "auto or local")
    return host, int(port)


def check_reachable(address: str, timeout: float = REACH_TIMEOUT_S) -> None:
    """DashvoError unless something accepts a TCP connection at the Ray `address` within
    `timeout` s (no host, nothing listening, a firewall)."""
    host, port = host_port(address)
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except OSError as exc:
        reason = "timed out" if isinstance(exc, TimeoutError) else \
            (exc.strerror or str(exc) or type(exc).__name__)
        raise DashvoError(f"cannot reach Ray at {address}: {reason} (is `ray start --head` "
                          f"running there, and is port {port} open?)") from exc
