"""Shared settings and fixtures: float64 for the whole suite, the CWRU data folder (skipped
when absent).

The tests differentiate and jit through the library, where values are traced at the
caller's precision, so the suite turns JAX's x64 mode on (as a user who wants float64 under
their own jit does). tests/test_precision.py checks the library with x64 off, in a fresh
interpreter.
"""

from pathlib import Path

import jax
import pytest

jax.config.update("jax_enable_x64", True)

CWRU_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "cwru"


@pytest.fixture(scope="session")
def cwru_dir() -> Path:
    if not CWRU_DIR.is_dir():
        pytest.skip(f"CWRU records not found at {CWRU_DIR} (../shared/data/cwru)")
    return CWRU_DIR
