"""Subcommands owned by ``repertoires``: simulate, evolve, reevaluate, analyze, repertoire."""

from __future__ import annotations

import argparse
import importlib


def register(sub: argparse._SubParsersAction) -> None:
    for name in ("repertoires.cli_simulate", "repertoires.cli_evolve",
                 "repertoires.cli_repertoire", "repertoires.cli_analyze"):
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.register(sub)
