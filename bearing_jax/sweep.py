"""Fault-severity sweeps: many simulations at once, batched, sharded over devices, resumable.

`sweep` simulates every configuration (defect width, defect depth, shaft speed) of a grid (the
outer product width x depth x speed) or of an explicit list, and reduces each signal to the
features of a severity map inside the same compiled function: the envelope-spectrum lines at the
fault frequency and its first harmonics (BPFO, BPFI or 2 BSF at that configuration's speed),
RMS, kurtosis and crest factor, and on request the signal itself (float32).

How it scales:

- **One compilation.** Speed, width and depth are traced, so one compiled chunk serves the whole
  sweep. In a batch the number of solver steps is shared, so the step comes from the
  fastest speed of the sweep, `step_rpm = max(rpms)`: at `step_deg` there, and the same step in
  seconds at every slower speed, which is then a slightly finer step in degrees. A loop of
  `simulate(..., step_rpm=max(rpms))` gives the same numbers (the tests check it).
- **Bounded memory.** Configurations go through in chunks of `chunk_size`; the last chunk is
  padded (with copies of its last configuration, dropped afterwards) to the same shape, so it
  does not compile again. Memory is that of one chunk (two while the next is dispatched),
  whatever the size of the sweep.
- **Devices.** Each chunk is split over a 1-D `jax.sharding.Mesh` of the devices (axis
  `"configs"`): the configurations carry a `NamedSharding` over that axis and every device
  simulates its own slice (`jax.shard_map` around the batched simulation; no communication).
- **Batch-minor.** A device's configurations run through one RK4 loop whose state has the
  configurations as its last axis (`simulate_batch`, `solver.integrate_rk4_batched`), so they
  fill the CPU's vector lanes; equal to `jax.vmap` of `simulate` to rounding, and compiled for
  512-bit vectors (`CPU_VECTOR_WIDTH`). Measured with 64 configurations on a loaded 2-core
  AVX-512 Xeon: ~200-300 ns per RK4 step and configuration, against ~420-540 for the vmap of
  `simulate`.
  The default chunk size is a multiple of the device count; another one is padded up to one.
- **Resumable store.** With `store=DIR` every finished chunk is written at once, atomically, to
  `DIR/chunk_XXXXX.npz`; a killed sweep started again with the same arguments skips what is on
  disk and loses nothing finished. `load_sweep(DIR)` reassembles the result.

Store format (a directory; every file loads with `numpy.load(..., allow_pickle=False)`):

- `manifest.json`: what the sweep is (`format`, fault, bearing, duration, fs, step_deg,
  step_rpm, n_harmonics, signals, dtype, chunk_size, n_configs, n_chunks, shape, grid, the
  SHA-256 of the configurations, of the model parameters and of the geometry, and the package
  version). A restart compares it with its own arguments and refuses (`SweepStoreError`, naming
  the fields that differ) instead of mixing two sweeps.
- `configs.npy`: the configurations, shape (n_configs, 3): width (m), depth (m), speed (rpm).
- `chunk_XXXXX.npz`: chunk `XXXXX` (configurations `XXXXX * chunk_size` onwards): `index`
  (int64 configuration numbers), `configs`, and one array per feature (see `SweepResult`),
  plus `signal` when the sweep keeps signals.

Each file is written under a temporary name in the same directory, flushed to disk (`fsync`)
and renamed over its final name with `os.replace`, which is atomic on POSIX and Windows: a file
with a final name is always complete, and a kill leaves at most a temporary file (removed on the
next start). That gives what a Zarr array would (chunked storage, independent chunk writes,
resume by listing the chunks present, atomic chunk replacement) with numpy alone; chunks are
whole configurations, the natural unit of both the computation and a resume.

Multi-host: run the same program on every host, calling `jax.distributed.initialize()` before
JAX does anything else; `jax.devices()` then lists the devices of all hosts and `sweep` builds
its mesh over all of them. Every process must pass the same arguments. Each process builds only
its own devices' share of each chunk (`jax.make_array_from_callback`), the chunk's features are
gathered to every process, and process 0 alone reads and writes the store (it decides which
chunks are done and broadcasts that), so the store needs to be reachable from process 0 only::

    # sweep_job.py, started once per host, e.g. `srun --nodes=4 python sweep_job.py`
    import jax

    jax.distributed.initialize()  # SLURM, Open MPI and TPU pods are detected; elsewhere pass
    # coordinator_address="host0:1234", num_processes=4, process_id=<0..3>

    import numpy as np
    import bearing_jax as bj

    result = bj.sweep(
        "outer",
        widths=np.linspace(0.1e-3, 0.6e-3, 11),  # m
        depths=np.linspace(1e-6, 8e-6, 15),  # m
        rpms=[1730.0, 1750.0, 1772.0, 1797.0],
        duration=1.0,
        fs=48_000.0,
        chunk_size=8 * jax.device_count(),
        store="/scratch/sweeps/outer_48k",  # rerun the same job to resume
    )
    if jax.process_index() == 0:
        print(result.gridded(result.line_amplitude[:, 0]).shape)  # (11, 15, 4)
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import numbers
import os
import re
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P
from jax.typing import ArrayLike

from .defects import DEFECT_FAULTS, DEFECT_TYPES, AbstractDefect, defect_type
from .geometry import BearingGeometry
from .geometry import bearing as _geometry
from .model import ModelParameters
from .signal import crest_factor, envelope_spectrum, harmonics, kurtosis, rms
from .simulate import DEFAULT_STEP_DEG, simulate_batch

__all__ = [
    "SweepResult",
    "SweepStoreError",
    "configurations",
    "fault_hz",
    "features",
    "load_sweep",
    "sweep",
]

STORE_FORMAT = "bearing_jax.sweep/1"
MANIFEST = "manifest.json"
CONFIGS = "configs.npy"
DEFAULT_PER_DEVICE = 8  # configurations per device and chunk, by default
_AXIS = "configs"  # the mesh axis the configurations are sharded over
_DAMAGED = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile)  # a chunk that won't load
# XLA:CPU vectorises for 256-bit registers by default; on AVX-512 machines 512 bits (8 float64
# lanes, one per configuration of the batch-minor loop) measured ~1.2x faster per step. A
# preference only: where the CPU has no 512-bit vectors it changes nothing, and elementwise
# results are the same bits. Set to None for XLA's default. Applied to the sweep's own jit
# alone (the flag can otherwise only be set process-wide, through XLA_FLAGS).
CPU_VECTOR_WIDTH: int | None = 512
_CHUNK_RE = re.compile(r"^chunk_(\d{5,})\.npz$")
# Per-configuration features, as stored (the signal, when kept, comes in addition).
FEATURES = (
    "fault_hz",
    "line_hz",
    "line_amplitude",
    "line_prominence_db",
    "rms",
    "kurtosis",
    "crest_factor",
    "finite",
)


class SweepStoreError(ValueError):
    """A sweep store that does not match the sweep asked for, or is incomplete or damaged."""


class SweepResult(eqx.Module):
    """Features of every configuration of a sweep (numpy arrays, configurations first).

    Configuration `i` is (`widths[i]`, `depths[i]`, `rpms[i]`). For a grid the configurations
    run in C order over (width, depth, speed), so `gridded(x)` reshapes a per-configuration
    array `x` to `shape + x.shape[1:]`, indexed `[width][depth][speed]`.

    Attributes:
        fault: "outer", "inner" or "ball".
        bearing: name of the geometry.
        shape: (n_widths, n_depths, n_rpms) for a grid, (n_configs,) for a list.
        grid: whether the configurations are a grid.
        duration: signal length (s). fs: sample rate (Hz).
        step_deg: solver step at `step_rpm` (deg). step_rpm: the sweep's fastest speed (rpm),
            which fixes the solver step (s) for every configuration.
        widths, depths: defect width and depth (m), shape (n_configs,).
        rpms: shaft speed (rev/min), shape (n_configs,).
        fault_hz: the fault frequency (BPFO, BPFI or 2 BSF, Hz), shape (n_configs,).
        line_hz: refined frequency (Hz) of the envelope-spectrum line at `k * fault_hz`,
            k = 1..n_harmonics, shape (n_configs, n_harmonics).
        line_amplitude: its amplitude (m/s^2; Hann-windowed envelope spectrum of the whole
            band, scalloping corrected), shape (n_configs, n_harmonics).
        line_prominence_db: its amplitude over the local median of the spectrum (dB).
        rms: signal RMS (m/s^2). kurtosis: signal kurtosis (-, 3 for Gaussian noise).
        crest_factor: peak over RMS (-).
        finite: whether the simulation stayed finite (features are NaN where not).
        signal: the signals (m/s^2, float32), shape (n_configs, n_samples), or None.
    """

    fault: str = eqx.field(static=True)
    bearing: str = eqx.field(static=True)
    shape: tuple[int, ...] = eqx.field(static=True)
    grid: bool = eqx.field(static=True)
    duration: float = eqx.field(static=True)
    fs: float = eqx.field(static=True)
    step_deg: float = eqx.field(static=True)
    step_rpm: float = eqx.field(static=True)
    widths: np.ndarray
    depths: np.ndarray
    rpms: np.ndarray
    fault_hz: np.ndarray
    line_hz: np.ndarray
    line_amplitude: np.ndarray
    line_prominence_db: np.ndarray
    rms: np.ndarray
    kurtosis: np.ndarray
    crest_factor: np.ndarray
    finite: np.ndarray
    signal: np.ndarray | None = None

    @property
    def n_configs(self) -> int:
        return int(self.widths.shape[0])

    @property
    def n_harmonics(self) -> int:
        return int(self.line_amplitude.shape[1])

    @property
    def configs(self) -> np.ndarray:
        """The configurations, shape (n_configs, 3): width (m), depth (m), speed (rpm)."""
        return np.stack([self.widths, self.depths, self.rpms], axis=1)

    @property
    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The grid's axes: widths (m), depths (m), speeds (rpm). Grids only."""
        if not self.grid:
            raise ValueError("axes: this sweep is a list of configurations, not a grid")
        w, d = self.widths.reshape(self.shape), self.depths.reshape(self.shape)
        return w[:, 0, 0], d[0, :, 0], self.rpms[: self.shape[2]]

    def gridded(self, values: ArrayLike) -> np.ndarray:
        """A per-configuration array reshaped to `shape + values.shape[1:]`."""
        values = np.asarray(values)
        if values.shape[:1] != (self.n_configs,):
            raise ValueError(
                f"gridded: expected {self.n_configs} configurations first, got {values.shape}"
            )
        return values.reshape(self.shape + values.shape[1:])


