"""`simulate`: one call from defect and speed to the measured vibration signal."""

from __future__ import annotations

import functools
import math
import os
import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from ._checks import NON_NEGATIVE, POSITIVE, Pending, Rule, at_most, check, raise_if
from ._kernels import CPU_VECTOR_WIDTH
from ._precision import float64_by_default, traced
from ._progress import reporting
from .antialias import DEFAULT_OVERSAMPLE, HALF_LENGTH, decimate
from .contact import hertz_constant
from .defects import AbstractDefect, NoDefect
from .devices import shard_over_devices
from .geometry import BearingGeometry
from .geometry import bearing as resolve_bearing
from .model import BearingModel, ModelParameters
from .solver import AbstractSolver, as_solver

if TYPE_CHECKING:
    import diffrax

DEFAULT_STEP_DEG = 0.01  # the paper's step: 0.01 deg of shaft rotation
DEFAULT_SETTLE = 0.01  # s simulated and dropped before the first output sample
DTYPES = (jnp.float32, jnp.float64)  # what the solver supports
# Hertz's contact theory holds for deflections small against the ball: a load that would
# press one ball this fraction of its diameter into the races is refused.
MAX_CONTACT_DEFLECTION = 0.02
# The coarsest step whose accuracy is measured (envelope lines within 1e-3 of Dopri8 at
# 0.22 deg: benchmarks/README.md); a coarser one runs with a warning.
MAX_MEASURED_STEP_DEG = 0.22
# The anti-aliasing filter spans 2 HALF_LENGTH + 1 output samples: a shorter output is
# shorter than the filter's own response, so it is refused.
MIN_OUTPUT_SAMPLES = 2 * HALF_LENGTH + 1
# Runs above this many RK4 steps per configuration (about 7 minutes at the measured 0.4 us a
# step on one CPU core) are refused unless `max_steps` is raised: a slip of a unit (an rpm of
# 1e7, a step of 1e-6 deg) should not run for hours.
DEFAULT_MAX_STEPS = 10**9
# An estimate of the bytes a run holds per internal sample and state entry: the states, their
# decimated outputs and the filter's working copies, about five float64 copies in all.
_BYTES_PER_STATE_SAMPLE = 5 * 8


class SimulationError(RuntimeError):
    """The simulation produced a non-finite state."""


NOT_FINITE = (
    "the simulated state is not finite: the solver step is too large for the contact "
    "stiffness (try a smaller step_deg), or the load, depth or parameters are unphysical"
)


class Simulation(eqx.Module):
    """Output of `simulate`, sampled at `fs`; arrays have the sample axis first (after the
    configuration axis of a batched run).

    Attributes:
        signal: the measured channel (m/s^2): housing vertical acceleration, like CWRU's
            12 o'clock accelerometer, or the resonator's acceleration when it is on.
        accel_x, accel_y: housing (outer race) acceleration (m/s^2).
        inner_displacement, outer_displacement: (x, y) of shaft and housing (m), shape (n, 2).
        inner_velocity, outer_velocity: (m/s), shape (n, 2).
        inner_acceleration, outer_acceleration: (m/s^2), shape (n, 2).
        fs: sample rate (Hz). rpm: shaft speed (rev/min).
        dt: solver step actually used (s). n_substeps: solver steps per internal sample.
        finite: whether every output is finite.
    """

    signal: Array
    accel_x: Array
    accel_y: Array
    inner_displacement: Array
    outer_displacement: Array
    inner_velocity: Array
    outer_velocity: Array
    inner_acceleration: Array
    outer_acceleration: Array
    fs: float = eqx.field(static=True)
    rpm: ArrayLike
    dt: ArrayLike
    n_substeps: int = eqx.field(static=True)
    finite: Array

    @property
    def time(self) -> Array:
        """Sample times (s) from the first output sample."""
        return jnp.arange(self.signal.shape[-1]) / self.fs


def _concrete(x) -> float | None:
    if isinstance(x, jax.core.Tracer):
        return None
    arr = np.asarray(x)
    return float(arr) if arr.size == 1 else None


