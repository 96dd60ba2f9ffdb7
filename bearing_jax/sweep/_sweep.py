"""`sweep` and `load_sweep`: plan a sweep, skip the chunks on disk, run and store the rest."""

from __future__ import annotations

import dataclasses
import numbers
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding
from jax.sharding import PartitionSpec as P
from jax.typing import ArrayLike

from .._precision import float64_by_default
from ..defects import AbstractDefect
from ..geometry import BearingGeometry
from ..geometry import bearing as _geometry
from ..model import ModelParameters
from ..simulate import DEFAULT_STEP_DEG
from . import _store
from ._grid import check_fits, configurations, fault_class, positive
from ._kernel import (
    AXIS,
    CPU_VECTOR_WIDTH,
    broadcast_from_leader,
    chunk_function,
    global_array,
    to_host,
)
from ._result import SweepResult

DEFAULT_PER_DEVICE = 8
"""Configurations per device and chunk, by default."""


@dataclasses.dataclass(frozen=True)
class _Plan:
    """A checked sweep: what it runs, how it is chunked, and its manifest."""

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
    chunk_size: int
    batch: int  # the compiled chunk's size: chunk_size padded to a multiple of the devices
    params: ModelParameters  # its float leaves as arrays of `dtype`
    manifest: dict

    @property
    def n(self) -> int:
        return self.configs.shape[0]

    def bounds(self, k: int) -> tuple[int, int]:
        return _store.chunk_bounds(k, self.chunk_size, self.n)


def _is_float(x) -> bool:
    if isinstance(x, float):
        return True
    return hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.inexact)


def _chunk_size(chunk_size, store: Path | None, n_devices: int) -> int:
    """The chunk size asked for; by default the store's, else `DEFAULT_PER_DEVICE` per
    device."""
    if chunk_size is None:
        old = None if store is None else _store.read_manifest(store)
        chunk_size = int(old["chunk_size"]) if old else DEFAULT_PER_DEVICE * n_devices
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
    """Check every argument of `sweep` (ValueError naming the bad one) and plan the run."""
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
    devices = tuple(jax.devices() if devices is None else devices)
    if not devices:
        raise ValueError("devices is empty")
    dtype = jnp.dtype(jnp.result_type(float) if dtype is None else dtype)
    params = jax.tree.map(
        lambda x: jnp.asarray(x, dtype) if _is_float(x) else x,
        ModelParameters() if params is None else params,
    )
    chunk_size = _chunk_size(chunk_size, store, len(devices))
    n = configs.shape[0]
    step_rpm = float(configs[:, 2].max())
    manifest = {
        "format": _store.STORE_FORMAT,
        "fault": name,
        "bearing": geometry.name,
        "bearing_sha256": _store.sha256_tree(geometry),
        "duration": float(duration),
        "fs": float(fs),
        "step_deg": float(step_deg),
        "step_rpm": step_rpm,
        "n_harmonics": n_harmonics,
        "signals": bool(signals),
        "dtype": str(dtype),
        "chunk_size": chunk_size,
        "n_configs": n,
        "n_chunks": -(-n // chunk_size),
        "shape": list(shape),
        "grid": bool(grid),
        "configs_sha256": _store.sha256_tree(configs),
        "params_sha256": _store.sha256_tree(params),
        "version": _version(),
    }
    return _Plan(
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
        chunk_size=chunk_size,
        batch=-(-chunk_size // len(devices)) * len(devices),
        params=params,
        manifest=manifest,
    )


def _version() -> str:
    from .. import __version__

    return __version__


def _done_chunks(plan: _Plan, store: Path | None, leader: bool) -> np.ndarray:
    """Which chunks are already on disk: process 0 opens (or creates) the store and decides,
    and every process gets its answer."""
    done = np.zeros(plan.manifest["n_chunks"], dtype=bool)
    if store is None:
        return done
    if leader:
        _store.open_store(store, plan.manifest, plan.configs)
        done = _store.chunks_done(store, plan.manifest)
    return broadcast_from_leader(done)


def _run_chunks(plan: _Plan, todo: list[int], finish: Callable[[int, dict], None]) -> None:
    """Compute the chunks `todo`, handing each chunk's host features to `finish(k, piece)`.

    The next chunk is dispatched before the last is fetched, so the devices keep busy while
    the host writes.
    """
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
    batch_sharding = NamedSharding(mesh, P(AXIS))
    replicated = NamedSharding(mesh, P())
    dyn = jax.tree.map(lambda x: global_array(np.asarray(x), replicated), dynamic_params)

    def dispatch(k):
        lo, hi = plan.bounds(k)
        rows = plan.configs[lo:hi]
        # Pad to the one compiled shape with copies of a real configuration (no NaN).
        rows = np.concatenate([rows, np.repeat(rows[-1:], plan.batch - rows.shape[0], axis=0)])
        return k, fn(global_array(rows, batch_sharding), dyn)

    def fetch(k, out):
        lo, hi = plan.bounds(k)
        piece = {key: to_host(v)[: hi - lo] for key, v in out.items()}
        finish(k, {"index": np.arange(lo, hi), "configs": plan.configs[lo:hi], **piece})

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
        chunk_size: configurations per chunk (compiled once; memory is one chunk's). Default
            8 per device; a size that is not a multiple of the device count is padded to one.
            Resuming a store without it takes the store's.
        store: a directory to write each finished chunk to, and to resume from (see the
            package docstring). The result is then read back from it.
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
    done = _done_chunks(plan, store_path, leader)
    finished = sum(hi - lo for lo, hi in map(plan.bounds, np.flatnonzero(done)))
    todo = [int(k) for k in np.flatnonzero(~done)]
    if progress is not None and finished and todo:
        progress(finished / plan.n)
    pieces: dict[int, dict] = {}

    def finish(k: int, piece: dict) -> None:
        nonlocal finished
        if store_path is None:
            pieces[k] = piece
        elif leader:
            _store.write_chunk(store_path, k, piece)
        finished += piece["index"].size
        if progress is not None:
            progress(finished / plan.n)

    if todo:
        _run_chunks(plan, todo, finish)
    if store_path is not None:
        # Only process 0 reads the store; the others have nothing to assemble from.
        return load_sweep(store_path, signals=signals) if leader else None
    return _store.assemble(plan.manifest, plan.configs, [pieces[k] for k in sorted(pieces)])


def load_sweep(
    store: str | os.PathLike, *, signals: bool = True, partial: bool = False
) -> SweepResult:
    """Reassemble the `SweepResult` of a store written by `sweep(..., store=store)`.

    Args:
        store: the store directory.
        signals: load the signals too, if the store has them.
        partial: allow missing chunks, whose configurations get NaN features and `finite`
            False (to look at a sweep still running); else a missing chunk is an error.

    Raises `SweepStoreError` for a directory that is not a store, or is incomplete.
    """
    path = Path(store)
    manifest = _store.read_manifest(path)
    if manifest is None:
        raise _store.SweepStoreError(
            f"{os.fspath(path)!r} is not a sweep store (no {_store.MANIFEST})"
        )
    if manifest.get("format") != _store.STORE_FORMAT:
        raise _store.SweepStoreError(
            f"{os.fspath(path)!r}: store format {manifest.get('format')!r}, expected "
            f"{_store.STORE_FORMAT!r}"
        )
    configs = np.load(path / _store.CONFIGS, allow_pickle=False)
    pieces = _store.read_pieces(path, manifest, signals=signals, partial=partial)
    return _store.assemble(manifest, configs, pieces)