# ---------------------------------------------------------------------------------------------
# Configurations
# ---------------------------------------------------------------------------------------------


def _axis(name: str, values, *, allow_zero: bool = False) -> np.ndarray:
    try:
        arr = np.atleast_1d(np.asarray(values, dtype=np.float64))
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers, got {values!r}") from None
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D sequence of numbers, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} is empty: give at least one value")
    bad = ~np.isfinite(arr) | ((arr < 0) if allow_zero else (arr <= 0))
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        rel = "zero or positive" if allow_zero else "positive"
        raise ValueError(f"{name} must be finite and {rel}, got {float(arr[i]):g} (entry {i})")
    return arr


def configurations(
    widths: ArrayLike, depths: ArrayLike, rpms: ArrayLike, *, grid: bool = True
) -> tuple[np.ndarray, tuple[int, ...]]:
    """The (n_configs, 3) array of (width m, depth m, speed rpm) rows, and the sweep's shape.

    With `grid` the rows are the outer product in C order over (width, depth, speed) and the
    shape is (n_widths, n_depths, n_rpms); without, the three sequences are the columns of an
    explicit list (equal lengths) and the shape is (n_configs,): for rows `[(w, d, rpm), ...]`
    pass `*numpy.transpose(rows), grid=False`. Widths and speeds must be positive, depths zero
    (no extra clearance: a healthy reference) or positive; a ValueError says which is not.
    """
    w = _axis("widths", widths)
    d = _axis("depths", depths, allow_zero=True)
    r = _axis("rpms", rpms)
    if grid:
        ww, dd, rr = np.meshgrid(w, d, r, indexing="ij")
        rows = np.stack([ww.ravel(), dd.ravel(), rr.ravel()], axis=1)
        return rows, (w.size, d.size, r.size)
    if not (w.size == d.size == r.size):
        raise ValueError(
            "grid=False takes equal-length widths, depths and rpms (the columns of a list), "
            f"got {w.size}, {d.size} and {r.size}"
        )
    return np.stack([w, d, r], axis=1), (w.size,)


