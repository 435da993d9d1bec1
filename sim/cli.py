"""Subcommands owned by ``sim``: ``sim`` (the MAVLink vehicle simulator) and ``bench``."""

from __future__ import annotations

import argparse

from mfbase.cliutil import register_modules


def register(sub: argparse._SubParsersAction) -> None:
    register_modules(sub, ("sim.cli_mavsim", "sim.cli_bench"))
