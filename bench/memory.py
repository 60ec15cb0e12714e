"""Peak resident memory of the running process, for the benches' child processes."""

from __future__ import annotations

import resource


def peak_rss_mb() -> float:
    """This process's peak resident memory (MB). Linux's VmHWM belongs to the process's own
    memory map; ru_maxrss survives exec, so a child started by a parent that had just encoded
    the bench's 4K clip (1.3 GB) reported the parent's peak as its own."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