def _is_float(x) -> bool:
    # eqx.is_inexact_array_like trips over tracers in this JAX version; this is its intent.
    if isinstance(x, float | complex):
        return True
    return hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.inexact)


def _check_positive(name: str, value) -> float | None:
    """`value` as a float if it is one concrete number (None if traced or an array); raises
    ValueError if it, or any entry of a concrete array, is not positive and finite."""
    check(name, value, POSITIVE, None)
    return _concrete(value)


def solver_step(rpm: float, fs: float, step_deg: float, oversample: int) -> tuple[int, float]:
    """Sub-steps per internal sample and the step (s) for a requested step in degrees.

    The step is shrunk, never grown, so a whole number of steps fits one internal sample.
    """
    requested = step_deg / 360.0 / (rpm / 60.0)
    internal = 1.0 / (oversample * fs)
    n_sub = max(1, math.ceil(internal / requested - 1e-9))
    return n_sub, internal / n_sub


def _internal_samples(n_out: int, fs: float, settle: float, oversample: int) -> tuple[int, int]:
    """The first internal sample kept (after `settle` s and the filter's guard) and the
    internal samples of a run of `n_out` output samples."""
    guard = HALF_LENGTH * oversample
    first = max(guard + 1, math.ceil(settle * fs * oversample))
    return first, first + oversample * (n_out - 1) + guard + 1


def solver_steps(
    rpm: float,
    duration: float,
    fs: float,
    step_deg: float,
    *,
    settle: float = DEFAULT_SETTLE,
    oversample: int = DEFAULT_OVERSAMPLE,
) -> float:
    """The RK4 steps `simulate` takes for one configuration at these settings, as it counts
    them (a float: inf where the count is beyond float64)."""
    try:
        n_sub, _ = solver_step(rpm, fs, step_deg, oversample)
        _, n_internal = _internal_samples(max(1, round(duration * fs)), fs, settle, oversample)
        return float(n_internal) * n_sub
    except (ZeroDivisionError, OverflowError):
        return math.inf


def _run_size(step_rpm, fs, duration, step_deg, oversample) -> tuple[int, float, int]:
    """Sub-steps per internal sample, the step (s) and the output samples of a run: ValueError
    for a sample rate above the solver's or too few samples (ZeroDivisionError or
    OverflowError where the numbers are beyond float64)."""
    n_sub, dt = solver_step(step_rpm, fs, step_deg, oversample)
    requested_dt = step_deg / 360.0 / (step_rpm / 60.0)
    if 1.0 / fs < requested_dt:
        raise ValueError(
            f"fs = {fs:g} Hz is above the solver rate ({1.0 / requested_dt:.4g} Hz at "
            f"step_deg = {step_deg:g} and {step_rpm:g} rpm): lower fs or step_deg"
        )
    n_out = max(1, round(duration * fs))
    if n_out < MIN_OUTPUT_SAMPLES:
        raise ValueError(
            f"duration = {duration:g} s gives {n_out} samples at fs = {fs:g} Hz: at least "
            f"{MIN_OUTPUT_SAMPLES} are needed (duration >= {MIN_OUTPUT_SAMPLES / fs:.3g} s)"
        )
    return n_sub, dt, n_out


