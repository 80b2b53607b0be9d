"""The ``promp-predictor`` command line: builds the parser from the subcommand modules and dispatches.

Every error a user can cause (a missing or corrupt file, NaN in the data,
mismatched DoFs, an unknown method or parameter) exits with status 2 and one
line on stderr. What the subcommands share is in :mod:`promp_predictor_ros.cli_support`.
"""

from __future__ import annotations

import argparse
import sys

from . import library_commands
from .cli_support import OneLineErrorParser, UsageError, import_command_module
from .core import LibraryFormatError
from .core.datasets import DataError

#: Subcommands added by their own modules with ``register(subparsers)``, besides the core's ``train`` and
#: ``evaluate`` (:mod:`.library_commands`). They are imported when the parser is built; one whose
#: dependencies (rosbags, matplotlib, ...) are missing still parses, and exits 2 naming what is missing,
#: so the core's commands work without them.
SUBCOMMAND_MODULES = {"experiments": "experiments", "benchmark": "lasa", "bench": "bench",
                      "replay": "replay_command"}


def _unavailable(message: str):
    def run(args) -> int:
        raise UsageError(message)
    return run


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(prog="promp-predictor",
                                description="Train ProMP libraries and predict how movements continue "
                                            "(Oikonomou et al., ICDL 2024).")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=OneLineErrorParser)
    library_commands.register(commands)
    for command, name in SUBCOMMAND_MODULES.items():
        try:
            module = import_command_module(name)
        except UsageError as error:
            unavailable = commands.add_parser(command, help=f"unavailable: {error}")
            unavailable.add_argument("arguments", nargs=argparse.REMAINDER)
            unavailable.set_defaults(func=_unavailable(f"{command}: {error}"))
            continue
        module.register(commands)
    return parser


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except (UsageError, DataError, LibraryFormatError, ValueError) as error:
        print(f"promp-predictor: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"promp-predictor: error: {error.filename or ''}: {error.strerror or error}", file=sys.stderr)
        return 2
    except MemoryError:
        print("promp-predictor: error: out of memory (the data or the options ask for more than this machine has)",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("promp-predictor: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
