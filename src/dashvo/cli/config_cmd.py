"""`dashvo config --show`: print the effective configuration as TOML."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("config", help="show the effective configuration",
                       description="Print the effective configuration (preset + --config file) "
                                   "as TOML, ready to edit and pass back with --config.")
    p.add_argument("--show", action="store_true", help="print the configuration (the default)")
    p.add_argument("--config", metavar="FILE", help="TOML file overriding the preset")
    p.add_argument("--preset", default="paper", help="base preset (default: paper)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dashvo.config import config_to_toml, load_config

    cfg = load_config(args.config, args.preset)
    print(config_to_toml(cfg), end="")
    return 0
