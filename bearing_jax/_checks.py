"""Value checks that hold both eagerly and under jit.

A concrete value that breaks a rule raises ValueError at once, naming the parameter. A traced
value (under the caller's `jax.jit`, `grad` or `vmap`) cannot be inspected while tracing: its
condition is collected, and `raise_if` threads it onto the result with `eqx.error_if`, which
raises the same message when the compiled program runs. The checks sit on the result, not on
the inputs, so they leave the computation itself (and its derivatives) exactly as it was.
Either way a bad value never passes silently.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._precision import traced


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


Pending = list[tuple[jax.Array, str]]
"""Conditions of traced values (True where a rule is broken) with their messages."""


def check(name: str, value, rule: Rule, pending: Pending | None, *, unit: str = "") -> None:
    """Check `value` against `rule`: a ValueError for a concrete value that breaks it (the
    first bad entry of an array is named, in `unit`); a traced one's condition is appended to
    `pending` (skipped where `pending` is None)."""
    message = f"{name} must be {rule.text}"
    if traced(value):
        if pending is not None:
            pending.append((~jnp.all(rule.holds(value, jnp)), message))
        return
    arr = np.asarray(value, dtype=float)
    holds = rule.holds(arr, np)
    if traced(holds):  # a concrete value against a traced bound
        if pending is not None:
            pending.append((~jnp.all(holds), message))
        return
    bad = ~np.asarray(holds, dtype=bool)
    if np.any(bad):
        shown = float(arr.ravel()[np.flatnonzero(bad.ravel())[0]]) if arr.ndim else float(arr)
        raise ValueError(f"{message}, got {shown!r}{' ' + unit if unit else ''}")


def raise_if(result, pending: Pending):
    """`result` (a pytree with arrays) carrying the `pending` conditions: each raises its
    message at run time where it holds."""
    for broken, message in pending:
        result = eqx.error_if(result, broken, message)
    return result
