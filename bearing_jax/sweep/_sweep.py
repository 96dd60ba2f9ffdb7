"""`sweep` and `load_sweep`: plan a sweep, skip the chunks on disk, run and store the rest."""

from __future__ import annotations

import contextlib
import dataclasses
import numbers
import os
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding
from jax.sharding import PartitionSpec as P
from jax.typing import ArrayLike

from .._kernels import CPU_VECTOR_WIDTH
from .._precision import float64_by_default
from ..defects import AbstractDefect
from ..geometry import BearingGeometry
from ..geometry import bearing as _geometry
from ..model import BearingModel, ModelParameters
from ..simulate import DEFAULT_STEP_DEG, check_model
from . import _legacy, _store
from ._errors import SweepStoreError, SweepStoreWarning
from ._features import check_record
from ._grid import check_fits, configurations, fault_class, positive
from ._kernel import (
    AXIS,
    broadcast_from_leader,
    chunk_function,
    global_array,
    to_host,
)
from ._layout import Layout
from ._lock import store_lock
from ._result import SweepResult

DEFAULT_PER_DEVICE = 8
"""Configurations per device and chunk, by default."""


@dataclasses.dataclass(frozen=True)
class _Plan:
    """A checked sweep: what it runs, how it is chunked, and its store attributes."""

    fault: str
    configs: np.ndarray
    geometry: BearingGeometry
    duration: float
    fs: float
    step_deg: float
    step_rpm: float
    n_harmonics: int
    signals: bool
    dtype: jnp.dtype
    devices: tuple
    layout: Layout  # the chunks: blocks of the sweep's shape
    batch: int  # the compiled chunk's size: the largest block padded to a multiple of devices
    params: ModelParameters  # its float leaves as arrays of `dtype`
    meta: dict

    @property
    def n(self) -> int:
        return self.configs.shape[0]


def _is_float(x) -> bool:
    if isinstance(x, float):
        return True
    return hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.inexact)


def _chunk_size(chunk_size, store: Path | None, n_devices: int) -> int:
    """The chunk size asked for; by default the store's, else `DEFAULT_PER_DEVICE` per
    device."""
    if chunk_size is None:
        found = None if store is None else _store.read_attributes(store)
        chunk_size = int(found[0]["chunk_size"]) if found else DEFAULT_PER_DEVICE * n_devices
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, numbers.Integral):
        raise ValueError(f"chunk_size must be a positive int, got {chunk_size!r}")
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be a positive int, got {chunk_size!r}")
    return int(chunk_size)


