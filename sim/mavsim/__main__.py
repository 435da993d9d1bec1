"""``python -m sim.mavsim ...`` = ``mfswarm sim ...`` (for use before the CLI is wired)."""

from __future__ import annotations

import argparse
import sys

from onboard.errors import MfswarmError


def main(argv: list[str] | None = None) -> int:
    from sim.cli_mavsim import register

    parser = argparse.ArgumentParser(prog="python -m sim.mavsim")
    sub = parser.add_subparsers(dest="command")
    register(sub)
    args = parser.parse_args(["sim", *(sys.argv[1:] if argv is None else argv)])
    try:
        return int(args.func(args) or 0)
    except MfswarmError as exc:
        print(f"mfswarm sim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
