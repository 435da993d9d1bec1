"""Subcommands owned by ``sim``: ``sim`` (the MAVLink vehicle simulator) and ``bench``."""

from __future__ import annotations

import argparse
import importlib


def register(sub: argparse._SubParsersAction) -> None:
    for name in ("sim.cli_mavsim", "sim.cli_bench"):
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.register(sub)
