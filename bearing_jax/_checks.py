"""Value checks that hold both eagerly and under jit.

A concrete value that breaks a rule raises ValueError at once, naming the parameter. A traced
value (under the caller's `jax.jit`, `grad` or `vmap`) cannot be inspected while tracing, so
it passes through `eqx.error_if`, which raises the same message when the compiled program
runs. Either way a bad value never reaches the solver silently.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np


class Rule(NamedTuple):
    """What a value must be: `holds(x, xp)` elementwise (`xp` is numpy or jax.numpy),
    described as `text` (after "must be")."""

    holds: Callable
    text: str


POSITIVE = Rule(lambda x, xp: xp.isfinite(x) & (x > 0), "a positive finite number")
NON_NEGATIVE = Rule(lambda x, xp: xp.isfinite(x) & (x >= 0), "a non-negative finite number")


def at_most(limit: float, text: str) -> Rule:
    """Finite and at most `limit` (described as `text`)."""
    return Rule(lambda x, xp: xp.isfinite(x) & (x <= limit), text)


def _traced(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def check(name: str, value, rule: Rule, *, unit: str = ""):
    """`value`, checked against `rule`: a ValueError for a concrete value that breaks it (the
    first bad entry of an array is named, in `unit`), else `value`, wrapped in
    `eqx.error_if` if traced."""
    message = f"{name} must be {rule.text}"
    if _traced(value):
        return eqx.error_if(value, ~jnp.all(rule.holds(value, jnp)), message)
    arr = np.asarray(value, dtype=float)
    holds = rule.holds(arr, np)
    if _traced(holds):  # a concrete value against a traced bound
        return eqx.error_if(value, ~jnp.all(holds), message)
    bad = ~np.asarray(holds, dtype=bool)
    if np.any(bad):
        shown = float(arr.ravel()[np.flatnonzero(bad.ravel())[0]]) if arr.ndim else float(arr)
        raise ValueError(f"{message}, got {shown!r}{' ' + unit if unit else ''}")
    return value
