"""The fit problem: a checked recording's features and the jitted evaluation of the model's.

An evaluation is two module-level jitted functions: the simulated features and their
forward-mode Jacobian (the solver run, `simulate_features`), then the residuals and their
Jacobian from those (`evaluate`: cheap, so the noise errors' reference can be renewed without
another run). Both take the fitted vector, the recorded features and the settings as
arguments, so a second recording of the same length, rate and settings reuses the compiled
code (the speed is traced; the solver's sub-step count, which sets shapes, comes from a speed
rounded with `canonical_step_rpm`). `Evaluator` ties them to one recording.

With a transfer path (`IdentifyOptions.transfer_path`), the fitted vector is the defect's
parameters followed by the path's (`transfer_path`), the solver run gives the housing's
acceleration and its forward-mode Jacobian with respect to the defect's parameters only, and the
path filters it outside the solver: the path's columns of the Jacobian cost FFTs, not tangents
carried through the RK4 steps.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import threading
from collections.abc import Callable
from concurrent.futures import Future

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..antialias import DEFAULT_OVERSAMPLE
from ..defects import defect_type
from ..devices import shard_over_devices
from ..geometry import BearingGeometry
from ..geometry import bearing as resolve_bearing
from ..model import ModelParameters
from ..simulate import simulate, solver_step
from .features import (
    FITTED_FAULTS,
    Features,
    FeatureSpec,
    features,
    jittered,
    line_frequencies,
    recording_features,
)
from .interval import entry_exit_interval
from .loss import LossWeights, Residuals, expected_features, residuals
from .options import FIT_STEP_DEG, IdentifyOptions
from .parameters import Bounds, to_physical, to_unconstrained
from .transfer_path import (
    HOUSING_RANGE_DB,
    PathBox,
    TransferPath,
    TransferPathFit,
    apply_path,
    path_from_unconstrained,
    path_start,
    path_to_unconstrained,
)

MIN_FAULT_PERIODS = 20
# The fit's programs are compiled with XLA:CPU's elemental kernel emitters instead of its
# MLIR fusion emitters (the default), which build a pass pipeline for every fused kernel:
# the solver's Jacobian program compiled in 8.8 s of CPU instead of 13.2 s and ran as fast,
# the recording's features in 5.6 s instead of 7.7 s, the residuals' program in 1.4 s
# instead of 2.2 s, results the same to 4e-12 relative (measured on a 2-core x86 CPU,
# benchmarks/README.md). Other platforms' compilers ignore the option.
FIT_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


class _FitProgram:
    """`eqx.filter_jit(fn)`, compiled with `FIT_COMPILER_OPTIONS` where it is called at top
    level (JAX takes compile options for a whole program only: inside a caller's trace, the
    caller's program is the one compiled)."""

    def __init__(self, fn: Callable):
        self._own = eqx.filter_jit(fn, compiler_options=FIT_COMPILER_OPTIONS)
        self._nested = eqx.filter_jit(fn)
        functools.update_wrapper(self, fn)

    def __call__(self, *args, **kwargs):
        traced = any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((args, kwargs)))
        return (self._nested if traced else self._own)(*args, **kwargs)

    def lower(self, *args, **kwargs):
        """The top-level program's `lower` (`jax.jit`'s)."""
        return self._own.lower(*args, **kwargs)


def fit_jit(fn: Callable) -> Callable:
    """`eqx.filter_jit(fn)` for the fit's programs: compiled with `FIT_COMPILER_OPTIONS`."""
    return _FitProgram(fn)


# The model-free interval width's systematic error: the read-out lands within about 10 % of
# the width on the paper's flat model and on the CWRU records it resolves
# (docs/identification.md).
INTERVAL_RELATIVE_ERROR = 0.1