def _fault_class(fault) -> tuple[str, type[AbstractDefect]]:
    """The fault name and defect type of a sweep's `fault` (a defect family, not "none")."""
    try:
        name = None if fault is None else defect_type(fault).fault
    except ValueError:
        name = None
    if name not in DEFECT_FAULTS:
        raise ValueError(
            f"fault must be one of {', '.join(DEFECT_FAULTS)} (or its defect class), "
            f"got {fault!r}"
        )
    return name, DEFECT_TYPES[name]


# ---------------------------------------------------------------------------------------------
# The compiled chunk
# ---------------------------------------------------------------------------------------------


def _is_float(x) -> bool:
    if isinstance(x, float):
        return True
    return hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.inexact)


def features(signal: jax.Array, fs: float, fault_hz: ArrayLike, n_harmonics: int) -> dict:
    """The severity features of one signal (m/s^2) at sample rate `fs` (Hz).

    The lines at `k * fault_hz`, k = 1..n_harmonics, are read off the Hann-windowed envelope
    spectrum of the whole band with `signal.harmonics`, searching within the larger of two bins
    and 2 % of the highest harmonic (slip moves real lines by 1-2 %).
    """
    freqs, spectrum = envelope_spectrum(signal, fs, window="hann")
    df = freqs[1] - freqs[0]
    search = jnp.maximum(2.0 * df, 0.02 * n_harmonics * fault_hz)
    lines = harmonics(freqs, spectrum, fault_hz, n_harmonics, search, window="hann")
    return {
        "fault_hz": jnp.asarray(fault_hz, signal.dtype),
        "line_hz": lines.freqs_hz,
        "line_amplitude": lines.amplitude,
        "line_prominence_db": lines.prominence_db,
        "rms": rms(signal),
        "kurtosis": kurtosis(signal),
        "crest_factor": crest_factor(signal),
    }


