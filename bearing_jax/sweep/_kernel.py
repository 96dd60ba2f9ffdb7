"""The sweep's compiled chunk: every device simulates its slice of the configurations and
reduces each signal to its features; and moving arrays between the host and the mesh."""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from ..defects import DEFECT_TYPES
from ..geometry import BearingGeometry
from ..simulate import simulate
from ._features import fault_hz, features

AXIS = "configs"
"""The mesh axis the configurations are sharded over."""


@functools.lru_cache(maxsize=16)
def chunk_function(
    fault: str,
    geometry: BearingGeometry,
    static_params,
    duration: float,
    fs: float,
    step_deg: float,
    step_rpm: float,
    n_harmonics: int,
    signals: bool,
    dtype,
    devices: tuple,
    vector_width: int | None = None,
):
    """The jitted, sharded function from a (batch, 3) configuration array to its features,
    and its mesh.

    Cached on everything static, so repeated sweeps with the same settings reuse it.
    `vector_width` (bits) is XLA:CPU's preferred vector width, used if every device is a CPU.
    """
    cls = DEFECT_TYPES[fault]
    mesh = Mesh(np.asarray(devices), (AXIS,))

    def reduce(signal, finite, rpm):
        out = features(signal, fs, fault_hz(fault, geometry, rpm), n_harmonics)
        out = {k: v if k == "fault_hz" else jnp.where(finite, v, jnp.nan) for k, v in out.items()}
        out["finite"] = finite
        if signals:
            out["signal"] = signal.astype(jnp.float32)
        return out

    def local(configs, dynamic_params):
        params = None if static_params is None else eqx.combine(dynamic_params, static_params)
        width, depth, rpm = configs[:, 0], configs[:, 1], configs[:, 2]
        # All of this device's configurations in one batch-minor RK4 loop (the configurations
        # fill the vector lanes), equal to vmap of `simulate` to rounding.
        sim = simulate(
            cls(width, depth),
            rpm=rpm,
            step_rpm=step_rpm,
            duration=duration,
            fs=fs,
            step_deg=step_deg,
            bearing=geometry,
            params=params,
            dtype=dtype,
            throw=False,  # one bad configuration must not end the sweep: see `finite`
            checks=False,  # the grid's values are checked before the sweep starts
        )
        return jax.vmap(reduce)(sim.signal, sim.finite, rpm)

    sharded = jax.shard_map(
        local,
        mesh=mesh,
        in_specs=(P(AXIS), P()),
        out_specs=P(AXIS),
        check_vma=False,  # purely per-device work; the solver's scan carries need no checks
    )
    options = None
    if vector_width is not None and all(d.platform == "cpu" for d in devices):
        options = {"xla_cpu_prefer_vector_width": int(vector_width)}
    return jax.jit(
        sharded,
        in_shardings=(NamedSharding(mesh, P(AXIS)), NamedSharding(mesh, P())),
        out_shardings=NamedSharding(mesh, P(AXIS)),
        compiler_options=options,
    ), mesh


def global_array(host: np.ndarray, sharding: NamedSharding) -> jax.Array:
    """A global array from the host's copy: each process builds only its addressable shards
    (works on one host and on many)."""
    host = np.asarray(host)
    return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index])


def to_host(x: jax.Array) -> np.ndarray:
    """The whole of `x` on this host (gathered from every process where it is not)."""
    if x.is_fully_addressable:
        return np.asarray(x)
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(x, tiled=True))


def broadcast_from_leader(x: np.ndarray) -> np.ndarray:
    """Process 0's `x` on every process (itself on one host)."""
    if jax.process_count() == 1:
        return x
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.broadcast_one_to_all(x))