def check_recording(x: np.ndarray, fs: float, rpm: float, geometry, fault: str) -> None:
    """Raise ValueError for a recording `identify` cannot fit, saying why."""
    if fault not in FITTED_FAULTS:
        raise ValueError(f"fault must be one of {', '.join(FITTED_FAULTS)}, got {fault!r}")
    if not (math.isfinite(fs) and fs > 0):
        raise ValueError(f"fs must be a positive number, got {fs!r}")
    if not (math.isfinite(rpm) and rpm > 0):
        raise ValueError(f"rpm must be a positive number, got {rpm!r}")
    if x.ndim != 1:
        raise ValueError(f"the recording must be one channel (1-D), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("the recording holds NaN or infinite samples")
    if np.std(x) == 0:
        raise ValueError("the recording is constant: nothing to fit")
    f0 = float(defect_type(fault).fault_frequency(geometry, rpm))
    periods = x.size / fs * f0
    if periods < MIN_FAULT_PERIODS:
        raise ValueError(
            f"the recording covers {periods:.1f} periods of the fault frequency ({f0:.1f} Hz);"
            f" at least {MIN_FAULT_PERIODS} are needed ({MIN_FAULT_PERIODS / f0:.2f} s)"
        )


class Problem(eqx.Module):
    """Everything the simulated features depend on besides the fitted vector u.

    Static settings are Python values (hashed by `eqx.filter_jit`), the nominal speed is an
    array, so one compiled evaluation serves every recording of the same shape and settings.
    """

    fault: str = eqx.field(static=True)
    fs: float = eqx.field(static=True)
    n_samples: int = eqx.field(static=True)
    step_rpm: float = eqx.field(static=True)
    geometry: BearingGeometry
    params: ModelParameters | None
    bounds: Bounds
    weights: LossWeights
    spec: FeatureSpec
    profile: str = eqx.field(static=True)
    step_deg: float = eqx.field(static=True)
    settle: float = eqx.field(static=True)
    rpm: Array
    # The model-free width and its error (m), or nan: an extra residual when finite.
    interval_width: Array
    interval_sigma: Array
    # The transfer path: None (the simulated channel as it is), a fixed path, or the box of a
    # fitted one (its parameters follow the defect's in u).
    path_fixed: TransferPath | None = None
    path_box: PathBox | None = None
    n_settle: int = eqx.field(static=True, default=0)

    @property
    def has_path(self) -> bool:
        return self.path_fixed is not None or self.path_box is not None

    def path(self, u: Array) -> TransferPath | None:
        """The transfer path at u (None without one)."""
        if self.path_box is not None:
            return path_from_unconstrained(u[self.bounds.n_params :], self.path_box)
        return self.path_fixed

    def residuals(
        self, u: Array, simulated: Features, recorded: Features, reference: Features
    ) -> tuple[Array, Residuals]:
        """The residual vector at u with features `simulated` (the feature residuals, errors
        taken at `reference`, then the interval prior's) and the feature fit."""
        out = residuals(recorded, self.jittered(u, simulated), self.weights, reference)
        width = to_physical(u, self.bounds, self.rpm).width
        known = jnp.isfinite(self.interval_width)
        prior = jnp.where(
            known, (width - jnp.where(known, self.interval_width, 0.0)) / self.interval_sigma, 0.0
        )
        return jnp.concatenate([out.residuals, prior[None]]), out

    def jittered(self, u: Array, simulated: Features) -> Features:
        """The simulated features with the impacts' timing jitter at u, where it is fitted
        (`Bounds.jitter`, `features.jittered`)."""
        if self.bounds.jitter is None:
            return simulated
        p = to_physical(u, self.bounds, self.rpm)
        raw_hz, envelope_hz = line_frequencies(self.spec, self.geometry, p.rpm)
        return jittered(simulated, p.jitter, raw_hz, envelope_hz)

    def simulated_features(self, u: Array) -> Features:
        if self.has_path:
            return self.sensor_features(u, self.housing_signal(u))
        # u maps into the search box, so the traced width, depth and speed are in range.
        rpm = to_physical(u, self.bounds, self.rpm).rpm
        return features(self.housing_signal(u), self.fs, rpm, self.geometry, self.spec)

    def housing_signal(self, u: Array, n_samples: int | None = None) -> Array:
        """The simulated housing acceleration at u, `n_samples` long (default: the window's):
        with a path from rest, settling time included (the path filters it from rest,
        `sensor_features`); without one after the settling time."""
        p = to_physical(u, self.bounds, self.rpm)
        defect = defect_type(self.fault)(width=p.width, depth=p.depth, profile=self.profile)
        n = self.n_settle + (self.n_samples if n_samples is None else n_samples)
        settle = 0.0 if self.has_path else self.settle
        timing = dict(duration=n / self.fs, fs=self.fs, settle=settle)
        solver = dict(step_deg=self.step_deg, step_rpm=self.step_rpm, throw=False, checks=False)
        model = dict(bearing=self.geometry, params=self.params)
        return simulate(defect, rpm=p.rpm, **model, **timing, **solver).signal[:n]

    def sensor_features(self, u: Array, housing: Array) -> Features:
        """The features of `housing` (`housing_signal`) as the sensor reads it through the
        path at u, the settling time dropped."""
        p = to_physical(u, self.bounds, self.rpm)
        x = apply_path(housing, self.fs, self.path(u))[self.n_settle :]
        return features(x, self.fs, p.rpm, self.geometry, self.spec)


class Simulation(eqx.Module):
    """The simulated features at u and their forward-mode Jacobian (trailing axis: u)."""

    features: Features
    jacobian: Features


class Evaluation(eqx.Module):
    """The residuals at u, their Jacobian, the closed-form gain and noise, the features, and
    the envelope lines' and the raw lines' gains (`gain` unless `LossWeights` gives them
    their own)."""

    jacobian: Array
    residuals: Array
    gain: Array
    noise: Array
    simulated: Features
    envelope_gain: Array
    raw_gain: Array

    def predicted(self, recorded: Features) -> Features:
        """The recorded features as the model predicts them here (`loss.expected_features`)."""
        return expected_features(recorded, self.simulated, self.gain, self.noise, self.raw_gain)


@fit_jit
def simulate_features(u: Array, problem: Problem) -> Simulation:
    """The expensive part of an evaluation: the solver run, differentiated in forward mode."""

    if problem.has_path:
        return _simulate_through_path(u, problem)

    def twice(v):
        sim = problem.simulated_features(v)
        return sim, sim

    jac, sim = jax.jacfwd(twice, has_aux=True)(u)
    return Simulation(sim, jac)


def _simulate_through_path(u: Array, problem: Problem) -> Simulation:
    """`simulate_features` with a transfer path: the housing signal's Jacobian with respect to
    the defect's parameters through the solver, then the path and the features (their direct
    dependence on u, the path's parameters among it, plus the housing signal's)."""
    n_defect = problem.bounds.n_params

    def housing(v):
        h = problem.housing_signal(jnp.concatenate([v, u[n_defect:]]))
        return h, h

    housing_jac, h = jax.jacfwd(housing, has_aux=True)(u[:n_defect])
    sim = problem.sensor_features(u, h)
    direct = jax.jacfwd(lambda v: problem.sensor_features(v, h))(u)
    _, along = jax.linearize(lambda x: problem.sensor_features(u, x), h)
    through = jax.vmap(along, in_axes=-1, out_axes=-1)(housing_jac)
    jac = jax.tree.map(lambda d, t: d.at[..., :n_defect].add(t), direct, through)
    return Simulation(sim, jac)


@fit_jit
def evaluate(
    u: Array, simulation: Simulation, problem: Problem, recorded: Features, reference: Features
) -> Evaluation:
    """Residuals at u and their Jacobian, from a simulation at u: cheap, so the errors'
    reference can change without running the solver again."""
    sim = simulation.features
    r, out = problem.residuals(u, sim, recorded, reference)
    # dr/du = the prior's direct dependence + dr/dfeatures . dfeatures/du.
    direct = jax.jacfwd(lambda v: problem.residuals(v, sim, recorded, reference)[0])(u)
    _, along = jax.linearize(lambda f: problem.residuals(u, f, recorded, reference)[0], sim)
    through = jax.vmap(along, in_axes=-1, out_axes=-1)(simulation.jacobian)
    sim = problem.jittered(u, sim)
    return Evaluation(
        direct + through, r, out.gain, out.noise, sim, out.envelope_gain, out.raw_gain
    )


@fit_jit
def start_loss(u: Array, problem: Problem, recorded: Features) -> Array:
    """The loss at u with the errors at the recorded values: one forward solver run, no
    tangents (about 0.4 of `simulate_features`' run, measured), how the fit ranks its starts
    (`Evaluator.losses`)."""
    sim = problem.simulated_features(u)
    return jnp.sum(problem.residuals(u, sim, recorded, recorded)[0] ** 2)


@fit_jit
def start_losses(starts: Array, problem: Problem, recorded: Features) -> Array:
    """The loss at each row of `starts` (errors at the recorded values): one vmapped batch of
    forward simulations, split over the devices (every core where the host has one device per
    core: `bearing_jax.devices`), for many rows (`ProfileStd`'s profile); the fit ranks its
    starts through `start_loss`, one row per run (`Evaluator.losses`)."""

    def losses(rows, shared):
        problem, recorded = shared

        def loss(u):
            sim = problem.simulated_features(u)
            return jnp.sum(problem.residuals(u, sim, recorded, recorded)[0] ** 2)

        return jax.vmap(loss)(rows)

    return shard_over_devices(losses, starts, (problem, recorded))


_recording_features = fit_jit(recording_features)
# One compiled program, rather than one per operation of an eager call.
_predicted = fit_jit(Evaluation.predicted)


@fit_jit
def _housing_signal(u: Array, problem: Problem) -> Array:
    return problem.housing_signal(u)


def _zeros_like(shapes):
    """Arrays of zeros with the shapes and dtypes of `shapes` (`jax.eval_shape`'s output), on
    the host (numpy: no program compiled to make them)."""
    return jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), shapes)