def fault_hz(fault: str, geometry: BearingGeometry, rpm: ArrayLike) -> jax.Array:
    """The characteristic frequency (Hz) of a fault: BPFO, BPFI or 2 BSF at `rpm`."""
    return defect_type(fault).fault_frequency(geometry, rpm)


@functools.lru_cache(maxsize=16)
def _chunk_function(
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
    """The jitted, sharded function from a (batch, 3) configuration array to its features.

    Cached on everything static, so repeated sweeps with the same settings reuse it.
    `vector_width` (bits) is XLA:CPU's preferred vector width, used if every device is a CPU.
    """
    cls = DEFECT_TYPES[fault]
    mesh = Mesh(np.asarray(devices), (_AXIS,))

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
        sim = simulate_batch(
            cls(width, depth),
            rpm=rpm,
            step_rpm=step_rpm,
            duration=duration,
            fs=fs,
            step_deg=step_deg,
            bearing_name=geometry,
            params=params,
            dtype=dtype,
            throw=False,  # one bad configuration must not end the sweep: see `finite`
        )
        return jax.vmap(reduce)(sim.signal, sim.finite, rpm)

    sharded = jax.shard_map(
        local,
        mesh=mesh,
        in_specs=(P(_AXIS), P()),
        out_specs=P(_AXIS),
        check_vma=False,  # purely per-device work; the solver's scan carries need no checks
    )
    options = None
    if vector_width is not None and all(d.platform == "cpu" for d in devices):
        options = {"xla_cpu_prefer_vector_width": int(vector_width)}
    return jax.jit(
        sharded,
        in_shardings=(NamedSharding(mesh, P(_AXIS)), NamedSharding(mesh, P())),
        out_shardings=NamedSharding(mesh, P(_AXIS)),
        compiler_options=options,
    ), mesh


def _global_array(host: np.ndarray, sharding: NamedSharding) -> jax.Array:
    # Each process builds only its addressable shards: works on one host and on many.
    host = np.asarray(host)
    return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index])


