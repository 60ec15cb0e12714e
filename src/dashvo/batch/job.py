"""One run of a batch: `run_one(job)` writes `job.out` exactly as `dashvo run` does.

This module is the one seam between the batch and how a single run is carried out: the
library call `dashvo.run`, in-process. Nothing else in `dashvo.batch` knows how a run is done;
what a run produced is read back from its `summary.json` (`dashvo.batch.results`). `RunFlags`
carries the options to a worker (a `RunOptions` holds a progress callback, which does not
pickle).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

from dashvo.errors import DashvoError
from dashvo.options import FuseMode, ImuMode, RunOptions, Speedometry

Progress = Callable[[int, "int | None"], None]  # (frames done, frames in all or None)


@dataclass(frozen=True)
class RunFlags:
    """The options of `dashvo run` that a batch passes to every run (paths as given)."""

    camera: str | None = None
    fov: float | None = None
    fps: float | None = None
    config: str | None = None
    preset: str = "paper"
    max_frames: int | None = None
    camera_height: float | None = None
    camera_pitch: float | None = None
    speedometry: Speedometry = Speedometry.AUTO
    gps: str | None = None  # "auto" or a GPS file
    fuse: FuseMode = FuseMode.NONE  # GPS: fuse each run with its GPS (`gps`, default auto)
    imu: ImuMode = ImuMode.OFF  # AUTO: each run's motion windows use its video's gyro

    def to_options(self, progress: Progress | None = None, overwrite: bool = True
                   ) -> RunOptions:
        """The RunOptions of one run (checked as they are made)."""
        return RunOptions(
            camera=self.camera, fov=self.fov, fps=self.fps, config=self.config,
            preset=self.preset, max_frames=self.max_frames, camera_height=self.camera_height,
            camera_pitch=self.camera_pitch, speedometry=self.speedometry, gps=self.gps,
            fuse=self.fuse, imu=self.imu, overwrite=overwrite, progress=progress)


@dataclass(frozen=True)
class Job:
    """One input and the folder its run is written to."""

    input: Path
    out: Path
    flags: RunFlags = field(default_factory=RunFlags)


class Outcome(str, Enum):
    """How a run ended."""

    OK = "ok"
    FAILED = "failed"
    INTERRUPTED = "interrupted"


@dataclass(frozen=True)
class JobOutcome:
    """The end of one run: `error` is a one-line message when it failed; `seconds` wall time
    of the whole run (opening, pipeline, writing)."""

    outcome: Outcome
    error: str | None = None
    seconds: float = 0.0


def run_one(job: Job, progress: Progress | None = None) -> JobOutcome:
    """Run `job` and write its outputs into `job.out` (replacing an earlier run's files there).
    Bad input and internal errors come back as FAILED with one line; Ctrl-C propagates after
    the output folder has been put back as it was."""
    start = time.perf_counter()
    try:
        _run(job, progress)
    except DashvoError as exc:
        return JobOutcome(Outcome.FAILED, _one_line(str(exc)), time.perf_counter() - start)
    except Exception as exc:  # noqa: BLE001 - one broken input must not end the batch
        return JobOutcome(Outcome.FAILED, _one_line(f"internal error: {type(exc).__name__}: "
                                                    f"{exc}"), time.perf_counter() - start)
    return JobOutcome(Outcome.OK, None, time.perf_counter() - start)


def preload() -> None:
    """Import what a run needs (a worker does it once, before its first job)."""
    import dashvo.api  # noqa: F401
    import dashvo.runner  # noqa: F401


def _one_line(text: str) -> str:
    return " ".join(text.split()) or "failed without a message"


def _run(job: Job, progress: Progress | None) -> None:
    """`dashvo.run` into `job.out`, replacing an earlier run's files there."""
    from dashvo.api import run

    run(job.input, out=job.out, options=job.flags.to_options(progress))
