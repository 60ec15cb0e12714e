"""`dashvo batch`: many inputs, one `dashvo run` each, on local worker processes or Ray."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from dashvo.cli.run_options import add_run_options
from dashvo.validate import flag

if TYPE_CHECKING:
    from dashvo.batch.batch import BatchProgress


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "batch", help="run many videos, image folders or KITTI sequences, one run each",
        description="Run every input into OUT/<name>/, written exactly as `dashvo run` writes "
                    "it, on local worker processes or Ray tasks. Runs that are complete from an "
                    "earlier batch with the same input and options are skipped; OUT/batch.csv "
                    "and OUT/batch.jsonl have one line per input. Exit code 1 when a run "
                    "failed.")
    p.add_argument("inputs", nargs="*", metavar="INPUT",
                   help="video file, image folder, KITTI sequence, or a folder to search for "
                        "them")
    p.add_argument("--list", metavar="FILE",
                   help="a file of inputs, one a line (relative to the file's folder)")
    p.add_argument("--recursive", "-r", action="store_true",
                   help="search the folders below a folder input too")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="batch folder: one run folder per input, batch.csv, batch.jsonl")
    p.add_argument("--workers", type=flag(1, 1024, integer=True), metavar="N",
                   help="runs at once (default: the number of cores; with --ray, the CPUs of "
                        "a local Ray instance)")
    p.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                   help="run on Ray: no value or 'local' starts an instance here, 'auto' joins "
                        "the cluster this machine is in (ray start), or HOST:PORT")
    g = p.add_argument_group("options of every run (as for dashvo run)")
    add_run_options(g)
    p.add_argument("--quiet", "-q", action="store_true",
                   help="no progress; only a failure's summary line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dashvo.batch.batch import Executor, run_batch
    from dashvo.batch.inputs import find_inputs, read_list
    from dashvo.batch.job import RunFlags
    from dashvo.batch.results import CSV_NAME, RunStatus
    from dashvo.errors import InputError
    from dashvo.input.frames import cpu_cores
    from dashvo.options import FuseMode, ImuMode, Speedometry

    if args.ray not in (None, "local", "auto") and Path(args.ray).exists():
        raise InputError(f"--ray {args.ray}: that is a file, not a Ray address; write the "
                         "inputs first, or --ray local, --ray auto, --ray HOST:PORT")
    if not args.inputs and not args.list:
        raise InputError("give the inputs (INPUT... or --list FILE)")
    inputs = find_inputs([Path(p) for p in args.inputs], args.recursive)
    if args.list:
        inputs += find_inputs(read_list(args.list), args.recursive, missing_ok=True)
        inputs = find_inputs(inputs, missing_ok=True)  # each once
    flags = RunFlags(camera=args.camera, fov=args.fov, fps=args.fps, config=args.config,
                     preset=args.preset, max_frames=args.max_frames,
                     camera_height=args.camera_height, camera_pitch=args.camera_pitch,
                     speedometry=Speedometry(args.speedometry), gps=args.gps,
                     fuse=FuseMode(args.fuse), imu=ImuMode(args.imu))
    workers = args.workers or cpu_cores()
    if args.ray is not None:
        from dashvo.batch.ray_pool import RayPool, check_reachable

        if args.ray not in ("local", "auto"):
            check_reachable(args.ray)  # before the batch folder is made or touched
        executor: Executor = RayPool(args.ray, workers)
    else:
        from dashvo.batch.local import LocalPool

        executor = LocalPool(workers)
    out = Path(args.out)
    update, close = _progress(args.quiet)
    try:
        report = run_batch(inputs, out, flags, executor, update)
    finally:
        close()
    failed = report.count(RunStatus.FAILED)
    counts = (f"{report.count(RunStatus.OK)} ran, {report.count(RunStatus.SKIPPED)} "
              f"complete before, {failed} failed of {len(report.rows)}")
    if failed:
        first = next(r for r in report.rows if r.status == RunStatus.FAILED)
        print(f"dashvo batch: {counts} (first: {first.name}: {first.error}); see "
              f"{out / CSV_NAME}", file=sys.stderr)
        return 1
    if not args.quiet:
        print(f"dashvo batch: {counts}; table in {out / CSV_NAME}")
    return 0


def _progress(quiet: bool) -> tuple[Callable[[BatchProgress], None] | None,
                                   Callable[[], None]]:
    """(observer, close): a bar over runs and frames with ETA on a terminal; otherwise a line
    on stderr as each run ends; nothing when quiet."""
    if quiet:
        return None, lambda: None
    if not sys.stderr.isatty():
        last = [0]

        def log(p: BatchProgress) -> None:
            if p.runs_done > last[0]:
                last[0] = p.runs_done
                print(f"dashvo batch: {p.runs_done}/{p.runs_total} runs ended"
                      + (f" ({p.failed} failed)" if p.failed else ""), file=sys.stderr)

        return log, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=None, unit="frame", dynamic_ncols=True, leave=False, file=sys.stderr)

    def update(p: BatchProgress) -> None:
        if p.frames_total is not None and p.frames_total != bar.total:
            bar.total = max(p.frames_total, p.frames_done)
        bar.set_description(f"runs {p.runs_done}/{p.runs_total}"
                            + (f", {p.failed} failed" if p.failed else ""), refresh=False)
        bar.update(p.frames_done - bar.n)

    return update, bar.close