@float64_by_default
def simulate(
    defect: AbstractDefect | None = None,
    *,
    rpm: ArrayLike,
    duration: float,
    fs: float = 12_000.0,
    step_deg: float = DEFAULT_STEP_DEG,
    bearing: BearingGeometry | str = "6205",
    params: ModelParameters | None = None,
    settle: float = DEFAULT_SETTLE,
    oversample: int = DEFAULT_OVERSAMPLE,
    step_rpm: float | None = None,
    solver: AbstractSolver | diffrax.AbstractSolver | None = None,
    dtype=None,
    throw: bool = True,
    progress: Callable[[float], None] | None = None,
    max_steps: int | None = DEFAULT_MAX_STEPS,
    checks: bool = True,
) -> Simulation:
    """Simulate the bearing's vibration, for one configuration or a batch of them.

    A batch: the defect's array fields (e.g. width and depth, m) and `rpm` are each either
    one value or a 1-D array of B values, one per configuration; everything else
    (parameters, bearing, step) is shared. The result's arrays then carry the batch first,
    as `jax.vmap` of single runs would, and equal them to rounding. The fixed-step solver
    runs a batch with the configurations as its vector lanes (`solver.integrate_rk4`),
    faster than that vmap.

    Args:
        defect: `OuterRaceDefect`, `InnerRaceDefect`, `BallDefect` or `NoDefect` (None).
        rpm: shaft speed (rev/min); may be traced (jit, vmap, grad) if `step_rpm` is given.
        duration: length of the output (s), after `settle` s that are simulated and dropped.
        fs: output sample rate (Hz).
        step_deg: solver step in degrees of shaft rotation (0.01, the paper's).
        bearing: geometry preset ("6205", "paper", "6203") or a `BearingGeometry`.
        params: model parameters (defaults: `ModelParameters()`).
        settle: time simulated before the first output sample (s).
        oversample: internal grid rate over fs for anti-aliasing (see `antialias`).
        step_rpm: the speed that sets the (static) number of solver steps; defaults to rpm
            (the fastest of a batch), needed when rpm is traced.
        solver: `RK4()` (None, the default: fixed-step RK4 at `step_deg`), `Diffrax(...)` or a bare
            diffrax solver (e.g. `diffrax.Dopri8()`) for an adaptive reference run.
        dtype: jnp.float64 (the default) or jnp.float32.
        throw: raise `SimulationError` if the result is not finite (under a caller's jit,
            equinox's runtime error with the same message); else check `finite`.
        progress: called with the fraction done (0..1), from inside the compiled loop.
        max_steps: the most RK4 steps per configuration a run may take (None: no limit).
        checks: check traced inputs (under the caller's jit, grad or vmap) at run time with
            `eqx.error_if`. Concrete inputs are always checked. A caller that keeps its
            traced values in range by construction (`identify`'s search box, `sweep`'s
            checked grid) turns this off, so that its compiled program is exactly the
            unchecked one.

    Raises:
        ValueError: an argument out of range, a run above `max_steps` steps, or one whose
            arrays would not fit in this machine's memory.
        SimulationError: the state became non-finite (eager calls with `throw`).

    Returns:
        A `Simulation`.
    """
    solver = as_solver(solver)
    model, dt, grid, pending = _prepare(
        defect,
        rpm,
        duration,
        fs,
        step_deg,
        bearing,
        params,
        settle,
        oversample,
        step_rpm,
        dtype,
    )
    _check_size(model, grid, max_steps)
    devices = _batch_devices(model, dt)
    with reporting(progress, grid.n_internal) as meter:
        if devices is None:
            sim = _simulate(model, dt, grid, solver, meter)
        else:
            dynamic, static = eqx.partition((model, dt, meter), eqx.is_array)
            sim = _split_program(static, grid, solver, devices)(dynamic)
    if not traced((model, dt)):
        # Called eagerly: the inputs were checked as they came; a non-finite run raises here.
        if throw and not bool(np.all(np.asarray(sim.finite))):
            raise SimulationError(NOT_FINITE)
        return sim
    # Traced (under the caller's jit, grad or vmap): the checks travel with the result
    # (eqx.error_if), the inputs' first, so a bad input is named before the non-finite state
    # it causes.
    pending = pending if checks else []
    if throw:
        pending = [*pending, (~jnp.all(sim.finite), NOT_FINITE)]
    return raise_if(sim, pending)


class _Grid(NamedTuple):
    """The static sizes of a run: solver steps per internal sample, internal and output
    sample counts, the internal index of the first output sample, the oversampling factor
    and the output rate (Hz)."""

    n_sub: int
    n_internal: int
    n_out: int
    first: int
    oversample: int
    fs: float


