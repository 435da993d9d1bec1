"""The `mfswarm` command: one entry point, subcommands dispatched to the packages that own them."""
from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    from sim.cli import main as _main  # placeholder until the full dispatcher lands

    return _main(argv)


if __name__ == "__main__":
    sys.exit(main())
