"""Helpers shared by the packages' command-line modules."""

from __future__ import annotations

import argparse
import asyncio
import importlib
import os
import signal
from pathlib import Path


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


def run_command(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """Run a parsed subcommand the way every mfswarm entry point does: bad input
    (:class:`mfbase.errors.MfswarmError`) is one line on stderr and exit code 2, Ctrl-C is
    exit code 130, no subcommand prints the help (exit 2)."""
    import sys

    from mfbase.errors import MfswarmError

    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    name = getattr(args, "command", None) or parser.prog
    try:
        return int(args.func(args) or 0)
    except MfswarmError as exc:
        print(f"mfswarm {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mfswarm {name}: interrupted", file=sys.stderr)
        return 130


def standalone(register, argv: list[str] | None, command: str | None = None) -> int:  # noqa: ANN001
    """``python -m PACKAGE.cli_X ...``: the subcommands of one ``register`` function, run as
    the ``mfswarm`` dispatcher runs them. With ``command``, argv is that subcommand's flags."""
    import sys

    parser = argparse.ArgumentParser(prog="mfswarm")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    register(sub)
    argv = list(sys.argv[1:] if argv is None else argv)
    return run_command(parser, parser.parse_args([command, *argv] if command else argv))


def check_output_path(path: str | os.PathLike[str], flag: str) -> Path:
    """Refuse an output file that cannot be written, before any work is done: its directory
    missing or not writable, or the path itself a directory. Returns the path.

    Raises:
        MfswarmError: naming ``flag``, the path and what to do.
    """
    from mfbase.errors import MfswarmError

    p = Path(path)
    d = p.parent if str(p.parent) else Path(".")
    if p.is_dir():
        raise MfswarmError(f"{flag} {p}: is a directory; give a file name")
    if not d.is_dir():
        raise MfswarmError(f"{flag} {p}: directory {d} does not exist; create it first "
                           f"(mkdir -p {d}) or choose another path")
    if not os.access(d, os.W_OK | os.X_OK):
        raise MfswarmError(f"{flag} {p}: directory {d} is not writable; choose another path")
    return p


def stop_event_on_signals(loop: asyncio.AbstractEventLoop | None = None) -> asyncio.Event:
    """An event set by SIGINT or SIGTERM, for the asyncio services (simulator, onboard node,
    headless ground station) to shut down cleanly instead of dying mid-write. Where the loop
    cannot take signal handlers (not the main thread, Windows) the event is only set by the
    caller. Call from inside the running loop."""
    loop = loop or asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (NotImplementedError, RuntimeError, ValueError):
            pass
    return stop


def parse_speed(text: str) -> float:
    """A ``--speed`` value: simulated seconds per wall second, > 0; ``max`` or ``0`` means as
    fast as possible (``inf``, lockstep only). An argparse ``type``."""
    t = str(text).strip().lower()
    if t in ("max", "0", "0.0", "inf"):
        return float("inf")
    try:
        v = float(t)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a number > 0 or 'max', got {text!r}") from None
    if not v > 0 or v != v:
        raise argparse.ArgumentTypeError(f"expected a number > 0 or 'max', got {text!r}")
    return v


def speed_text(speed: float) -> str:
    """``--speed`` as a command line takes it (``max`` for as fast as possible)."""
    return "max" if speed == float("inf") else f"{speed:g}"
