"""Progress reports from inside a compiled loop, to a Python callback.

The compiled loop calls one fixed host function with a traced token (an integer naming the
caller's callback), so one compiled program serves every caller and no recompilation follows
from a new callback. The registry maps live tokens to callbacks only while the call that
registered them runs (`reporting`).
"""

from __future__ import annotations

import contextlib
import itertools
import threading
from collections.abc import Callable, Iterator

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

REPORTS_PER_RUN = 100
"""About how many reports a run sends (one every n_samples // 100 samples)."""

_callbacks: dict[int, Callable[[float], None]] = {}
_tokens = itertools.count()
_lock = threading.Lock()


class ProgressMeter(eqx.Module):
    """Reports the fraction of a loop done to the callback registered under `token`.

    Attributes:
        token: the registry key (traced int32 scalar).
        every: report every this many samples (static).
    """

    token: Array
    every: int = eqx.field(static=True)

    def step(self, k: Array, n: int) -> None:
        """Inside the loop, after sample `k` (0-based) of `n`: report every `every` samples."""
        jax.lax.cond(
            k % self.every == 0,
            lambda: jax.debug.callback(_report, self.token, k + 1, n),
            lambda: None,
        )


def _report(token, k, n) -> None:
    callback = _callbacks.get(int(token))
    if callback is not None:
        callback(float(k) / float(n))


@contextlib.contextmanager
def reporting(
    callback: Callable[[float], None] | None, n_samples: int
) -> Iterator[ProgressMeter | None]:
    """A `ProgressMeter` for a loop of `n_samples`, reporting to `callback` (fractions 0..1)
    while the block runs; `callback(1.0)` when it ends. None gives None."""
    if callback is None:
        yield None
        return
    with _lock:
        token = next(_tokens) % 2**31  # an int32 operand of the compiled loop
        _callbacks[token] = callback
    try:
        every = max(1, n_samples // REPORTS_PER_RUN)
        yield ProgressMeter(jnp.asarray(token, jnp.int32), every)
        jax.effects_barrier()  # deliver every report before the callback goes
        callback(1.0)
    finally:
        with _lock:
            del _callbacks[token]
