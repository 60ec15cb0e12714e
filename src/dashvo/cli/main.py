"""Entry point of the `dashvo` command.

Each subcommand lives in its own module under `dashvo.cli` with two functions:
`add_parser(subparsers)` (cheap: no heavy imports) and `run(args) -> int`.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from dashvo import __version__
from dashvo.errors import DashvoError

# (module under dashvo.cli, in the order `dashvo --help` lists them)
SUBCOMMANDS = [
    "run",
    "demo",
    "synth",
    "evaluate",
    "telemetry",
    "calibrate",
    "refine_focal",
    "config_cmd",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dashvo",
        description="Monocular visual odometry for dashcam, GoPro and robot footage.",
    )
    parser.add_argument("--version", action="version", version=f"dashvo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"dashvo.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"dashvo.cli.{name}":
                continue  # a subcommand not built yet
            raise
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    try:
        return int(args.func(args) or 0)
    except DashvoError as exc:
        print(f"dashvo {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"dashvo {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
