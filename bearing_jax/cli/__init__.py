"""The `bearing-jax` command line.

Each subcommand is one module of this package exposing `add_parser(subparsers)` (which adds its
parser and sets `func=run` on it) and `run(args) -> int`; `SUBCOMMANDS` lists them in the order
`--help` shows them. Adding a subcommand is one module and one entry here.

Exit codes: 0 success, 1 a run that failed (a non-finite simulation), 2 a usage error (bad option,
bad value, missing directory), 130 interrupted. Every usage error, argparse's included, ends in
one line `bearing-jax: error: <message>` on stderr that names the option or file.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import jax

from ..compile_cache import use_compilation_cache
from ..devices import use_every_core
from . import demo, diagnose, frequencies, identify, simulate, sweep
from ._common import EXIT_USAGE, PROG, option_names, run_guarded

SUBCOMMANDS = [frequencies, simulate, diagnose, identify, sweep, demo]


class Parser(argparse.ArgumentParser):
    """argparse's parser, its errors in the form of every other: the usage, then
    `bearing-jax: error: <message>` (argparse writes `bearing-jax COMMAND: error:`)."""

    def error(self, message: str):
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{PROG}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand of `SUBCOMMANDS`."""
    from .. import __version__

    parser = Parser(
        prog=PROG,
        description="Differentiable simulator of faulty rolling-element bearings.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in SUBCOMMANDS:
        module.add_parser(subparsers)
    return parser


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (action,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _values_joined(argv: list[str], parser: argparse.ArgumentParser) -> list[str]:
    """`argv` with each value that starts with "-" joined to its option (`--rpm -5` becomes
    `--rpm=-5`, `--depths-um -1,2` `--depths-um=-1,2`), which argparse would otherwise take for
    an option and answer "expected one argument"; the checks then name the option."""
    options = set()
    for sub in _subparsers(parser).values():
        for action in sub._actions:
            if action.nargs is None and action.option_strings:
                options.update(o for o in action.option_strings if o.startswith("--"))
    taken = {o for sub in _subparsers(parser).values() for o in sub._option_string_actions}
    out, i = [], 0
    while i < len(argv):
        token = argv[i]
        value = argv[i + 1] if i + 1 < len(argv) else None
        if token in options and value and value.startswith("-") and value not in taken:
            out.append(f"{token}={value}")
            i += 2
        else:
            out.append(token)
            i += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line on `argv` (default `sys.argv[1:]`) and return the exit code.

    Without `argv` this is the process's command (the `bearing-jax` script, `python -m
    bearing_jax.cli`): before JAX starts, it gives JAX one CPU device per core
    (`bearing_jax.devices.use_every_core`, unless `XLA_FLAGS` names a device count), so that
    sweeps and batches run on every core, and it keeps compiled programs on disk between runs
    (`bearing_jax.compile_cache.use_compilation_cache`, unless `JAX_COMPILATION_CACHE_DIR` is
    set), so that a second run of the same shapes skips most of its compilation. Called with
    `argv` from Python, it leaves the process's settings alone.
    """
    if argv is None:
        use_every_core()
        use_compilation_cache()
    parser = build_parser()
    argv = _values_joined(list(sys.argv[1:] if argv is None else argv), parser)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help / --version (0) or a usage error (2)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    # The library's messages name the options the run used: those typed or defaulted (a value
    # read from a recording instead, e.g. its sample rate, keeps the library's name).
    names = option_names(_subparsers(parser)[args.command])
    args.option_names = {k: v for k, v in names.items() if getattr(args, k, None) is not None}
    # The whole command computes in float64, the library's documented accuracy; scoped, so a
    # caller's own JAX setting (main() called from Python) is restored.
    with jax.enable_x64(True):
        return run_guarded(args.func, args)