def compile_ahead(problem: Problem, n_u: int, ranking: bool = False) -> Callable[[], None]:
    """Compile the fit's programs for `problem` in background threads, while the caller goes
    on (reading the recording's features, its interval scan); returns `wait()`, which blocks
    until they are compiled and re-raises what their compilation raised.

    XLA releases the GIL while it compiles, so the solver's Jacobian program (then the
    residuals'), with `ranking` the starts' forward program (`start_loss`, in a thread of its
    own) and the caller's own compile side by side on a host of several cores; the calls that
    follow find them in JAX's caches (the same functions, shapes and settings). `n_u` is the
    fitted vector's length.
    """
    x64 = bool(jax.config.jax_enable_x64)  # the caller's scoped precision, for the threads
    compiled, ranked = Future(), Future()

    def forward(u, f):
        with jax.enable_x64(x64):
            start_loss.lower(u, problem, f).compile()

    def programs():
        with jax.enable_x64(x64):
            u = np.zeros(n_u)
            lowered = simulate_features.lower(u, problem)
            # The output's shapes from the lowering (eqx's `Lowered`): no second trace.
            simulation = _zeros_like(lowered.postprocess(lowered.lowered.out_info))
            f = simulation.features
            if ranking:
                _in_thread(ranked, forward, u, f)
            lowered.compile()
            evaluate.lower(u, simulation, problem, f, f).compile()

    _in_thread(compiled, programs)

    def wait() -> None:
        compiled.result()
        if ranking:
            ranked.result()

    return wait


