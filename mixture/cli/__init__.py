"""mixture: train robot teams to act and communicate from demonstrations (MixTURE, TorchRL-native).

Each subcommand lives in its own module of ``mixture.cli`` with a ``register(subparsers)`` function that
adds its parser and sets ``func`` (called with the parsed namespace; returns an exit code).
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: Modules of ``mixture.cli`` that define subcommands, in the order ``mixture --help`` lists them.
COMMAND_MODULES = ["envs", "demos", "expert", "train", "play"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mixture", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"mixture.cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as err:  # bad input: one clear line, no traceback
        print(f"mixture {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
