"""Every core by default: a batch's configurations split over JAX's devices, and the host device
count the command line starts JAX with.

XLA:CPU runs one compiled loop on one core. A CPU is therefore one JAX device unless XLA is told
otherwise (`--xla_force_host_platform_device_count=N` in the environment variable `XLA_FLAGS`,
read once, when JAX starts its backends); with N host devices, a batch split N ways runs on N
cores. Two parts:

- `use_every_core()`: for a program's entry point (the `bearing-jax` command calls it), sets one
  host device per usable core in `XLA_FLAGS` unless the flags already name a device count.
  Importing bearing_jax never calls it: a library changes no global setting.
- `shard_over_devices(fn, batched, shared)`: runs a function of a batch with the batch's leading
  axis split over the devices (all of `jax.devices()` by default), the batch padded to a multiple
  of their number and the padding dropped. On one device (a GPU's, or a CPU without the flag) it
  is a plain call.
"""

from __future__ import annotations

import os
from collections.abc import Callable, MutableMapping, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

DEVICE_COUNT_FLAG = "--xla_force_host_platform_device_count"
"""XLA's flag for the number of CPU devices (XLA:CPU's own name)."""

AXIS = "batch"
"""The mesh axis `shard_over_devices` splits the batch over."""


def host_core_count() -> int:
    """The cores this process may run on (its CPU affinity where the OS says, else every core)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return max(1, os.cpu_count() or 1)


def xla_flags_with_device_count(flags: str | None, count: int) -> str:
    """`flags` (the value of `XLA_FLAGS`) with `count` host devices added, or `flags` unchanged if
    they name a device count already (a user's setting is never overwritten)."""
    flags = (flags or "").strip()
    if DEVICE_COUNT_FLAG in flags:
        return flags
    return f"{flags} {DEVICE_COUNT_FLAG}={int(count)}".strip()


def _backends_started() -> bool:
    """Whether JAX has started its backends (after which `XLA_FLAGS` is no longer read)."""
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover - other jax versions: assume not started
        return False
    started = getattr(xla_bridge, "backends_are_initialized", None)
    return bool(started()) if started is not None else False


def use_every_core(environ: MutableMapping[str, str] | None = None) -> bool:
    """Give JAX one host (CPU) device per usable core, for a program's entry point.

    Adds `--xla_force_host_platform_device_count=<cores>` to `XLA_FLAGS` in `environ` (default
    `os.environ`) unless the flags already name a device count, the process has one core, or JAX
    has started its backends already (the flag would then do nothing; a caller's running JAX is
    left as it is). Accelerators are unaffected: the flag counts CPU devices only. Returns whether
    it set the flag.
    """
    environ = os.environ if environ is None else environ
    count = host_core_count()
    if count < 2 or _backends_started():
        return False
    old = environ.get("XLA_FLAGS", "")
    new = xla_flags_with_device_count(old, count)
    if new == old.strip():
        return False
    environ["XLA_FLAGS"] = new
    return True


def shard_over_devices(
    fn: Callable[[Any, Any], Any],
    batched: Any,
    shared: Any = None,
    *,
    devices: Sequence[jax.Device] | None = None,
) -> Any:
    """`fn(batched, shared)`, with the batch split over `devices` (default `jax.devices()`).

    Contract:
        - every array leaf of `batched` has the same leading (batch) length B; `shared` is any
          pytree, the same on every device (its array leaves are passed replicated, the rest as
          they are);
        - `fn` treats the B rows independently (row b of its result depends on row b of
          `batched` and on `shared` alone) and returns a pytree whose every array leaf has
          leading length equal to its input's batch length;
        - the batch is split into equal parts, one per device, after padding it to a multiple of
          the device count with copies of its last row; the padding's results are dropped, so
          the result equals `fn(batched, shared)` (to rounding: each device compiles its own
          part, whose vector lanes may hold other rows);
        - at most B devices are used; with one device (or B = 1) this is `fn(batched, shared)`.

    Works eagerly and under `jax.jit`; `fn` must not itself split over devices. Used by
    `simulate` for its batches.
    """
    devices = tuple(jax.devices() if devices is None else devices)
    leaves = jax.tree.leaves(batched)
    if not leaves:
        raise ValueError("shard_over_devices: `batched` has no array leaves")
    size = int(jnp.shape(leaves[0])[0])
    if any(jnp.ndim(x) == 0 or jnp.shape(x)[0] != size for x in leaves):
        raise ValueError(
            "shard_over_devices: every leaf of `batched` needs the same leading length, got "
            f"shapes {[jnp.shape(x) for x in leaves]}"
        )
    n = min(len(devices), size)
    if n < 2:
        return fn(batched, shared)
    padded = -(-size // n) * n

    def pad(x):
        x = jnp.asarray(x)
        if padded == size:
            return x
        return jnp.concatenate([x, jnp.repeat(x[-1:], padded - size, axis=0)])

    dynamic, static = eqx.partition(shared, eqx.is_array)

    def local(rows, dynamic):
        return fn(rows, eqx.combine(dynamic, static))

    mesh = Mesh(np.asarray(devices[:n]), (AXIS,))
    split = jax.shard_map(
        local,
        mesh=mesh,
        in_specs=(P(AXIS), P()),
        out_specs=P(AXIS),
        check_vma=False,  # purely per-device work
    )
    out = split(jax.tree.map(pad, batched), dynamic)
    return jax.tree.map(lambda x: x[:size], out)
