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
- **Bounded memory.** Configurations go through in chunks of at most `chunk_size` (see Chunks
  below); a smaller chunk is padded (with copies of its last configuration, dropped afterwards)
  to the largest one's shape, so it does not compile again. Memory is that of one chunk (two
  while the next is dispatched), whatever the size of the sweep.
- **Devices.** Each chunk is split over a 1-D `jax.sharding.Mesh` of the devices (axis
  `"configs"`): the configurations carry a `NamedSharding` over that axis and every device
  simulates its own slice (`jax.shard_map` around the batched simulation; no communication).
- **Batch-minor.** A device's configurations run through one RK4 loop whose state has the
  configurations as its last axis (a batched `simulate`, `solver.integrate_rk4`), so they
  fill the CPU's vector lanes; equal to `jax.vmap` of `simulate` to rounding, and compiled for
  512-bit vectors on CPUs. Measured with 64 configurations on a 2-core AVX-512 Xeon:
  ~200-300 ns per RK4 step and configuration, against ~420-540 for the vmap of `simulate`.
  The default chunk size is a multiple of the device count; the compiled chunk is padded up to
  one where the chunks are not.
- **Resumable store.** With `store=DIR` every finished chunk is written at once to a Zarr v3
  group; a killed sweep started again with the same arguments verifies what is on disk, keeps
  every intact chunk, computes the rest (and any damaged chunk) and gives the same numbers bit
  for bit. `load_sweep(DIR)` reads it back as a `SweepResult`; `xarray.open_zarr(DIR)` reads
  it as a labelled Dataset.

Chunks. A chunk is one unit of work and one unit of storage. For a grid, chunks are blocks of
the (width, depth, speed) grid of at most `chunk_size` configurations, filled from the speed axis
back (whole rows of speeds, then of depths, then widths: `chunk_shape` in the attributes); for a
list, `chunk_size` consecutive configurations. Every stored array is chunked the same way, so
block `k` is exactly one Zarr chunk of each array.

Store format (`bearing_jax.sweep/2`, a Zarr v3 group; `zarr`, `xarray` or any Zarr v3 reader
opens it):

- Group attributes: what the sweep is: `format`, `fault`, `bearing` and `bearing_sha256` (the
  geometry), `duration` (s), `fs` (Hz), `step_deg`, `step_rpm` (rev/min), `units` (of those),
  `n_harmonics`, `signals`, `dtype`, `chunk_size`, `chunk_shape`, `n_configs`, `n_chunks`,
  `shape`, `grid`, the SHA-256 of the configurations and of the model parameters, and the
  package `version`. A restart compares them with its own arguments and refuses
  (`SweepStoreError`, naming the fields that differ) instead of mixing two sweeps.
- One array per feature (`SweepResult`'s names), dimensions `(width, depth, rpm[, harmonic])`
  for a grid, `(config[, harmonic])` for a list; `signal` adds `time` (float32, with
  `signals=True`). Each has `units` and `long_name` attributes; `dimension_names` carry the
  dimensions.
- Coordinates: `width` and `depth` (m), `rpm` (the shaft speed, units "rev/min"), `harmonic`
  (1..n_harmonics), `time` (s from the first sample). For a list, `width`, `depth` and `rpm` run
  along `config` (named in each array's `coordinates` attribute, so xarray makes them
  coordinates).
- `chunks_done/sha256`, shape (n_chunks, 32): the SHA-256 of each finished chunk's data,
  written after its arrays (zeros: not finished). A subgroup, so xarray does not list it.
- Metadata consolidated into the root `zarr.json` (what `xarray.open_zarr` reads first), written
  once when the store is created; chunks do not change it.

Every array chunk ends with a CRC-32C (the `crc32c` codec), so a damaged byte is found on read.
A chunk counts as done only when its record is there, every array's chunk decodes and the data
hash to the record: a resume checks all of that for every chunk (all of its data) and computes
any chunk that fails again, with a `SweepStoreWarning`; `load_sweep` checks the same and names a
damaged chunk (`SweepStoreError`: run the same sweep again to repair it). Zarr writes each file
under a temporary name and renames it; a kill leaves at most such a file (removed on the next
start) and an unfinished chunk without its record.

One writer: `DIR/sweep.lock` names the process writing the store (pid, host, since when). A
second sweep into the same store is refused at once (`SweepStoreError` naming the holder); the
lock of a sweep that no longer runs (same host, its process gone) is taken over with a
`SweepStoreWarning`. The lock is released however the sweep ends. Reading needs no lock.

Before the store is touched, every argument is checked, including the simulator's own checks
(the record length, the solver step against `fs`, the step count and memory of one chunk, every
configuration's physics) and the features' needs (`MIN_FAULT_PERIODS` periods of the slowest
fault frequency in the record, the highest harmonic's search below the Nyquist frequency): a
refused sweep writes nothing. A directory that is neither empty nor a sweep store is refused.
A store of the old `.npz` format (`manifest.json`, `configs.npy`, `chunk_XXXXX.npz`) is still
read by `load_sweep`; `sweep` refuses to resume it (start a new directory).

Reading a store with xarray::

    import xarray as xr

    ds = xr.open_zarr("sweeps/outer")  # dims width, depth, rpm, harmonic
    line = ds.line_amplitude.sel(harmonic=1)  # m/s^2, over (width, depth, rpm)
    line.sel(rpm=1797.0).plot()  # width x depth at one speed
    print(ds.attrs["fs"], ds.rpm.attrs["units"])  # 48000.0 rev/min

Multi-host: run the same program on every host, calling `jax.distributed.initialize()` before
JAX does anything else; `jax.devices()` then lists the devices of all hosts and `sweep` builds
its mesh over all of them. Every process must pass the same arguments. Each process builds only
its own devices' share of each chunk (`jax.make_array_from_callback`), the chunk's features are
gathered to every process, and process 0 alone holds the lock and reads and writes the store
(it decides which chunks are done and broadcasts that), so the store needs to be reachable from
process 0 only::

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

from ._errors import SweepStoreError as SweepStoreError
from ._errors import SweepStoreWarning as SweepStoreWarning
from ._features import FEATURES as FEATURES
from ._features import MIN_FAULT_PERIODS as MIN_FAULT_PERIODS
from ._features import fault_hz as fault_hz
from ._features import features as features
from ._grid import configurations as configurations
from ._result import SweepResult as SweepResult
from ._sweep import load_sweep as load_sweep
from ._sweep import sweep as sweep

__all__ = [
    "FEATURES",
    "MIN_FAULT_PERIODS",
    "SweepResult",
    "SweepStoreError",
    "SweepStoreWarning",
    "configurations",
    "fault_hz",
    "features",
    "load_sweep",
    "sweep",
]
