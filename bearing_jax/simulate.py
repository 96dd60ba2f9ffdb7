"""`simulate`: one call from defect and speed to the measured vibration signal."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from .antialias import DEFAULT_OVERSAMPLE, HALF_LENGTH, decimate
from .defects import AbstractDefect, NoDefect
from .geometry import BearingGeometry, bearing
from .model import BearingModel, ModelParameters
from .solver import (
    integrate_diffrax,
    integrate_rk4,
    integrate_rk4_batched,
    single_kernel_default,
)

DEFAULT_STEP_DEG = 0.01  # the paper's step: 0.01 deg of shaft rotation
DEFAULT_SETTLE = 0.01  # s simulated and dropped before the first output sample


class SimulationError(RuntimeError):
    """The simulation produced a non-finite state."""


class Simulation(eqx.Module):
    """Output of `simulate`, sampled at `fs`; arrays have the sample axis first.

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
    if not isinstance(value, jax.core.Tracer):
        arr = np.asarray(value, dtype=float)
        bad = ~(np.isfinite(arr) & (arr > 0))
        if np.any(bad):
            v = float(arr.ravel()[np.flatnonzero(bad)[0]])
            raise ValueError(f"{name} must be a positive finite number, got {v!r}")
    return _concrete(value)


def solver_step(rpm: float, fs: float, step_deg: float, oversample: int) -> tuple[int, float]:
    """Sub-steps per internal sample and the step (s) for a requested step in degrees.

    The step is shrunk, never grown, so a whole number of steps fits one internal sample.
    """
    requested = step_deg / 360.0 / (rpm / 60.0)
    internal = 1.0 / (oversample * fs)
    n_sub = max(1, math.ceil(internal / requested - 1e-9))
    return n_sub, internal / n_sub


def simulate(
    defect: AbstractDefect | None = None,
    *,
    rpm: ArrayLike,
    duration: float,
    fs: float = 12_000.0,
    step_deg: float = DEFAULT_STEP_DEG,
    bearing_name: BearingGeometry | str = "6205",
    params: ModelParameters | None = None,
    settle: float = DEFAULT_SETTLE,
    oversample: int = DEFAULT_OVERSAMPLE,
    step_rpm: float | None = None,
    solver: diffrax.AbstractSolver | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-14,
    dtype=None,
    throw: bool = True,
    checkpoint: bool = True,
    progress: Callable[[float], None] | None = None,
    single_kernel: bool | None = None,
) -> Simulation:
    """Simulate the bearing's vibration.

    Args:
        defect: `OuterRaceDefect`, `InnerRaceDefect`, `BallDefect` or `NoDefect` (None).
        rpm: shaft speed (rev/min); may be traced (jit, vmap, grad) if `step_rpm` is given.
        duration: length of the output (s), after `settle` s that are simulated and dropped.
        fs: output sample rate (Hz).
        step_deg: solver step in degrees of shaft rotation (0.01, the paper's).
        bearing_name: geometry preset ("6205", "paper", "6203") or a `BearingGeometry`.
        params: model parameters (defaults: `ModelParameters()`).
        oversample: internal grid rate over fs for anti-aliasing (see `antialias`).
        step_rpm: the speed that sets the (static) number of solver steps; defaults to rpm,
            needed when rpm is traced. Use the fastest speed of a sweep.
        solver: None for the fixed-step RK4 scan; a diffrax solver (e.g. `diffrax.Dopri8()`)
            for an adaptive reference run at `rtol`/`atol`.
        dtype: jnp.float64 (default when x64 is on) or jnp.float32.
        throw: raise `SimulationError` if the result is not finite; else check `finite`.
        checkpoint: checkpoint the inner loop (bounded reverse-mode memory).
        progress: called with the fraction done (0..1), from inside the compiled loop.
        single_kernel: compile each internal sample's RK4 steps into one CPU kernel (see
            `integrate_rk4`); None reads `BEARING_JAX_SINGLE_KERNEL` (default on).
    """
    model, dt, n_sub, n_internal, n_out, first = _prepare(
        defect,
        rpm,
        duration,
        fs,
        step_deg,
        bearing_name,
        params,
        settle,
        oversample,
        step_rpm,
        dtype,
    )
    report, every, single_kernel = _loop_settings(progress, n_internal, single_kernel)
    with _progress_sink(progress):
        return _simulate(
            model,
            dt,
            n_sub,
            n_internal,
            n_out,
            first,
            oversample,
            float(fs),
            solver,
            rtol,
            atol,
            throw,
            checkpoint,
            report,
            every,
            single_kernel,
        )