def _prepare(
    defect,
    rpm,
    duration,
    fs,
    step_deg,
    bearing,
    params,
    settle,
    oversample,
    step_rpm,
    dtype,
):
    """Checked arguments of `simulate`: the model (float leaves as `dtype` arrays), the step
    dt (s), the run's static `_Grid`, and the pending checks of traced values."""
    geometry = resolve_bearing(bearing)
    defect = NoDefect() if defect is None else defect
    dtype = jnp.result_type(float) if dtype is None else jnp.dtype(dtype)
    if dtype not in DTYPES:
        raise ValueError(f"dtype must be jnp.float32 or jnp.float64, got {dtype}")
    _check_positive("rpm", rpm)
    fs = _check_positive("fs", fs)
    duration = _check_positive("duration", duration)
    step_deg = _check_positive("step_deg", step_deg)
    if fs is None or duration is None or step_deg is None:
        raise ValueError("fs, duration and step_deg must be concrete Python numbers (static)")
    if settle < 0:
        raise ValueError(f"settle must be non-negative, got {settle!r}")
    if step_rpm is None:
        if isinstance(rpm, jax.core.Tracer):
            raise ValueError("rpm is traced: pass step_rpm (a Python float) to fix the step count")
        step_rpm = float(np.max(np.asarray(rpm)))  # the fastest of a batch
    step_rpm = _check_positive("step_rpm", step_rpm)

    try:
        n_sub, dt, n_out = _run_size(step_rpm, fs, duration, step_deg, oversample)
    except (ZeroDivisionError, OverflowError):
        raise ValueError(
            f"rpm = {step_rpm:g}, fs = {fs:g}, duration = {duration:g} and step_deg ="
            f" {step_deg:g} give no finite number of solver steps: check their units (rev/min,"
            " Hz, s, deg)"
        ) from None
    if step_deg > MAX_MEASURED_STEP_DEG:
        warnings.warn(
            f"step_deg = {step_deg:g} is coarser than {MAX_MEASURED_STEP_DEG} deg, the coarsest "
            "step whose accuracy is measured (docs/solver.md): the signal may be far from the "
            "converged one",
            stacklevel=3,
        )
    first, n_internal = _internal_samples(n_out, fs, settle, oversample)

    model = BearingModel.build(defect, rpm, geometry, params)
    pending = check_model(model)
    _batch_size(model)
    # Every physical float becomes an array, so it is traced: no recompilation when a width,
    # depth or speed changes.
    model = jax.tree.map(lambda x: jnp.asarray(x, dtype) if _is_float(x) else x, model)
    grid = _Grid(n_sub, n_internal, n_out, first, oversample, float(fs))
    return model, jnp.asarray(dt, dtype), grid, pending


def _count(n: int) -> str:
    """A whole number for a message, in 3 digits (an int beyond float64 as its power of 10)."""
    return f"{n:.3g}" if n < 1e300 else f"1e{len(str(n)) - 1}"


def _check_size(model: BearingModel, grid: _Grid, max_steps: int | None) -> None:
    """Refuse a run above `max_steps` RK4 steps, or one whose arrays exceed the memory."""
    steps = grid.n_internal * grid.n_sub
    if max_steps is not None and steps > max_steps:
        raise ValueError(
            f"this run takes {_count(steps)} solver steps per configuration, above "
            f"max_steps = {max_steps:.3g}: check rpm, duration and step_deg, or pass a larger "
            "max_steps (None for no limit)"
        )
    batch = _batch_size(model) or 1
    needed = grid.n_internal * model.state_size * batch * _BYTES_PER_STATE_SAMPLE
    available = _physical_memory()
    if available is not None and needed > available:
        raise ValueError(
            f"this run needs about {needed / 2**30:.3g} GiB for its {grid.n_internal:.3g} "
            f"internal samples, more than this machine's {available / 2**30:.3g} GiB: shorten "
            "the duration, lower fs, or run it in pieces"
        )


def _batch_devices(model: BearingModel, dt) -> tuple | None:
    """The devices an eager batch is split over (`jax.devices()`, every core where the host has
    one device per core: see `bearing_jax.devices`), or None to run it on one device: one
    configuration, one device, or a call under the caller's jit, grad or vmap (whose program
    is the caller's to place)."""
    batch = _batch_size(model)
    if batch is None or batch < 2 or traced((model, dt)):
        return None
    devices = tuple(jax.devices())
    return devices if len(devices) > 1 else None


