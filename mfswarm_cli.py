"""The ``mfswarm`` command: one entry point whose subcommands live in the packages that own them.

Each module in ``_COMMAND_MODULES`` exposes ``register(subparsers)``, which adds its subcommands
and sets ``func`` (called with the parsed namespace, returning an exit code). Bad input raises
:class:`mfbase.errors.MfswarmError`; it is printed as one line and the exit code is 2.
"""

from __future__ import annotations

import argparse
import sys

from mfbase.cliutil import register_modules, run_command
from mfbase.version import software_version

# Order is the order of --help. A module that is not there yet is skipped.
_COMMAND_MODULES = ("gcs.cli", "sim.cli", "onboard.cli", "repertoires.cli")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mfswarm",
        description="Multi-function drone swarms: evolve behaviour repertoires, simulate them, "
        "fly them over MAVLink and pick them from a terminal ground station.",
    )
    parser.add_argument("--version", action="version",
                        version=f"mfswarm {software_version()}",
                        help="print the installed mfswarm version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    register_modules(sub, _COMMAND_MODULES)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    return run_command(parser, parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
