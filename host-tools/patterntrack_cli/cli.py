"""Entry point of the `patterntrack` command. Each command lives in its own module
with `register(subparsers)`; the module sets `func` on its parser."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# Command modules, in the order `patterntrack --help` lists them.
COMMANDS = [
    "demo",
    "calibrate",
    "flash",
    "pair",
    "track",
    "record",
    "replay",
    "simulate",
    "eval",
    "bench",
]


# Exit statuses: 0 done, 1 a failure the message explains, 2 a usage error (argparse's
# own status for unknown options and missing arguments), 130 interrupted (Ctrl-C),
# 141 the output pipe closed early (as a shell reports SIGPIPE, e.g. `... | head`).
EXIT_FAILURE, EXIT_USAGE, EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 1, 2, 130, 141


class CommandError(Exception):
    """A failure the user can act on: printed as one line, exit status 1."""


class UsageError(CommandError):
    """The command line itself is wrong (a missing or conflicting option): exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="patterntrack",
        description="PatternTrack host tools: peer AR device poses from LiDAR dot patterns.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        importlib.import_module(f"patterntrack_cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UsageError as e:
        print(f"patterntrack {args.command}: {e} (see `patterntrack {args.command} --help`)",
              file=sys.stderr)  # fmt: skip
        return EXIT_USAGE
    except CommandError as e:
        print(f"patterntrack {args.command}: {e}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print(f"patterntrack {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # The reader went away (`patterntrack simulate | head`): nothing more to say to
        # it; point stdout at /dev/null so the interpreter's final flush stays quiet.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE


if __name__ == "__main__":
    # `python -m patterntrack_cli.cli`: run the package's own module, whose CommandError
    # the commands raise (this file as __main__ is a second copy of it).
    from patterntrack_cli.cli import main as package_main

    sys.exit(package_main())
