"""``python -m sim.mavsim ...`` = ``mfswarm sim ...`` (for use before the CLI is wired)."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    from mfbase.cliutil import standalone
    from sim.cli_mavsim import register

    return standalone(register, argv, "sim")

if __name__ == "__main__":
    sys.exit(main())
