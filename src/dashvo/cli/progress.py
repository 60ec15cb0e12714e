"""A progress bar for long runs: frames/s and ETA on a terminal, silent otherwise."""

from __future__ import annotations

import sys
from collections.abc import Callable


def make_progress(desc: str, quiet: bool) -> tuple[Callable[[int, int | None], None],
                                                    Callable[[], None]]:
    """(update(done, total), close()) for a tqdm bar; no-ops when quiet or not a TTY."""
    if quiet or not sys.stderr.isatty():
        return (lambda done, total: None), (lambda: None)
    from tqdm import tqdm

    bar = None

    def update(done: int, total: int | None) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=desc, unit="frame", dynamic_ncols=True, leave=False)
        bar.update(done - bar.n)

    def close() -> None:
        if bar is not None:
            bar.close()

    return update, close