def compile_batch_ahead(
    problem: Problem, recorded: Features, n_rows: int, n_u: int
) -> Callable[[], None]:
    """Compile `start_losses` for batches of `n_rows` rows of `n_u` numbers in a background
    thread (the calls that follow find it in JAX's cache); returns `wait()`, which blocks until
    it is compiled and re-raises what its compilation raised."""
    x64 = bool(jax.config.jax_enable_x64)  # the caller's scoped precision, for the thread
    compiled = Future()

    def program():
        with jax.enable_x64(x64):
            start_losses.lower(np.zeros((n_rows, n_u)), problem, recorded).compile()

    _in_thread(compiled, program)
    return compiled.result


def _in_thread(future: Future, fn, *args) -> None:
    """Run fn(*args) in a daemon thread, its result or exception into `future`."""
    future.set_running_or_notify_cancel()

    def run():
        try:
            future.set_result(fn(*args))
        except BaseException as e:  # handed to the thread that waits
            future.set_exception(e)

    threading.Thread(target=run, daemon=True, name="bearing-jax-compile").start()


def canonical_step_rpm(rpm: float, fs: float, step_deg: float, n_sub: int | None = None) -> float:
    """A speed (rpm) giving the same solver sub-step count as `rpm` (or `n_sub` where given)
    at `step_deg`, rounded to a grid, so that nearby speeds share one compiled simulation
    (the count is what sets shapes, and the step: one internal sample over it)."""
    if n_sub is None:
        n_sub, _ = solver_step(rpm, fs, step_deg, DEFAULT_OVERSAMPLE)
    internal = 1.0 / (DEFAULT_OVERSAMPLE * fs)
    # ceil(internal * rpm * 6 / step_deg) = n_sub for any rpm in ((n_sub - 1), n_sub] * c.
    return (n_sub - 0.5) * step_deg / (6.0 * internal)


