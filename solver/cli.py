"""Command-line entry point `vecomp` (subcommands are added by the service/CLI work)."""

from __future__ import annotations

import argparse
import sys

from solver import __version__


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="vecomp", description=__doc__)
    parser.add_argument("--version", action="version", version=f"vecomp {__version__}")
    parser.parse_args(argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
