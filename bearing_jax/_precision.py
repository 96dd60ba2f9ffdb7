"""Float64 by default, without touching the caller's JAX configuration.

JAX computes in float32 unless its global `jax_enable_x64` flag is on. The library's entry
points (`simulate`, `sweep`, `diagnose`, `identify`) need float64 for their documented
accuracy, but a library must not flip a process-wide flag at import (diffrax and equinox never
do). So each entry point runs inside a scoped `jax.enable_x64(True)` when the flag is off:
its arrays, and the arrays it returns, are float64; the caller's setting is left as it was.
Under a caller's own `jax.jit`, `grad` or `vmap` the values are already traced at the caller's
precision, so there the entry point cannot switch: it asks for x64 or for `dtype=jnp.float32`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TypeVar

import jax
import jax.numpy as jnp

F = TypeVar("F", bound=Callable)


def traced(tree) -> bool:
    """Whether any leaf of `tree` is a JAX tracer (inside jit, grad or vmap)."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(tree))


def float64_by_default(fn: F | None = None, *, strict: bool = True) -> F:
    """Run `fn` in float64: as it is when x64 is on or a `dtype=` other than float64 is
    passed; else inside `jax.enable_x64(True)`. With traced inputs (x64 off) it cannot
    switch: a ValueError if `strict`, else `fn` runs at the inputs' precision (for functions
    whose output follows their input's dtype). Use as `@float64_by_default` or
    `@float64_by_default(strict=False)`."""
    if fn is None:
        return functools.partial(float64_by_default, strict=strict)

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        dtype = kwargs.get("dtype")
        if jax.config.jax_enable_x64 or (dtype is not None and jnp.dtype(dtype) != jnp.float64):
            return fn(*args, **kwargs)
        if traced((args, kwargs)):
            if not strict:
                return fn(*args, **kwargs)
            alternative = ", or pass dtype=jnp.float32" if "dtype" in _parameters(fn) else ""
            raise ValueError(
                f"{fn.__name__} computes in float64 by default, which needs JAX's x64 mode; "
                "its inputs are traced here (jax.jit, grad or vmap), so it cannot switch it on "
                f"for you: call jax.config.update('jax_enable_x64', True) first{alternative}"
            )
        with jax.enable_x64(True):
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


def _parameters(fn: Callable) -> tuple[str, ...]:
    code = getattr(fn, "__code__", None)
    if code is None:
        return ()
    return code.co_varnames[: code.co_argcount + code.co_kwonlyargcount]