def _unresolved_interval() -> dict:
    """A `Problem`'s interval prior fields where there is none (its residual is then 0)."""
    return {"interval_width": jnp.asarray(math.nan), "interval_sigma": jnp.asarray(1.0)}


def _interval_prior(x, fs, rpm, geometry, options: IdentifyOptions, path=None) -> dict:
    """The interval prior's `Problem` fields for recording x: the width the entry-exit
    interval implies and its error, or nan where the prior is off or the interval unresolved.
    With a transfer path (the fit's start or its fixed path) the interval is read with the
    path's phase taken out (`entry_exit_interval(path_response=...)`)."""
    if not options.interval_prior:
        return _unresolved_interval()
    response = None if path is None else path.response
    iv = entry_exit_interval(x, fs, rpm, bearing=geometry, path_response=response)
    if not iv.resolved:
        return _unresolved_interval()
    sigma = math.hypot(iv.width_std_m, INTERVAL_RELATIVE_ERROR * iv.width_m)
    return {"interval_width": jnp.asarray(iv.width_m), "interval_sigma": jnp.asarray(sigma)}


def _path_settings(x, fs, fit: TransferPathFit | None, spec: FeatureSpec, settle: float) -> dict:
    """The `Problem` fields of transfer path `fit` for recording x, and its unconstrained
    start (`path_u0`)."""
    if fit is None:
        return {"path_u0": np.zeros(0)}
    start = fit.start
    if start is None:
        start = path_start(x, fs, fit.n_modes, spec.band_lo_hz, direct=fit.direct)
    out = {"n_settle": int(round(settle * fs))}
    if fit.fixed:
        return {**out, "path_fixed": start, "path_u0": np.zeros(0)}
    box = PathBox.around(start, fs)
    return {**out, "path_box": box, "path_u0": np.asarray(path_to_unconstrained(start, box))}


def _housing_path_start(x, problem: Problem, recorded: Features, fit, options, path_u0):
    """The fitted path's start against the model's own housing spectrum at the default
    start (`path_start`), read over the whole band and where the housing has power
    (`HOUSING_RANGE_DB`); of the two, the one whose loss at the default start is lower
    (`start_loss`, the program that ranks the fit's starts): the housing's spectral nulls pass
    for a peak of the path where noise fills them, and a structural mode the model lacks lies
    where the housing is weak (where both readings give the same path, it is taken without
    a loss). Returns the problem with its path box around the start, the start's
    unconstrained numbers, and the other reading's path (none where both agree), which
    `fit.other_path_start` fits from where the fit behind the first ends as a misfit."""
    w0, d0 = options.start
    u0 = to_unconstrained(w0, d0, problem.bounds, problem.rpm, problem.rpm)
    housing = np.asarray(_housing_signal(jnp.concatenate([u0, path_u0]), problem))
    housing = housing[problem.n_settle :]
    read = dict(housing=housing, direct=fit.direct)
    band_lo = problem.spec.band_lo_hz
    candidates = []
    for reach in (None, HOUSING_RANGE_DB):
        start = path_start(x, problem.fs, fit.n_modes, band_lo, housing_range_db=reach, **read)
        if any(bool(eqx.tree_equal(start, other)) for other, _, _ in candidates):
            continue  # both readings found the same path
        box = PathBox.around(start, problem.fs)
        candidate = eqx.tree_at(lambda q: q.path_box, problem, box)
        candidates.append((start, candidate, np.asarray(path_to_unconstrained(start, box))))
    if len(candidates) == 1:
        return candidates[0][1], candidates[0][2], ()
    losses = [
        float(start_loss(jnp.concatenate([u0, start_u]), candidate, recorded))
        for _, candidate, start_u in candidates
    ]
    order = np.argsort(losses, kind="stable")
    _, best, best_u = candidates[order[0]]
    return best, best_u, tuple(candidates[i][0] for i in order[1:])