def simulate_batch(
    defect: AbstractDefect | None = None,
    *,
    rpm: ArrayLike,
    duration: float,
    fs: float = 12_000.0,
    step_deg: float = DEFAULT_STEP_DEG,
    bearing_name: BearingGeometry | str = "6205",
    params: ModelParameters | None = None,
    settle: float = DEFAULT_SETTLE,
    oversample: int = DEFAULT_OVERSAMPLE,
    step_rpm: float | None = None,
    dtype=None,
    throw: bool = True,
    checkpoint: bool = True,
    progress: Callable[[float], None] | None = None,
    single_kernel: bool | None = None,
) -> Simulation:
    """`simulate` for B configurations at once, on the batch-minor RK4 loop.

    The defect's array fields (e.g. width and depth, m) and `rpm` (rev/min) are each either
    one value for all configurations or a 1-D array of B values, one per configuration;
    everything else (parameters, bearing, step) is shared. The solver step (s) and its
    count are shared too: they come from `step_rpm` (default: the fastest of `rpm`, which
    must then be concrete), as in a sweep. Returns a `Simulation` whose arrays carry the
    batch first, as `jax.vmap` of `simulate` (fixed-step RK4) would, and equal to it to
    rounding (impacts amplify last-bit differences to ~1e-11 relative in 0.01 s); `throw`
    raises if any configuration is not finite.

    Faster than that vmap (see `solver.integrate_rk4_batched`: the configurations, not the
    balls, fill the vector lanes); differentiable like `simulate` (`jax.jacfwd`,
    `jax.grad` with respect to widths, depths or speeds).
    """
    if step_rpm is None:
        if isinstance(rpm, jax.core.Tracer):
            raise ValueError("rpm is traced: pass step_rpm (a Python float) to fix the step count")
        step_rpm = float(np.max(np.asarray(rpm)))
    model, dt, n_sub, n_internal, n_out, first = _prepare(
        defect,
        rpm,
        duration,
        fs,
        step_deg,
        bearing_name,
        params,
        settle,
        oversample,
        step_rpm,
        dtype,
    )
    leaves = jax.tree.leaves((model.defect, model.shaft_rate))
    shapes = {jnp.shape(x) for x in leaves} - {()}
    if len(shapes) != 1 or len(next(iter(shapes))) != 1:
        raise ValueError(
            "simulate_batch: the defect's fields and rpm must be scalars or 1-D arrays of one "
            f"length B (at least one of them), got shapes {sorted(shapes)}"
        )
    report, every, single_kernel = _loop_settings(progress, n_internal, single_kernel)
    with _progress_sink(progress):
        return _simulate_batch(
            model,
            dt,
            n_sub,
            n_internal,
            n_out,
            first,
            oversample,
            float(fs),
            throw,
            checkpoint,
            report,
            every,
            single_kernel,
        )


def _prepare(
    defect,
    rpm,
    duration,
    fs,
    step_deg,
    bearing_name,
    params,
    settle,
    oversample,
    step_rpm,
    dtype,
):
    """Checked arguments of `simulate`: the model (float leaves as `dtype` arrays), the step
    dt (s), sub-steps per internal sample, internal and output sample counts, and the
    internal index of the first output sample."""
    geometry = bearing(bearing_name)
    defect = NoDefect() if defect is None else defect
    rpm_value = _check_positive("rpm", rpm)
    fs = _check_positive("fs", fs)
    duration = _check_positive("duration", duration)
    step_deg = _check_positive("step_deg", step_deg)
    if fs is None or duration is None or step_deg is None:
        raise ValueError("fs, duration and step_deg must be concrete Python numbers (static)")
    if settle < 0:
        raise ValueError(f"settle must be non-negative, got {settle!r}")
    step_rpm = rpm_value if step_rpm is None else _check_positive("step_rpm", step_rpm)
    if step_rpm is None:
        raise ValueError("rpm is traced: pass step_rpm (a Python float) to fix the step count")
    _check_defect_fits(defect, geometry)

    n_sub, dt = solver_step(step_rpm, fs, step_deg, oversample)
    requested_dt = step_deg / 360.0 / (step_rpm / 60.0)
    if 1.0 / fs < requested_dt:
        raise ValueError(
            f"fs = {fs:g} Hz is above the solver rate ({1.0 / requested_dt:.4g} Hz at "
            f"step_deg = {step_deg:g} and {step_rpm:g} rpm): lower fs or step_deg"
        )
    n_out = max(1, round(duration * fs))
    guard = HALF_LENGTH * oversample
    first = max(guard + 1, math.ceil(settle * fs * oversample))
    n_internal = first + oversample * (n_out - 1) + guard + 1

    model = BearingModel.build(defect, rpm, geometry, params)
    # Every physical float becomes an array, so it is traced: no recompilation when a width,
    # depth or speed changes.
    dtype = jnp.result_type(float) if dtype is None else dtype
    model = jax.tree.map(lambda x: jnp.asarray(x, dtype) if _is_float(x) else x, model)
    return model, jnp.asarray(dt, dtype), n_sub, n_internal, n_out, first


