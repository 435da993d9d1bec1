"""Subcommands owned by ``repertoires``: simulate, evolve, reevaluate, analyze, repertoire."""

from __future__ import annotations

import argparse

from mfbase.cliutil import register_modules


def register(sub: argparse._SubParsersAction) -> None:
    register_modules(sub, ("repertoires.cli_simulate", "repertoires.cli_evolve",
                           "repertoires.cli_repertoire", "repertoires.cli_analyze"))