class Evaluator(eqx.Module):
    """One recording's fit problem and features, and the evaluations of the model against it
    (`evaluate`, `at_prediction`, `losses`, `start_losses`)."""

    problem: Problem
    recorded: Features
    # The transfer path's start in unconstrained numbers (empty without a fitted path).
    path_u0: np.ndarray = eqx.field(default_factory=lambda: np.zeros(0))
    # `compile_ahead`'s wait(), or None where nothing compiles in the background.
    compiling: Callable[[], None] | None = eqx.field(static=True, default=None)
    # The fitted path's other start read from the recording (`_housing_path_start`), if any.
    other_path_starts: tuple[TransferPath, ...] = ()
    # `compile_batch_ahead`'s wait() for `start_losses`' batches, or None.
    batch_compiling: Callable[[], None] | None = eqx.field(static=True, default=None)

    @classmethod
    def create(
        cls,
        signal,
        fs,
        rpm,
        fault,
        bearing,
        params,
        bounds,
        weights,
        options,
        spec,
        *,
        compile_in_background: bool = False,
        window_samples: int | None = None,
    ) -> Evaluator:
        """Check the recording and read its features (the arguments are `identify`'s); with
        `compile_in_background`, the fit's programs compile meanwhile (`compile_ahead`; not
        with a fitted transfer path). The window (simulated and read, samples) is
        `window_samples` where given (`IdentifyOptions.shared_window_samples`: one for the
        recordings of `identify_many`), else `options.window_seconds` at `rpm`; at most the
        recording's length."""
        geometry = resolve_bearing(bearing)
        x = np.asarray(signal, dtype=np.float64)
        check_recording(x, fs, rpm, geometry, fault)
        if window_samples is None:
            window_samples = int(round(options.window_seconds(fault, rpm, geometry) * fs))
        n_window = min(int(window_samples), x.size)
        if spec is None:
            spec = FeatureSpec.for_recording(fault, fs, rpm, geometry, window_s=n_window / fs)
        path = _path_settings(x, fs, options.transfer_path, spec, options.settle)
        # The solver runs `options.substeps` steps per internal sample, set through the pair
        # (step_deg, step_rpm) that `simulate` takes: one pair per count, so recordings at
        # nearby speeds share the compiled code.
        fastest = rpm * (1.0 + bounds.rpm_tolerance)
        step_deg = float(FIT_STEP_DEG if options.step_deg is None else options.step_deg)
        path_u0 = path.pop("path_u0")
        problem = Problem(
            fault=fault,
            fs=fs,
            n_samples=n_window,
            step_rpm=canonical_step_rpm(fastest, fs, step_deg, options.substeps(fastest, fs)),
            geometry=geometry,
            params=params,
            bounds=bounds,
            weights=weights,
            spec=spec,
            profile=options.profile,
            step_deg=step_deg,
            settle=float(options.settle),
            rpm=jnp.asarray(rpm),
            **_unresolved_interval(),
            **path,
        )
        compiling = None
        if compile_in_background and options.transfer_path is None:
            n_u = bounds.n_params + path_u0.size
            compiling = compile_ahead(problem, n_u, ranking=options.n_starts > 1)
        samples = jnp.asarray(x)
        recorded = _recording_features(
            samples, fs, jnp.asarray(rpm), geometry, spec, n_window, options.coherent_raw_lines
        )
        fit, others = options.transfer_path, ()
        if fit is not None and fit.start is None and not fit.fixed:
            problem, path_u0, others = _housing_path_start(
                x, problem, recorded, fit, options, path_u0
            )
        evaluator = cls(problem, recorded, path_u0, compiling, others)
        return evaluator.with_interval_prior(x, options)

    def wait_compiled(self) -> None:
        """Wait for the programs of `compile_ahead`, if any."""
        if self.compiling is not None:
            self.compiling()

    def with_path_start(self, start: TransferPath, signal, options: IdentifyOptions) -> Evaluator:
        """This evaluator of recording `signal` with its fitted path started at `start` (its
        box around it) and its interval prior read again behind it (`options`' prior)."""
        box = PathBox.around(start, self.problem.fs)
        problem = eqx.tree_at(lambda q: q.path_box, self.problem, box)
        path_u0 = np.asarray(path_to_unconstrained(start, box))
        other = Evaluator(problem, self.recorded, path_u0, batch_compiling=self.batch_compiling)
        return other.with_interval_prior(signal, options)

    def with_batch_program(self, n_rows: int) -> Evaluator:
        """This evaluator with `start_losses`' program for batches of `n_rows` rows compiling
        in the background (`compile_batch_ahead`); `start_losses` waits for it. The same
        program serves every path start (the same shapes)."""
        n_u = self.problem.bounds.n_params + self.path_u0.size
        wait = compile_batch_ahead(self.problem, self.recorded, n_rows, n_u)
        return dataclasses.replace(self, batch_compiling=wait)

    def with_interval_prior(self, signal, options: IdentifyOptions) -> Evaluator:
        """This evaluator with its interval prior read from recording `signal` behind its
        transfer path's start or fixed path, if any (`_interval_prior`)."""
        q = self.problem
        x = np.asarray(signal, dtype=np.float64)
        prior = _interval_prior(x, q.fs, float(q.rpm), q.geometry, options, self.path_start())
        fields = (prior["interval_width"], prior["interval_sigma"])
        problem = eqx.tree_at(lambda p: (p.interval_width, p.interval_sigma), q, fields)
        return eqx.tree_at(lambda e: e.problem, self, problem)

    def path_start(self) -> TransferPath | None:
        """The fitted path's start, the fixed path, or None without a path."""
        return self.problem.path(
            jnp.asarray(self.with_path(np.zeros(self.problem.bounds.n_params))[0])
        )

    def with_path(self, rows: np.ndarray) -> np.ndarray:
        """Rows of defect parameters (unconstrained) with the path's start appended."""
        rows = np.atleast_2d(np.asarray(rows))
        tail = np.broadcast_to(self.path_u0, (rows.shape[0], self.path_u0.size))
        return np.concatenate([rows, tail], axis=1)

    def simulate(self, u, device: jax.Device | None = None) -> Simulation:
        """The solver run at u (`simulate_features`), on `device` (default: JAX's default).
        JAX dispatches it and returns at once, so runs placed on different devices (one per
        core, `bearing_jax.devices`) compute side by side until their results are read."""
        u = jnp.asarray(u) if device is None else jax.device_put(jnp.asarray(u), device)
        return simulate_features(u, self.problem)

    def evaluate(
        self, u, reference: Features, simulation: Simulation | None = None
    ) -> tuple[Simulation, Evaluation, float]:
        """The evaluation at u with the noise errors at `reference` (a new solver run unless
        `simulation`, at u, is given), and its loss (inf where not finite)."""
        if simulation is None:
            simulation = self.simulate(u)
        u = jnp.asarray(u)
        ev = evaluate(u, simulation, self.problem, self.recorded, reference)
        loss = float(np.sum(np.asarray(ev.residuals) ** 2))
        return simulation, ev, loss if math.isfinite(loss) else math.inf

    def reweighted(
        self, u, simulation: Simulation, ev: Evaluation
    ) -> tuple[Features, Evaluation, float]:
        """The noise errors' reference moved to the prediction of evaluation `ev` (at u), and
        the evaluation at u with it (from `simulation`, at u: no solver run)."""
        reference = _predicted(ev, self.recorded)
        _, ev, loss = self.evaluate(u, reference, simulation)
        return reference, ev, loss

    def at_prediction(
        self, u, simulation: Simulation | None = None
    ) -> tuple[Features, Evaluation, float]:
        """`reweighted` from a first evaluation at u with the errors at the recorded values,
        which only fits the gain that the prediction needs (see `loss.expected_features`);
        from `simulation` (at u) where given."""
        simulation, ev, _ = self.evaluate(u, self.recorded, simulation)
        return self.reweighted(u, simulation, ev)

    def losses(self, rows: np.ndarray) -> np.ndarray:
        """The loss at each row of `rows` with the errors at the recorded values (non-finite
        ones as inf): one forward run each (`start_loss`), all dispatched before any is read.
        On the default device: a run costs tens of milliseconds, a compilation of the program
        for each further device seconds."""
        runs = [start_loss(jnp.asarray(row), self.problem, self.recorded) for row in rows]
        losses = np.asarray([float(run) for run in runs])
        return np.where(np.isfinite(losses), losses, np.inf)

    def start_losses(self, starts: np.ndarray) -> np.ndarray:
        """The loss at each row of `starts`, non-finite ones as inf (in one vmapped batch split
        over the devices: `start_losses`)."""
        if self.batch_compiling is not None:
            self.batch_compiling()
        losses = np.asarray(start_losses(jnp.asarray(starts), self.problem, self.recorded))
        return np.where(np.isfinite(losses), losses, np.inf)