def _loop_settings(progress, n_internal: int, single_kernel: bool | None):
    """The compiled loop's progress callback (or None), its reporting interval (internal
    samples: about 100 reports a run) and the resolved single-kernel flag."""
    every = max(1, n_internal // 100) if progress is not None else 1
    single_kernel = single_kernel_default() if single_kernel is None else bool(single_kernel)
    return (_report_progress if progress is not None else None), every, single_kernel


@contextlib.contextmanager
def _progress_sink(progress):
    _PROGRESS.sink = progress
    try:
        yield
    finally:
        if progress is not None:
            jax.effects_barrier()  # deliver every report before the sink goes
            progress(1.0)
        _PROGRESS.sink = None


class _ProgressSink:
    sink: Callable[[float], None] | None = None


# The compiled loop calls one fixed function (so no recompilation per caller), which hands
# the report to whatever callback the current `simulate` call was given. Not thread-local:
# XLA may run the callback on a thread of its own.
_PROGRESS = _ProgressSink()


def _report_progress(k, n) -> None:
    sink = _PROGRESS.sink
    if sink is not None:
        sink(float(k) / float(n))


def _check_defect_fits(defect: AbstractDefect, geometry: BearingGeometry) -> None:
    if isinstance(defect, NoDefect):
        return
    if isinstance(defect.width, jax.core.Tracer):
        return
    width = float(np.max(np.asarray(defect.width)))  # the widest of a batch
    span = width / float(defect.race_radius(geometry))
    if span >= geometry.ball_spacing:
        spacing_mm = geometry.ball_spacing * float(defect.race_radius(geometry)) * 1e3
        raise ValueError(
            f"defect width {width * 1e3:.3g} mm is wider than the ball spacing on its race "
            f"({spacing_mm:.3g} mm for the {geometry.name}): two balls would sit in it at once"
        )


@eqx.filter_jit
def _simulate(
    model,
    dt,
    n_sub,
    n_internal,
    n_out,
    first,
    oversample,
    fs,
    solver,
    rtol,
    atol,
    throw,
    checkpoint,
    progress,
    progress_every,
    single_kernel,
):
    internal_dt = dt * n_sub
    # t = 0 is the first output sample; the run starts `first` internal samples earlier, with
    # the angles set back to match, so outputs line up whatever fs and settle are.
    t0 = -first * internal_dt
    y0 = model.initial_state(model.cage_rate * t0)
    n = model.n_dof
    y0 = y0.at[2 * n + 1].set(model.shaft_rate * t0).at[2 * n + 2].set(model.spin_rate * t0)
    if solver is None:
        ys = integrate_rk4(
            model,
            y0,
            dt,
            n_internal,
            n_sub,
            t0=t0,
            checkpoint=checkpoint,
            progress=progress,
            progress_every=progress_every,
            single_kernel=single_kernel,
        )
    else:
        ys = integrate_diffrax(
            model, y0, internal_dt, n_internal, solver, t0=t0, rtol=rtol, atol=atol
        )
    sim = _outputs(y0, ys, internal_dt, n, n_out, first, oversample)
    return _finish(sim, throw, fs, model.shaft_rate, dt, n_sub)


@eqx.filter_jit
def _simulate_batch(
    model,
    dt,
    n_sub,
    n_internal,
    n_out,
    first,
    oversample,
    fs,
    throw,
    checkpoint,
    progress,
    progress_every,
    single_kernel,
):
    internal_dt = dt * n_sub
    t0 = -first * internal_dt
    # The initial states, one per configuration, by vmap over the batched leaves (the defect's
    # and the speed's; a parameter array such as Slip's phases is shared even if it happens to
    # have B entries): the same code and bits as `_simulate`'s.
    n = model.n_dof

    def start(defect, shaft_rate):
        m = eqx.tree_at(lambda m: (m.defect, m.shaft_rate), model, (defect, shaft_rate))
        y0 = m.initial_state(m.cage_rate * t0)
        return y0.at[2 * n + 1].set(m.shaft_rate * t0).at[2 * n + 2].set(m.spin_rate * t0)

    def axis(x):
        return 0 if jnp.ndim(x) == 1 else None

    y0 = jax.vmap(start, in_axes=(jax.tree.map(axis, model.defect), axis(model.shaft_rate)))(
        model.defect, model.shaft_rate
    )  # (B, state)
    ys = integrate_rk4_batched(
        model,
        y0.T,
        dt,
        n_internal,
        n_sub,
        t0=t0,
        checkpoint=checkpoint,
        progress=progress,
        progress_every=progress_every,
        single_kernel=single_kernel,
    )  # (n_internal, state, B)
    # Post-processing per configuration, as under vmap (FFT convolutions along time).
    sim = jax.vmap(
        lambda y0, ys: _outputs(y0, ys, internal_dt, n, n_out, first, oversample),
        in_axes=(0, 2),
    )(y0, ys)
    batch = y0.shape[0]
    shaft_rate = jnp.broadcast_to(model.shaft_rate, (batch,))
    return _finish(sim, throw, fs, shaft_rate, jnp.broadcast_to(dt, (batch,)), n_sub)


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


def _finish(sim: dict, throw, fs, shaft_rate, dt, n_sub) -> Simulation:
    if throw:
        sim["signal"] = eqx.error_if(
            sim["signal"],
            ~sim["finite"],
            "the simulated state is not finite: the solver step is too large for the contact "
            "stiffness (try a smaller step_deg), or the load, depth or parameters are unphysical",
        )
    return Simulation(
        **sim, fs=fs, rpm=shaft_rate * (60.0 / (2.0 * jnp.pi)), dt=dt, n_substeps=n_sub
    )