def _plan(
    fault,
    widths,
    depths,
    rpms,
    *,
    grid,
    chunk_size,
    store,
    signals,
    bearing,
    params,
    devices,
    duration,
    fs,
    step_deg,
    n_harmonics,
    dtype,
) -> _Plan:
    """Check every argument of `sweep` (ValueError naming the bad one), as far as every check
    the run itself would make, and plan the run."""
    name, cls = fault_class(fault)
    configs, shape = configurations(widths, depths, rpms, grid=grid)
    geometry = _geometry(bearing)
    duration, fs, step_deg = (
        positive(label, value)
        for label, value in (("duration", duration), ("fs", fs), ("step_deg", step_deg))
    )
    if not (isinstance(n_harmonics, int) and n_harmonics >= 1):
        raise ValueError(f"n_harmonics must be a positive int, got {n_harmonics!r}")
    check_fits(cls, float(configs[:, 0].max()), geometry)
    check_record(name, geometry, configs[:, 2], duration, fs, n_harmonics)
    devices = tuple(jax.devices() if devices is None else devices)
    if not devices:
        raise ValueError("devices is empty")
    dtype = jnp.dtype(jnp.result_type(float) if dtype is None else dtype)
    params = jax.tree.map(
        lambda x: jnp.asarray(x, dtype) if _is_float(x) else x,
        ModelParameters() if params is None else params,
    )
    # The simulator's checks of every configuration's physics (the run skips them: traced).
    check_model(BearingModel.build(cls(*configs[:, :2].T), configs[:, 2], geometry, params))
    chunk_size = _chunk_size(chunk_size, store, len(devices))
    layout = Layout.of(shape, chunk_size)
    step_rpm = float(configs[:, 2].max())
    meta = {
        "format": _store.STORE_FORMAT,
        "fault": name,
        "bearing": geometry.name,
        "bearing_sha256": _store.sha256_tree(geometry),
        "duration": float(duration),
        "fs": float(fs),
        "step_deg": float(step_deg),
        "step_rpm": step_rpm,
        "units": _store.ATTRIBUTE_UNITS,
        "n_harmonics": n_harmonics,
        "signals": bool(signals),
        "dtype": str(dtype),
        "chunk_size": chunk_size,
        "chunk_shape": list(layout.block),
        "n_configs": configs.shape[0],
        "n_chunks": layout.n_blocks,
        "shape": list(shape),
        "grid": bool(grid),
        "configs_sha256": _store.sha256_tree(configs),
        "params_sha256": _store.sha256_tree(params),
        "version": _version(),
    }
    plan = _Plan(
        fault=name,
        configs=configs,
        geometry=geometry,
        duration=float(duration),
        fs=float(fs),
        step_deg=float(step_deg),
        step_rpm=step_rpm,
        n_harmonics=n_harmonics,
        signals=bool(signals),
        dtype=dtype,
        devices=devices,
        layout=layout,
        batch=-(-layout.max_size // len(devices)) * len(devices),
        params=params,
        meta=meta,
    )
    # Trace the compiled chunk (jit caches the trace for the run): the simulator's own checks
    # of the record, the step and the memory refuse here, before any store is touched.
    fn, batch_sharding, dyn = _kernel(plan)
    jax.eval_shape(
        fn, jax.ShapeDtypeStruct((plan.batch, 3), configs.dtype, sharding=batch_sharding), dyn
    )
    return plan


def _version() -> str:
    from .. import __version__

    return __version__


def _kernel(plan: _Plan):
    """The compiled chunk, the sharding of its configurations and its replicated parameters."""
    dynamic_params, static_params = eqx.partition(plan.params, eqx.is_array)
    fn, mesh = chunk_function(
        plan.fault,
        plan.geometry,
        static_params,
        plan.duration,
        plan.fs,
        plan.step_deg,
        plan.step_rpm,
        plan.n_harmonics,
        plan.signals,
        plan.dtype,
        plan.devices,
        CPU_VECTOR_WIDTH,
    )
    replicated = NamedSharding(mesh, P())
    dyn = jax.tree.map(lambda x: global_array(np.asarray(x), replicated), dynamic_params)
    return fn, NamedSharding(mesh, P(AXIS)), dyn


def _open(plan: _Plan, path: Path, leader: bool, stack: contextlib.ExitStack):
    """Process 0 takes the store's lock (held until `stack` closes), opens or creates the
    store and finds the chunks already done (verifying every one: a damaged chunk is computed
    again); every process gets which chunks are done. Returns the store (None off process
    0) and the done flags."""
    status = np.zeros(plan.layout.n_blocks + 1, np.int8)  # [failed, done...]
    store, error = None, None
    if leader:
        try:
            stack.enter_context(store_lock(path))
            store = _store.open_for_writing(path, plan.meta, plan.configs)
            for k in range(plan.layout.n_blocks):
                data, problem = store.check(k)
                status[k + 1] = data is not None
                if problem is not None:
                    warnings.warn(
                        f"store {os.fspath(path)!r}: {store.describe(k)} is damaged ({problem});"
                        " computing it again",
                        SweepStoreWarning,
                        stacklevel=3,
                    )
        except Exception as exc:  # raised below, once the other processes know
            error, status[0] = exc, 1
    status = broadcast_from_leader(status)
    if error is not None:
        raise error
    if status[0]:
        raise SweepStoreError(f"process 0 could not open the store {os.fspath(path)!r}")
    return store, status[1:].astype(bool)


def _run_chunks(plan: _Plan, todo: list[int], finish: Callable[[int, dict], None]) -> None:
    """Compute the chunks `todo`, handing each chunk's host features (rows in the order of
    `plan.layout.indices(k)`) to `finish(k, piece)`.

    The next chunk is dispatched before the last is fetched, so the devices keep busy while
    the host writes.
    """
    fn, batch_sharding, dyn = _kernel(plan)

    def dispatch(k):
        rows = plan.configs[plan.layout.indices(k)]
        # Pad to the one compiled shape with copies of a real configuration (no NaN).
        rows = np.concatenate([rows, np.repeat(rows[-1:], plan.batch - rows.shape[0], axis=0)])
        return k, fn(global_array(rows, batch_sharding), dyn)

    def fetch(k, out):
        m = plan.layout.indices(k).size
        finish(k, {key: to_host(v)[:m] for key, v in out.items()})

    pending = None
    for k in todo:
        launched = dispatch(k)
        if pending is not None:
            fetch(*pending)
        pending = launched
    if pending is not None:
        fetch(*pending)


@float64_by_default
def sweep(
    fault: str | type[AbstractDefect],
    widths: ArrayLike,
    depths: ArrayLike,
    rpms: ArrayLike,
    *,
    duration: float,
    fs: float,
    grid: bool = True,
    chunk_size: int | None = None,
    store: str | os.PathLike | None = None,
    signals: bool = False,
    bearing: str | BearingGeometry = "6205",
    params: ModelParameters | None = None,
    progress: Callable[[float], None] | None = None,
    devices: Sequence[jax.Device] | None = None,
    step_deg: float = DEFAULT_STEP_DEG,
    n_harmonics: int = 3,
    dtype=None,
) -> SweepResult:
    """Simulate every configuration of a severity sweep and reduce each to its features.

    Args:
        fault: "outer", "inner" or "ball" (or `OuterRaceDefect`, ...): where the defect is.
        widths: defect widths (m), positive. depths: defect depths d_r (m), zero or positive.
        rpms: shaft speeds (rev/min), positive.
        duration: length of each signal (s). fs: sample rate (Hz).
        grid: True for the outer product width x depth x speed; False for an explicit list of
            configurations whose columns are `widths`, `depths`, `rpms` (equal lengths).
        chunk_size: the most configurations per chunk (compiled once; memory is one chunk's;
            a grid's chunks are blocks of it, see the package docstring). Default 8 per
            device; a size that is not a multiple of the device count is padded to one.
            Resuming a store without it takes the store's.
        store: a new or empty directory to write the sweep into as a Zarr group (each chunk
            as it finishes), or the store of the same sweep to resume (see the package
            docstring). The result is then read back from it. One sweep writes a store at a
            time (its lock, `DIR/sweep.lock`).
        signals: also return (and store) the signals, float32.
        bearing: geometry preset or a `BearingGeometry`. params: model parameters.
        progress: called with the fraction of configurations done (0..1) after each chunk
            (and once at the start of a resumed sweep); e.g. a CLI `ProgressBar`.
        devices: the devices to shard over (default `jax.devices()`, all of every host).
        step_deg: solver step (deg of shaft rotation) at the fastest speed: the step count is
            shared by the batch, so it comes from `step_rpm = max(rpms)`, and slower speeds get
            the same step in seconds, a slightly finer one in degrees. Each configuration
            equals `simulate(..., step_deg=step_deg, step_rpm=max(rpms))`.
        n_harmonics: lines read at 1..n_harmonics times the fault frequency.
        dtype: the simulation's dtype (default float64 with x64 on).

    Raises:
        ValueError: an argument out of range, as any check of the run would find it (before
            the store is touched, so a refused sweep writes nothing).
        SweepStoreError: (a ValueError) the store is another sweep's, is being written by
            another process, is of the old format, or is a directory that is not a store.

    Warns:
        SweepStoreWarning: a resume computes a damaged chunk again, or takes over the lock of
            a sweep that no longer runs.

    Returns:
        A `SweepResult`. Configurations whose simulation is not finite have `finite` False and
        NaN features; the sweep goes on. With a `store` on several hosts, only process 0
        returns the result (read back from the store); the other processes return None.
    """
    store_path = None if store is None else Path(store)
    plan = _plan(
        fault,
        widths,
        depths,
        rpms,
        grid=grid,
        chunk_size=chunk_size,
        store=store_path,
        signals=signals,
        bearing=bearing,
        params=params,
        devices=devices,
        duration=duration,
        fs=fs,
        step_deg=step_deg,
        n_harmonics=n_harmonics,
        dtype=dtype,
    )
    leader = jax.process_index() == 0
    with contextlib.ExitStack() as stack:
        if store_path is None:
            store, done = None, np.zeros(plan.layout.n_blocks, dtype=bool)
        else:
            store, done = _open(plan, store_path, leader, stack)
        sizes = [plan.layout.indices(k).size for k in range(plan.layout.n_blocks)]
        finished = sum(size for size, d in zip(sizes, done, strict=True) if d)
        todo = [int(k) for k in np.flatnonzero(~done)]
        if progress is not None and finished and todo:
            progress(finished / plan.n)
        values: dict[str, np.ndarray] = {}

        def finish(k: int, piece: dict) -> None:
            nonlocal finished
            if store_path is None:
                for key, v in piece.items():
                    if key not in values:
                        values[key] = np.empty((plan.n,) + v.shape[1:], v.dtype)
                    values[key][plan.layout.indices(k)] = v
            elif leader:
                store.write(k, piece)
            finished += sizes[k]
            if progress is not None:
                progress(finished / plan.n)

        if todo:
            _run_chunks(plan, todo, finish)
        if store_path is not None:
            # Only process 0 reads the store; the others have nothing to assemble from.
            return _store.load(store_path, signals=signals, partial=False) if leader else None
    return _store.make_result(plan.meta, plan.configs, values)


def load_sweep(
    store: str | os.PathLike, *, signals: bool = True, partial: bool = False
) -> SweepResult:
    """Read the `SweepResult` of a store written by `sweep(..., store=store)`, checking every
    chunk against its checksums.

    Args:
        store: the store directory (a Zarr group; `xarray.open_zarr(store)` reads it too).
            A store of the old `.npz` format (`manifest.json`, `configs.npy`, chunk files) is
            read as well.
        signals: load the signals too, if the store has them.
        partial: allow missing or damaged chunks, whose configurations get NaN features and
            `finite` False (to look at a sweep still running); else either is an error.

    Raises `SweepStoreError` for a directory that is not a store, or one incomplete or damaged.
    """
    path = Path(store)
    manifest = None if (path / _store.GROUP_META).is_file() else _legacy.read_manifest(path)
    if manifest is not None:
        configs, values = _legacy.load_legacy(path, manifest, signals=signals, partial=partial)
        return _store.make_result(manifest, configs, values)
    return _store.load(path, signals=signals, partial=partial)
