"""Helpers shared by the packages' command-line modules."""

from __future__ import annotations

import argparse
import importlib


def register_modules(sub: argparse._SubParsersAction, names: tuple[str, ...]) -> None:
    """Import each module in ``names`` and call its ``register(sub)``; a module that is not
    there (an optional part of the build) is skipped, any other import error is raised."""
    for name in names:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.register(sub)