def _to_host(x: jax.Array) -> np.ndarray:
    if x.is_fully_addressable:
        return np.asarray(x)
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(x, tiled=True))


# ---------------------------------------------------------------------------------------------
# The store
# ---------------------------------------------------------------------------------------------


def _sha256_tree(tree) -> str:
    h = hashlib.sha256(str(jax.tree.structure(tree)).encode())
    for leaf in jax.tree.leaves(tree):
        a = np.asarray(leaf)
        h.update(str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


def _chunk_path(store: Path, k: int) -> Path:
    return store / f"chunk_{k:05d}.npz"


def _write_atomic(path: Path, write: Callable) -> None:
    """Write through `write(file)` to a temporary name, fsync, then rename over `path`."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    try:  # make the rename itself durable
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:
        pass  # not every platform can fsync a directory


def _read_manifest(store: Path) -> dict | None:
    path = store / MANIFEST
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SweepStoreError(f"{path}: not a readable sweep manifest ({exc})") from None


def _open_store(store: Path, manifest: dict, configs: np.ndarray) -> None:
    """Create the store, or check that the one there is this sweep (else SweepStoreError)."""
    if store.exists() and not store.is_dir():
        raise SweepStoreError(f"store {os.fspath(store)!r} exists and is not a directory")
    store.mkdir(parents=True, exist_ok=True)
    old = _read_manifest(store)
    if old is None:
        if any(_CHUNK_RE.match(p.name) for p in store.iterdir()):
            raise SweepStoreError(
                f"store {os.fspath(store)!r} holds chunk files but no {MANIFEST}: "
                "not a sweep store, or a damaged one; use an empty directory"
            )
        _write_atomic(store / CONFIGS, lambda f: np.save(f, configs, allow_pickle=False))
        text = json.dumps(manifest, indent=2, sort_keys=True)
        _write_atomic(store / MANIFEST, lambda f: f.write(text.encode()))
        return
    differ = sorted(k for k in set(old) | set(manifest) if old.get(k) != manifest.get(k))
    if differ:
        details = "; ".join(f"{k}: store {old.get(k)!r}, now {manifest.get(k)!r}" for k in differ)
        raise SweepStoreError(
            f"store {os.fspath(store)!r} holds a different sweep ({details}); resume it with "
            "the same arguments or use another directory"
        )
    for tmp in store.glob(".chunk_*.tmp"):  # left by a killed writer
        tmp.unlink(missing_ok=True)


def _chunk_done(path: Path, index: np.ndarray) -> bool:
    """Whether `path` is a complete chunk holding exactly the configurations `index`."""
    if not path.is_file():
        return False
    try:
        with np.load(path, allow_pickle=False) as z:
            return np.array_equal(z["index"], index) and all(k in z.files for k in FEATURES)
    except _DAMAGED:
        return False  # damaged: computed again and replaced


def _chunk_bounds(k: int, chunk_size: int, n: int) -> tuple[int, int]:
    return k * chunk_size, min((k + 1) * chunk_size, n)


# ---------------------------------------------------------------------------------------------
# sweep
# ---------------------------------------------------------------------------------------------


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
            module docstring). The result is then read back from it.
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
    name, cls = _fault_class(fault)
    configs, shape = configurations(widths, depths, rpms, grid=grid)
    geometry = _geometry(bearing)
    duration, fs, step_deg = (
        _positive(label, value)
        for label, value in (("duration", duration), ("fs", fs), ("step_deg", step_deg))
    )
    if not (isinstance(n_harmonics, int) and n_harmonics >= 1):
        raise ValueError(f"n_harmonics must be a positive int, got {n_harmonics!r}")
    widest = float(configs[:, 0].max())
    race_radius = float(cls(widest, 0.0).race_radius(geometry))
    if widest / race_radius >= geometry.ball_spacing:
        raise ValueError(
            f"defect width {widest * 1e3:.3g} mm is wider than the ball spacing on its race "
            f"({geometry.ball_spacing * race_radius * 1e3:.3g} mm for the {geometry.name}): "
            "two balls would sit in it at once"
        )
    step_rpm = float(configs[:, 2].max())
    devices = tuple(jax.devices() if devices is None else devices)
    if not devices:
        raise ValueError("devices is empty")
    n_dev = len(devices)
    n = configs.shape[0]
    dtype = jnp.dtype(jnp.result_type(float) if dtype is None else dtype)

    params_resolved = ModelParameters() if params is None else params
    params_arrays = jax.tree.map(
        lambda x: jnp.asarray(x, dtype) if _is_float(x) else x, params_resolved
    )
    dynamic_params, static_params = eqx.partition(params_arrays, eqx.is_array)

    store_path = None if store is None else Path(store)
    old = None if store_path is None else _read_manifest(store_path)
    if chunk_size is None:
        chunk_size = int(old["chunk_size"]) if old else DEFAULT_PER_DEVICE * n_dev
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, numbers.Integral):
        raise ValueError(f"chunk_size must be a positive int, got {chunk_size!r}")
    chunk_size = int(chunk_size)
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be a positive int, got {chunk_size!r}")
    n_chunks = -(-n // chunk_size)
    batch = -(-chunk_size // n_dev) * n_dev

    manifest = {
        "format": STORE_FORMAT,
        "fault": name,
        "bearing": geometry.name,
        "bearing_sha256": _sha256_tree(geometry),
        "duration": float(duration),
        "fs": float(fs),
        "step_deg": float(step_deg),
        "step_rpm": step_rpm,
        "n_harmonics": n_harmonics,
        "signals": bool(signals),
        "dtype": str(dtype),
        "chunk_size": chunk_size,
        "n_configs": n,
        "n_chunks": n_chunks,
        "shape": list(shape),
        "grid": bool(grid),
        "configs_sha256": _sha256_tree(configs),
        "params_sha256": _sha256_tree(params_arrays),
        "version": _version(),
    }
    leader = jax.process_index() == 0
    done = np.zeros(n_chunks, dtype=bool)
    if store_path is not None:
        if leader:
            _open_store(store_path, manifest, configs)
            for k in range(n_chunks):
                lo, hi = _chunk_bounds(k, chunk_size, n)
                done[k] = _chunk_done(_chunk_path(store_path, k), np.arange(lo, hi))
        if jax.process_count() > 1:
            from jax.experimental import multihost_utils

            done = np.asarray(multihost_utils.broadcast_one_to_all(done))

    def size(k) -> int:
        lo, hi = _chunk_bounds(k, chunk_size, n)
        return hi - lo

    finished = sum(size(k) for k in np.flatnonzero(done))  # configurations on disk

    todo = [int(k) for k in np.flatnonzero(~done)]
    pieces: dict[int, dict] = {}
    if todo:
        fn, mesh = _chunk_function(
            name,
            geometry,
            static_params,
            float(duration),
            float(fs),
            float(step_deg),
            step_rpm,
            n_harmonics,
            bool(signals),
            dtype,
            devices,
            CPU_VECTOR_WIDTH,
        )
        batch_sharding = NamedSharding(mesh, P(_AXIS))
        replicated = NamedSharding(mesh, P())
        dyn = jax.tree.map(lambda x: _global_array(np.asarray(x), replicated), dynamic_params)
        if progress is not None and finished:
            progress(finished / n)

        def dispatch(k):
            lo, hi = _chunk_bounds(k, chunk_size, n)
            rows = configs[lo:hi]
            # Pad to the one compiled shape with copies of a real configuration (no NaN).
            rows = np.concatenate([rows, np.repeat(rows[-1:], batch - rows.shape[0], axis=0)])
            return k, lo, hi, fn(_global_array(rows, batch_sharding), dyn)

        def finish(k, lo, hi, out):
            piece = {key: _to_host(v)[: hi - lo] for key, v in out.items()}
            piece = {"index": np.arange(lo, hi), "configs": configs[lo:hi], **piece}
            if store_path is not None:
                if leader:
                    _write_atomic(_chunk_path(store_path, k), lambda f: np.savez(f, **piece))
            else:
                pieces[k] = piece
            nonlocal finished
            finished += hi - lo
            if progress is not None:
                progress(finished / n)

        # Dispatch the next chunk before fetching the last, so the devices keep busy while
        # the host writes.
        pending = None
        for k in todo:
            launched = dispatch(k)
            if pending is not None:
                finish(*pending)
            pending = launched
        finish(*pending)

    if store_path is not None:
        # Only process 0 reads the store; the others have nothing to assemble from.
        return load_sweep(store_path, signals=signals) if leader else None
    return _assemble(manifest, configs, [pieces[k] for k in range(n_chunks)])


def _positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


def _version() -> str:
    from . import __version__

    return __version__


def _assemble(manifest: dict, configs: np.ndarray, pieces: list[dict]) -> SweepResult:
    def cat(key):
        return np.concatenate([p[key] for p in pieces], axis=0)

    signal = cat("signal") if pieces and "signal" in pieces[0] else None
    return SweepResult(
        fault=manifest["fault"],
        bearing=manifest["bearing"],
        shape=tuple(int(s) for s in manifest["shape"]),
        grid=bool(manifest["grid"]),
        duration=float(manifest["duration"]),
        fs=float(manifest["fs"]),
        step_deg=float(manifest["step_deg"]),
        step_rpm=float(manifest["step_rpm"]),
        widths=configs[:, 0],
        depths=configs[:, 1],
        rpms=configs[:, 2],
        signal=signal,
        **{key: cat(key) for key in FEATURES},
    )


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
    manifest = _read_manifest(path)
    if manifest is None:
        raise SweepStoreError(f"{os.fspath(path)!r} is not a sweep store (no {MANIFEST})")
    if manifest.get("format") != STORE_FORMAT:
        raise SweepStoreError(
            f"{os.fspath(path)!r}: store format {manifest.get('format')!r}, expected "
            f"{STORE_FORMAT!r}"
        )
    configs = np.load(path / CONFIGS, allow_pickle=False)
    n, chunk_size = int(manifest["n_configs"]), int(manifest["chunk_size"])
    n_h = int(manifest["n_harmonics"])
    keep_signals = signals and bool(manifest["signals"])
    n_samples = max(1, round(float(manifest["duration"]) * float(manifest["fs"])))
    pieces, missing = [], []
    for k in range(int(manifest["n_chunks"])):
        lo, hi = _chunk_bounds(k, chunk_size, n)
        chunk = _chunk_path(path, k)
        if not chunk.is_file():
            missing.append(k)
            if partial:
                m = hi - lo
                nan1, nan2 = np.full(m, np.nan), np.full((m, n_h), np.nan)
                piece = {key: nan1 for key in ("fault_hz", "rms", "kurtosis", "crest_factor")}
                piece |= {key: nan2 for key in ("line_hz", "line_amplitude", "line_prominence_db")}
                piece["finite"] = np.zeros(m, dtype=bool)
                if keep_signals:
                    piece["signal"] = np.full((m, n_samples), np.nan, np.float32)
                pieces.append(piece)
            continue
        keys = FEATURES + (("signal",) if keep_signals else ())
        try:
            with np.load(chunk, allow_pickle=False) as z:
                index = z["index"]
                piece = {key: z[key] for key in keys}
        except _DAMAGED as exc:
            raise SweepStoreError(
                f"{chunk}: damaged ({exc}); run the same sweep again to compute it anew"
            ) from None
        if not np.array_equal(index, np.arange(lo, hi)):
            raise SweepStoreError(f"{chunk}: holds other configurations than chunk {k}")
        pieces.append(piece)
    if missing and not partial:
        shown = ", ".join(str(k) for k in missing[:10]) + (", ..." if len(missing) > 10 else "")
        raise SweepStoreError(
            f"store {os.fspath(path)!r} is incomplete: {len(missing)} of "
            f"{manifest['n_chunks']} chunks missing ({shown}); run the same sweep again to "
            "finish it, or pass partial=True"
        )
    return _assemble(manifest, configs, pieces)