@functools.lru_cache(maxsize=16)
def _split_program(static, grid: _Grid, solver: AbstractSolver, devices: tuple):
    """`_simulate` of a batch split over `devices`, compiled for XLA:CPU's widest vectors
    (`CPU_VECTOR_WIDTH`, as `sweep` runs) where they are all CPUs; cached on the static parts.
    The function takes the array leaves of (model, dt, progress meter)."""
    options = None
    if all(d.platform == "cpu" for d in devices):
        options = {"xla_cpu_prefer_vector_width": CPU_VECTOR_WIDTH}

    def run(dynamic):
        model, dt, meter = eqx.combine(dynamic, static)
        return _simulate(model, dt, grid, solver, meter, devices)

    return jax.jit(run, compiler_options=options)


def _physical_memory() -> int | None:
    """This machine's physical memory (bytes), where the OS says."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def _batch_size(model: BearingModel) -> int | None:
    """B for a batch (the defect's fields and the speed: scalars or 1-D arrays of one length
    B), None for one configuration; a ValueError for any other shapes."""
    leaves = jax.tree.leaves((model.defect, model.shaft_rate))
    shapes = {jnp.shape(x) for x in leaves} - {()}
    if not shapes:
        return None
    if len(shapes) != 1 or len(next(iter(shapes))) != 1:
        raise ValueError(
            "simulate: the defect's fields and rpm must be scalars or 1-D arrays of one "
            f"length B (one per configuration), got shapes {sorted(shapes)}"
        )
    return next(iter(shapes))[0]


# One compiled program per geometry, rather than one per operation of an eager call.
_hertz_constant = eqx.filter_jit(hertz_constant)


def check_model(model: BearingModel) -> Pending:
    """Check the model's physics (`_checks.check`): a ValueError now for a concrete value out
    of range; the conditions of traced ones, for `_checks.raise_if` on the result."""
    g, defect, p = model.geometry, model.defect, model.params
    pending: Pending = []
    if not isinstance(defect, NoDefect):
        spacing = g.ball_spacing * float(defect.race_radius(g))
        narrower = Rule(
            lambda x, xp: x < spacing,
            f"narrower than the ball spacing on its race ({spacing * 1e3:.3g} mm for the "
            f"{g.name}: two balls would sit in it at once)",
        )
        ball = float(g.ball_radius)
        reachable = at_most(ball, f"at most the ball radius ({ball * 1e3:.3g} mm)")
        for rule in (POSITIVE, narrower):
            check("defect width", defect.width, rule, pending, unit="m")
        for rule in (NON_NEGATIVE, reachable):
            check("defect depth", defect.depth, rule, pending, unit="m")
    check("rpm", model.shaft_rate, POSITIVE, pending)  # a concrete rpm is checked before
    p.check(pending)
    with jax.ensure_compile_time_eval():  # the Hertz constant of a preset is concrete
        hertz = _hertz_constant(g) if p.hertz is None else p.hertz
        limit = hertz * (MAX_CONTACT_DEFLECTION * g.ball_diameter) ** 1.5
    if not traced(limit):
        limit = float(limit)  # a Python float, so that comparing with it stages nothing
    shown = "the limit" if traced(limit) else f"{limit:.3g} N"
    heavy = Rule(
        lambda x, xp: xp.isfinite(x) & (x <= limit),
        f"at most {shown} for the {g.name} (it would press one ball "
        f"{MAX_CONTACT_DEFLECTION:.0%} of its diameter into the races, beyond Hertz contact "
        "theory)",
    )
    check("load", p.load, heavy, pending, unit="N")
    return pending


def _batch_axis(x) -> int | None:
    return 0 if jnp.ndim(x) == 1 else None


@eqx.filter_jit
def _simulate(
    model, dt, grid: _Grid, solver: AbstractSolver, progress, devices: tuple | None = None
) -> Simulation:
    internal_dt = dt * grid.n_sub
    # t = 0 is the first output sample; the run starts `first` internal samples earlier, with
    # the angles set back to match, so outputs line up whatever fs and settle are.
    t0 = -grid.first * internal_dt
    n = model.n_dof

    def start(defect, shaft_rate):
        m = eqx.tree_at(lambda m: (m.defect, m.shaft_rate), model, (defect, shaft_rate))
        y0 = m.initial_state(m.cage_rate * t0)
        return y0.at[2 * n + 1].set(m.shaft_rate * t0).at[2 * n + 2].set(m.spin_rate * t0)

    def outputs(y0, ys):
        return _outputs(y0, ys, internal_dt, n, grid.n_out, grid.first, grid.oversample)

    batch = _batch_size(model)
    if batch is None:
        y0 = start(model.defect, model.shaft_rate)
        ys = solver.integrate(model, y0, dt, grid.n_internal, grid.n_sub, t0=t0, progress=progress)
        sim = outputs(y0, ys)
        return _finish(sim, grid, model.shaft_rate, dt)

    # One initial state per configuration, by vmap over the batched leaves (the defect's and
    # the speed's; a parameter array such as Slip's phases is shared even if it happens to
    # have B entries): the same code and bits as one configuration's.
    def run(rows, shared):
        model, progress = shared
        model = eqx.tree_at(lambda m: (m.defect, m.shaft_rate), model, rows)
        axes = jax.tree.map(_batch_axis, rows)
        y0 = jax.vmap(start, in_axes=axes)(*rows)  # (B, state)
        ys = solver.integrate(
            model, y0.T, dt, grid.n_internal, grid.n_sub, t0=t0, progress=progress
        )
        # Post-processing per configuration, as under vmap (FFT convolutions along time).
        return jax.vmap(outputs, in_axes=(0, 2))(y0, ys)

    rows = (model.defect, model.shaft_rate)
    if devices is None:
        sim = run(rows, (model, progress))
    else:
        # Each device runs its share of the configurations: every leaf one value per row.
        rows = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,)), rows)
        sim = shard_over_devices(run, rows, (model, progress), devices=devices)
    shaft_rate = jnp.broadcast_to(model.shaft_rate, (batch,))
    return _finish(sim, grid, shaft_rate, jnp.broadcast_to(dt, (batch,)))


def _outputs(y0, ys, internal_dt, n, n_out, first, oversample) -> dict:
    """Anti-aliased, decimated outputs of one trajectory: `y0` (state,) and the states `ys`
    (n_internal, state) at the ends of the internal samples, each `internal_dt` s long."""
    ys = jnp.concatenate([y0[None], ys])
    positions, velocities = ys[1:, :n], ys[1:, n : 2 * n]
    # Exact interval-mean acceleration: the first anti-aliasing stage.
    accelerations = jnp.diff(ys[:, n : 2 * n], axis=0) / internal_dt
    # Sample i of `accelerations` is the mean over the interval ending at time index i + 1:
    # centred half an interval early, which the midpoint filter takes back.
    points = decimate(
        jnp.concatenate([positions, velocities], axis=1), oversample, n_out, first - 1
    )
    acc = decimate(accelerations, oversample, n_out, first, midpoint=True)
    pos, vel = points[:, :n], points[:, n:]
    out = jnp.concatenate([points, acc], axis=1)
    return {
        "signal": acc[:, 4] if n == 5 else acc[:, 3],
        "accel_x": acc[:, 2],
        "accel_y": acc[:, 3],
        "inner_displacement": pos[:, 0:2],
        "outer_displacement": pos[:, 2:4],
        "inner_velocity": vel[:, 0:2],
        "outer_velocity": vel[:, 2:4],
        "inner_acceleration": acc[:, 0:2],
        "outer_acceleration": acc[:, 2:4],
        "finite": jnp.all(jnp.isfinite(out)),
    }


def _finish(sim: dict, grid: _Grid, shaft_rate, dt) -> Simulation:
    return Simulation(
        **sim,
        fs=grid.fs,
        rpm=shaft_rate * (60.0 / (2.0 * jnp.pi)),
        dt=dt,
        n_substeps=grid.n_sub,
    )
