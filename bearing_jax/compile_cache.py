"""Compiled programs kept on disk between runs, for a program's entry point.

Most of a cold `bearing-jax identify` or `simulate` is XLA compiling the solver and the
features, the same programs every time the shapes repeat (a sample rate, a window length, a
bearing). JAX's persistent compilation cache stores each compiled program on disk under a key
of the program, its shapes, the JAX version, the devices and the compiler flags, so a later
process with the same key loads it instead of compiling. The cache never changes a result: a
program is either the one XLA would compile or it is compiled afresh.

`use_compilation_cache()` turns it on for the `bearing-jax` command (in `default_cache_dir()`)
unless the environment names a cache directory of its own (`JAX_COMPILATION_CACHE_DIR`; an empty
value turns the cache off). JAX runs the programs it loads from the cache, so the
directory is created private to its owner; a cache shared with others would let them run code
as its user. Importing bearing_jax never calls it: a library changes no
global setting.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import jax
from jax.experimental.compilation_cache import compilation_cache

CACHE_DIR_VARIABLE = "JAX_COMPILATION_CACHE_DIR"
"""JAX's environment variable for the cache directory: where set, it is the user's choice."""

MIN_COMPILE_SECONDS = 0.0
"""Programs that compiled at least this long are stored. JAX's default (1 s) stores only the
largest few of a fit's programs, while the many small ones (feature reads, the loss, the step
of the optimiser) add up to most of its compile time: storing all of them made a repeated
cold fit of a 1 s recording 3x faster than storing the large ones alone (measured, 2-core
x86 CPU: 61-69 s without a cache, 18-24 s from it)."""


def default_cache_dir(environ: Mapping[str, str] | None = None) -> Path:
    """`$XDG_CACHE_HOME/bearing-jax/xla`, or `~/.cache/bearing-jax/xla` where that is unset."""
    environ = os.environ if environ is None else environ
    base = environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "bearing-jax" / "xla"


def use_compilation_cache(environ: Mapping[str, str] | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache in `default_cache_dir()`, for a program's
    entry point; returns the directory, or None where the environment (default `os.environ`)
    names its own (`JAX_COMPILATION_CACHE_DIR`, which JAX then reads itself; empty: off) or
    the directory cannot be created (the run then compiles as without a cache)."""
    environ = os.environ if environ is None else environ
    if CACHE_DIR_VARIABLE in environ:
        return None
    directory = default_cache_dir(environ)
    try:
        # Private: JAX runs what it loads from the cache, so only its owner may write there.
        directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(directory))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    # JAX decides once, at its first compilation, whether a cache is in use; importing the
    # library may have compiled already (without one), so that decision is taken again.
    compilation_cache.reset_cache()
    return directory
