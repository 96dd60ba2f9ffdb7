"""Shared settings and fixtures: float64 for the whole suite, the CWRU data folder (skipped
when absent).

The tests differentiate and jit through the library, where values are traced at the
caller's precision, so the suite turns JAX's x64 mode on (as a user who wants float64 under
their own jit does). tests/test_precision.py checks the library with x64 off, in a fresh
interpreter.

Most of the suite's time is XLA compiling the same programs in many processes (the pytest-xdist
workers, and the CLI, study, notebook and benchmark runs the tests start as subprocesses). The
suite therefore shares one persistent compilation cache among them, in a temporary directory
that the first process (the controller) creates and removes at its exit; its environment
variable reaches the workers and every subprocess. A cache hit is the program XLA would
compile, so no result depends on it.
"""

import atexit
import os
import shutil
import tempfile
from pathlib import Path

if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="bearing-jax-test-xla-")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"

import jax  # noqa: E402  (reads the cache variables when imported)
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)
if os.environ["JAX_COMPILATION_CACHE_DIR"]:  # jax may have been imported before this file
    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])

CWRU_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "cwru"


@pytest.fixture(scope="session")
def cwru_dir() -> Path:
    if not CWRU_DIR.is_dir():
        pytest.skip(f"CWRU records not found at {CWRU_DIR} (../shared/data/cwru)")
    return CWRU_DIR
