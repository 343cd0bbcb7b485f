"""mixture: train robot teams to act and communicate from demonstrations (MixTURE, TorchRL-native).

Each subcommand lives in its own module of ``mixture.cli`` with a ``register(subparsers)`` function that
adds its parser and sets ``func`` (called with the parsed namespace; returns an exit code). Bad input
(:class:`mixture.errors.InputError`, a missing or existing file) is one line on stderr and exit status 2;
any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: Modules of ``mixture.cli`` that define subcommands, in the order ``mixture --help`` lists them.
COMMAND_MODULES = ["envs", "demos", "expert", "train", "study", "play"]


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
    from mixture.errors import InputError

    try:
        return int(args.func(args) or 0)
    except (InputError, FileNotFoundError, FileExistsError) as err:  # bad input: one clear line, status 2
        print(f"mixture {args.command}: error: {err}", file=sys.stderr)
        return 2
    # anything else is a bug: it propagates with its traceback (status 1)


if __name__ == "__main__":
    sys.exit(main())
