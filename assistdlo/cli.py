"""``assistdlo``: one command-line tool, one subcommand per capability.

The CLI is thin: each subcommand lives in :mod:`assistdlo.commands` as a
module with ``register(subparsers)``, which adds its parser and sets
``func(args) -> int``. All logic is in the library, where tests reach it.
Errors of the project's hierarchy print as one line on stderr and exit 2.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys
from collections.abc import Sequence

from assistdlo import __version__
from assistdlo.errors import AssistDLOError

#: Subcommand modules, in the order ``assistdlo --help`` lists them.
COMMANDS: tuple[str, ...] = (
    "demo",
    "perceive",
    "sim",
    "assist",
    "replay",
    "trials",
    "prompts",
    "recover",
    "study",
    "online",
    "calibrate",
    "params",
)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="assistdlo",
        description="Assistive teleoperation of ropes and cables: perception, shared "
        "autonomy, replay of logged trials and rope calibration.",
    )
    parser.add_argument("--version", action="version", version=f"assistdlo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in available_commands():
        importlib.import_module(f"assistdlo.commands.{name}").register(sub)
    return parser


def available_commands() -> list[str]:
    """The subcommands whose modules are installed (a capability may not have landed yet)."""
    return [
        name for name in COMMANDS if importlib.util.find_spec(f"assistdlo.commands.{name}") is not None
    ]


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``assistdlo`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except AssistDLOError as err:
        print(f"assistdlo {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"assistdlo {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (e.g. `assistdlo params | head`): not an error of ours;
        # point stdout at devnull so the interpreter's final flush does not fail again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
