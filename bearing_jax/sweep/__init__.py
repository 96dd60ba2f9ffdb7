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
  configurations as its last axis (a batched `simulate`, `solver.integrate_rk4`), so they
  fill the CPU's vector lanes; equal to `jax.vmap` of `simulate` to rounding, and compiled for
  512-bit vectors on CPUs. Measured with 64 configurations on a 2-core AVX-512 Xeon:
  ~200-300 ns per RK4 step and configuration, against ~420-540 for the vmap of `simulate`.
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

from ._errors import SweepStoreError as SweepStoreError
from ._errors import SweepStoreWarning as SweepStoreWarning
from ._features import FEATURES as FEATURES
from ._features import fault_hz as fault_hz
from ._features import features as features
from ._grid import configurations as configurations
from ._result import SweepResult as SweepResult
from ._sweep import load_sweep as load_sweep
from ._sweep import sweep as sweep

__all__ = [
    "FEATURES",
    "SweepResult",
    "SweepStoreError",
    "SweepStoreWarning",
    "configurations",
    "fault_hz",
    "features",
    "load_sweep",
    "sweep",
]
