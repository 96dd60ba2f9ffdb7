"""The `bearing-jax` command line.

Each subcommand is one module of this package exposing `add_parser(subparsers)` (which adds its
parser and sets `func=run` on it) and `run(args) -> int`; `SUBCOMMANDS` lists them in the order
`--help` shows them. Adding a subcommand is one module and one entry here.

Exit codes: 0 success, 1 a run that failed (a non-finite simulation), 2 a usage error (bad option,
bad value, missing directory), 130 interrupted.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import jax

from . import demo, diagnose, frequencies, identify, simulate, sweep
from ._common import PROG, run_guarded

SUBCOMMANDS = [frequencies, simulate, diagnose, identify, sweep, demo]


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand of `SUBCOMMANDS`."""
    from .. import __version__

    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Differentiable simulator of faulty rolling-element bearings.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in SUBCOMMANDS:
        module.add_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line on `argv` (default `sys.argv[1:]`) and return the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help / --version (0) or a usage error (2)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    # The whole command computes in float64, the library's documented accuracy; scoped, so a
    # caller's own JAX setting (main() called from Python) is restored.
    with jax.enable_x64(True):
        return run_guarded(args.func, args)
