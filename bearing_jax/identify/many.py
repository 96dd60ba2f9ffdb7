"""`identify_many`: several recordings of one rig fitted together, one transfer path shared.

Each recording keeps its own defect (width, d_r, and the speed where `Bounds.rpm_tolerance`
fits it) and its own closed-form gain and noise level (`loss`); the transfer path
(`transfer_path`) is one for all, since the recordings come from one rig. Nothing else is
assumed: no size label.

The joint vector is the recordings' defects in turn, then the path's parameters. Its residuals
are the recordings' residuals one after another, and its Jacobian is block-sparse: recording i's
rows depend on its own defect's columns (forward mode through its solver run, 2-3 tangents) and
on the path's (through the filter, outside the solver: `problem._simulate_through_path`). So the
solver is never differentiated with respect to more than one recording's 2-3 parameters, however
many recordings and modes there are: forward mode stays the cheaper mode at any size of the joint
vector. The same Levenberg-Marquardt loop as `identify` runs on it (`fit._minimise`), started
from each recording's fit alone (its own copy of the path free) and the median of their paths.
A fit alone that ends above the misfit level and far above the median of the set's other fits
alone (`fit.needs_refining`, `others_medians`) is first refined from its next-best ranked starts
in other valleys (`fit.refine`, up to `IdentifyOptions.refine_starts`); a set the model
reproduces to a common misfit refines none, and a recording of another rig, refined or not,
keeps its own loss.
The joint loss weights each recording's loss by `recording_weights` (renewed after each
accepted step), so a recording fitted much worse than the median of the others, such as one of
another rig, does not bend the path the others share. Every recording is read through one window and
one feature spec (`joint_evaluators`: `IdentifyOptions.shared_window_samples`, `shared_spec`),
so all their fits run the same compiled programs whatever their speeds. The recordings' solver
runs of one evaluation are dispatched together, recording i on device i modulo the device
count, so with one host device per core (`bearing_jax.devices`) they run side by side; the
programs of the devices other than the default compile while the recordings are fitted alone
(`_JointEvaluator.warm_other_devices`).

Each recording's result carries its own loss (its residuals' sum of squares, unweighted) and
the median of the other recordings' (`set_median_loss`), so a recording of another rig, which
the shared path cannot follow, shows up with a warning of its own where its loss is far above
the rest's (`result.SET_OUTLIER_RATIO`): on a real rig every fit may end above the misfit level.
Its Laplace std is the joint fit's marginal (`uncertainty.joint_laplace_std`: the shared path's and
the other defects' uncertainty included, its rows weighted by its own misfit, so the misfit
widens its own std and no other's); with `BootstrapStd` every recording gets its noise draws at
once and each draw is read by one joint Gauss-Newton step, so the shared path's scatter enters
every recording's std; with `ProfileStd` each recording's loss is read along its own width and
d_r, the path held at the joint estimate, within its own misfit's 2-std rise.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from concurrent.futures import Future

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._precision import float64_by_default
from ..geometry import BearingGeometry
from ..geometry import bearing as resolve_bearing
from ..model import ModelParameters
from .features import FeatureSpec
from .fit import (
    _interval_scan,
    _minimise,
    _start_losses,
    _starts,
    bootstrap_landings,
    fit_settings,
    profile_losses,
    refine,
    result,
)
from .fit_model import FitModel
from .loss import LossWeights
from .options import IdentifyOptions
from .parameters import Bounds
from .problem import Evaluator, _in_thread, check_recording
from .result import Identification
from .transfer_path import TransferPath, TransferPathFit
from .uncertainty import (
    PROFILE_SIGMAS,
    ProfileStd,
    bootstrap_method,
    bootstrap_std,
    joint_laplace_std,
    largest,
    residual_variance,
)

# The joint fit's path: one mode unless `options.transfer_path` says otherwise.
DEFAULT_PATH = TransferPathFit(1)


class JointIdentification(eqx.Module):
    """Result of `identify_many`.

    Attributes:
        results: one `Identification` per recording, in order (its `loss` its own share).
        path: the shared transfer path at the optimum.
        loss: the sum of the recordings' own losses. converged, iterations, seconds: of the
            joint fit (seconds: the whole call; its loss history, in the results, is of the
            weighted joint loss, `recording_weights`).
        alone_seconds: the part of `seconds` the recordings' fits alone took (their starts
            included); joint_seconds: the joint fit's iterations.
    """

    results: list[Identification]
    path: TransferPath
    loss: float
    converged: bool
    iterations: int
    seconds: float
    alone_seconds: float = 0.0
    joint_seconds: float = 0.0


class _JointEvaluation(eqx.Module):
    jacobian: np.ndarray
    residuals: np.ndarray
    parts: tuple
    weights: np.ndarray


def recording_weights(losses) -> np.ndarray:
    """Each recording's weight in the joint loss, from its own loss at the prediction: 1 for
    a recording fitted as well as the median of the others or better, that median / its loss
    for one fitted worse (the misfit variance's reciprocal relative to the others': a
    recording of another rig, which the shared path cannot follow, then pulls on the path no
    harder than a typical recording, instead of by its misfit squared). A loss that is not
    finite, or with no other finite loss to compare, keeps weight 1."""
    losses = np.asarray(losses, dtype=float)
    others = np.asarray([np.nan if m is None else m for m in others_medians(losses)])
    compared = np.isfinite(losses) & (losses > 0) & np.isfinite(others)
    ratio = others / np.where(compared, losses, 1.0)
    return np.where(compared, np.minimum(1.0, ratio), 1.0)


def others_medians(losses) -> list[float | None]:
    """For each of `losses`, the median of the other finite ones (None where there is none):
    the level a recording of the set is compared with. Its own loss left out, one recording in
    another valley stands out of a set of two as of twelve (with it in, the median of two is
    their mean, which neither loss exceeds by twice)."""
    losses = [float(v) for v in losses]
    out = []
    for i in range(len(losses)):
        rest = [v for j, v in enumerate(losses) if j != i and math.isfinite(v)]
        out.append(float(np.median(rest)) if rest else None)
    return out


class _JointReference(eqx.Module):
    """The joint fit's reference: each recording's noise errors' reference and its weight."""

    references: tuple
    weights: np.ndarray


class _JointEvaluator(eqx.Module):
    """The recordings' evaluators behind the interface `fit._minimise` calls.

    The joint loss is the recordings' losses weighted by `recording_weights`. The weights
    travel with the noise errors' reference (`_JointReference`), so a step is judged with the
    weights it started from and both are renewed after an accepted step (iteratively
    reweighted least squares, as the errors are). A plain tuple of references weights every
    recording 1."""

    evaluators: tuple[Evaluator, ...]
    n_defect: int = eqx.field(static=True)
    n_path: int = eqx.field(static=True)

    def split(self, u) -> list[np.ndarray]:
        u = np.asarray(u)
        path = u[len(self.evaluators) * self.n_defect :]
        d = self.n_defect
        return [np.concatenate([u[i * d : (i + 1) * d], path]) for i in range(len(self.evaluators))]

    def _assemble(self, parts, weights) -> _JointEvaluation:
        """The joint Jacobian and residuals: recording i's rows scaled by sqrt(weights[i])."""
        d, n = self.n_defect, len(self.evaluators)
        blocks, rs = [], []
        for i, (ev, w) in enumerate(zip(parts, np.sqrt(weights), strict=True)):
            J = np.asarray(ev.jacobian)
            block = np.zeros((J.shape[0], n * d + self.n_path))
            block[:, i * d : (i + 1) * d] = w * J[:, :d]
            block[:, n * d :] = w * J[:, d:]
            blocks.append(block)
            rs.append(w * np.asarray(ev.residuals))
        return _JointEvaluation(np.concatenate(blocks), np.concatenate(rs), tuple(parts), weights)

    def devices(self) -> list[jax.Device]:
        """The device of each recording's solver runs: recording i on device i mod the count."""
        devices = jax.devices()
        return [devices[i % len(devices)] for i in range(len(self.evaluators))]

    def simulate(self, u) -> tuple:
        """Every recording's solver run at u, on its device (`devices`): dispatched together,
        so they run side by side, one per core."""
        parts = zip(self.evaluators, self.split(u), self.devices(), strict=True)
        return tuple(e.simulate(ui, device) for e, ui, device in parts)

    def warm_other_devices(self) -> Callable[[], None]:
        """Compile the joint fit's programs on its devices other than the default one, in a
        background thread; returns wait(), which blocks until they are compiled and re-raises
        what their compilation raised.

        JAX compiles a program once per device it runs on, and the recordings' fits alone
        run on the default device, so the joint fit's first evaluation would compile its
        programs again for every other device, one after another. Here the first recording
        placed on each other device runs one evaluation there (`Evaluator.at_prediction`
        from a solver run on it: the calls of the joint fit's iterations), while the caller
        fits the recordings alone: XLA releases the GIL while it compiles and while it runs,
        so on a host of several cores the compilation and the fits go side by side. The
        recordings share their programs (`joint_evaluators`), so one evaluation per device
        is all it takes."""
        x64 = bool(jax.config.jax_enable_x64)  # the caller's scoped precision, for the thread
        default = jax.devices()[0]
        firsts = {}
        for e, device in zip(self.evaluators, self.devices(), strict=True):
            if device != default:
                firsts.setdefault(device, e)
        warmed = Future()

        def evaluations():
            with jax.enable_x64(x64):
                for device, e in firsts.items():
                    u = e.with_path(np.zeros(self.n_defect))[0]
                    e.at_prediction(u, e.simulate(u, device))

        _in_thread(warmed, evaluations)
        return warmed.result

    def evaluate(self, u, reference, simulation=None):
        if not isinstance(reference, _JointReference):
            reference = _JointReference(tuple(reference), np.ones(len(self.evaluators)))
        references, weights = reference.references, reference.weights
        simulation = simulation or self.simulate(u)
        inputs = zip(self.evaluators, self.split(u), references, simulation, strict=True)
        out = [e.evaluate(ui, ref, sim) for e, ui, ref, sim in inputs]
        sims, evs, losses = zip(*out, strict=True)
        return tuple(sims), self._assemble(evs, weights), _weighted(losses, weights)

    def reweighted(self, u, simulation, ev):
        inputs = zip(self.evaluators, self.split(u), simulation, ev.parts, strict=True)
        out = [e.reweighted(ui, sim, part) for e, ui, sim, part in inputs]
        refs, evs, losses = zip(*out, strict=True)
        weights = recording_weights(losses)
        reference = _JointReference(tuple(refs), weights)
        return reference, self._assemble(evs, weights), _weighted(losses, weights)

    def at_prediction(self, u, simulation=None):
        recorded = tuple(e.recorded for e in self.evaluators)
        simulation, ev, _ = self.evaluate(u, recorded, simulation)
        return self.reweighted(u, simulation, ev)


def _weighted(losses, weights) -> float:
    return float(np.sum(np.asarray(weights) * np.asarray(losses)))


def shared_spec(fault: str, fs: float, rpms, geometry: BearingGeometry, n_window: int):
    """The features read from every recording of an `identify_many` call, windows of
    `n_window` samples at `fs` (Hz): `FeatureSpec.for_recording` at each speed (rev/min of
    `rpms`), its raw harmonics cut to the fewest (all below 0.45 fs at every speed) and the
    blended ones of any speed left out of all, so that one spec (static: part of the compiled
    programs' key) serves them all. At speeds that agree on the spec, it is theirs."""
    specs = [
        FeatureSpec.for_recording(fault, fs, float(rpm), geometry, window_s=n_window / fs)
        for rpm in rpms
    ]
    n_raw = min(s.n_raw_lines for s in specs)
    blended = sorted({k for s in specs for k in s.blended_raw_lines if k <= n_raw})
    return FeatureSpec(fault=fault, n_raw_lines=n_raw, blended_raw_lines=tuple(blended))


def shared_path_start(starts: list[TransferPath]) -> TransferPath:
    """The path's start from each recording's own (`Evaluator.path_start`): per mode the
    median over the recordings of its frequency, damping and gain, so that one recording of
    another rig does not move it."""

    def median(name):
        values = np.stack([np.asarray(getattr(s, name)) for s in starts])
        return jnp.asarray(np.median(values, axis=0))

    return TransferPath(
        median("frequencies_hz"), median("damping_ratios"), median("gains"), median("direct")
    )


def joint_evaluators(
    xs, fs: float, rpms, fault: str, bearing, params, bounds, weights, options
) -> tuple[Evaluator, ...]:
    """The recordings' evaluators of `identify_many` (its arguments; `options` with the path's
    structure): one window (`IdentifyOptions.shared_window_samples`) and one feature spec
    (`shared_spec`) for all, so that every recording's fit runs the same compiled programs
    whatever its speed, and the fitted path started from the median of their own starts
    (`shared_path_start`) unless the options give one."""
    geometry = resolve_bearing(bearing)
    for x, rpm in zip(xs, rpms, strict=True):
        check_recording(x, fs, float(rpm), geometry, fault)
    n_window = options.shared_window_samples(fault, rpms, fs, geometry)
    spec = shared_spec(fault, fs, rpms, geometry, min(n_window, *(x.size for x in xs)))
    settings = (fault, geometry, params, bounds, weights, options, spec)
    evaluators = [
        Evaluator.create(x, fs, float(rpm), *settings, window_samples=n_window)
        for x, rpm in zip(xs, rpms, strict=True)
    ]
    fit = options.transfer_path
    if fit is not None and fit.start is None and not fit.fixed:
        start = shared_path_start([e.path_start() for e in evaluators])
        evaluators = [
            e.with_path_start(start, x, options) for e, x in zip(evaluators, xs, strict=True)
        ]
    return tuple(evaluators)


@float64_by_default
def identify_many(
    recordings,
    fs: float,
    rpms,
    *,
    fault: str,
    bearing: BearingGeometry | str = "6205",
    model: FitModel | None = None,
    params: ModelParameters | None = None,
    bounds: Bounds | None = None,
    weights: LossWeights | None = None,
    options: IdentifyOptions | None = None,
    progress: Callable[[int | None, int, float], None] | None = None,
) -> JointIdentification:
    """Fit several recordings of one rig together: one transfer path shared, one defect each.

    Args:
        recordings: the recordings (1-D each, any units), of one sample rate `fs` (Hz).
        rpms: the shaft speed of each (rev/min), or one for all.
        fault, bearing, model, params, bounds, weights: as `identify`'s.
        options: as `identify`'s; its `transfer_path` (or the model's) is the path's structure
            (default: one mode), started from the median of the recordings' own starts unless
            it gives one.
        progress: called as progress(recording, iteration, loss) after each iteration
            (iteration 0: the start chosen): `recording` the index of the recording being
            fitted alone (each in turn, then again for each recording refined from further
            starts, `fit.refine`), then None for the joint fit (loss: the joint one).
    """
    t_start = time.perf_counter()
    xs = [np.asarray(x, dtype=np.float64) for x in recordings]
    if not xs:
        raise ValueError("identify_many needs at least one recording")
    fs = float(fs)
    rpms = np.broadcast_to(np.asarray(rpms, dtype=float), (len(xs),))
    params, bounds, weights, options = fit_settings(
        model, bearing, fault, params, bounds, weights, options
    )
    fit = options.transfer_path or DEFAULT_PATH
    options = dataclasses.replace(options, transfer_path=fit)
    evaluators = joint_evaluators(xs, fs, rpms, fault, bearing, params, bounds, weights, options)
    n_defect = bounds.n_params
    joint = _JointEvaluator(evaluators, n_defect, fit.n_params)
    # Each recording is first fitted alone (its defect from the start where its own loss is
    # lowest, the path free from the shared start); the joint fit starts from those defects
    # and from the median of their paths. Started from the starts' grid instead, one joint
    # step that most recordings need is refused whenever it raises another's loss, and the
    # widths of a dozen recordings stay near their starts (identify/same_rig.py). A fit alone
    # that ends far above the median of the set's others is refined from further starts (`refine`).
    firsts, paths, alone_fits = [], [], []
    refined = [0] * len(xs)
    warmed = None
    for k, (x, rpm, ev) in enumerate(zip(xs, rpms, evaluators, strict=True)):
        if k == 1:
            # The default device's programs are compiled (the first fit alone): the other
            # devices' compile beside the remaining fits' runs, not beside that compilation.
            warmed = joint.warm_other_devices()
        starts = _starts(options, bounds, float(rpm))
        scan = _interval_scan(x, fs, float(rpm), ev.problem.geometry, bounds, options)
        starts = np.concatenate([starts, scan]) if len(scan) else starts
        rows = ev.with_path(starts)
        losses = _start_losses(ev, rows)
        alone = rows[int(np.argmin(losses))]
        if fit.fixed or len(xs) == 1:
            if progress is not None:
                progress(k, 0, float(np.min(losses)))
            firsts.append(alone[:n_defect])
            continue
        alone_fits.append((k, rows, losses, _minimise(ev, alone, options, _for(progress, k))))
    if alone_fits:
        medians = others_medians([one[3][2][-1] for one in alone_fits])
        for (k, rows, losses, one), median in zip(alone_fits, medians, strict=True):
            one, refined[k] = refine(
                evaluators[k], rows, losses, one, options, _for(progress, k), median
            )
            firsts.append(np.asarray(one[0][:n_defect]))
            paths.append(np.asarray(one[0][n_defect:]))
    t_joint = time.perf_counter()
    path_u0 = np.median(np.stack(paths), axis=0) if paths else evaluators[0].path_u0
    u0 = np.concatenate([*firsts, path_u0])
    if warmed is not None:
        warmed()
    u, ev, history, converged = _minimise(joint, u0, options, _for(progress, None))
    t_std = time.perf_counter()
    J, r = np.asarray(ev.jacobian), np.asarray(ev.residuals)
    d = n_defect
    path = evaluators[0].problem.path(jnp.asarray(joint.split(u)[0]))
    # Each recording's residuals are its rows of the joint ones, in turn.
    ends = np.cumsum([np.size(part.residuals) for part in ev.parts])
    groups = [
        (slice(end - np.size(part.residuals), end), list(range(i * d, (i + 1) * d)))
        for i, (part, end) in enumerate(zip(ev.parts, ends, strict=True))
    ]
    laplaces = joint_laplace_std(J, r, groups, u, bounds)
    landings = None
    if bootstrap_method(options.std) is not None:
        u = np.asarray(u)

        def assemble(parts):
            whole = joint._assemble(parts, ev.weights)
            return np.asarray(whole.jacobian), np.asarray(whole.residuals), u

        lengths = [x.size for x in xs]
        landings = bootstrap_landings(evaluators, joint.split(u), lengths, options, assemble)
    # Each recording's own loss (its residuals' sum of squares, unweighted) and the median of
    # the others', against which a recording of another rig stands out
    # (`Identification.warnings`).
    own_losses = [float(np.sum(np.asarray(part.residuals) ** 2)) for part in ev.parts]
    medians = others_medians(own_losses)
    results = []
    for i, (e, part, rpm) in enumerate(zip(evaluators, ev.parts, rpms, strict=True)):
        mine = groups[i][1]
        laplace = laplaces[i]
        parts = {"laplace": laplace}
        if landings is not None:
            parts["bootstrap"] = bootstrap_std(landings[:, mine], u[mine], bounds, laplace)
        if isinstance(options.std, ProfileStd):
            # Along this recording's own parameters the others' residuals stay as they are:
            # its own loss is the joint loss's change.
            ui = joint.split(u)[i]
            threshold = PROFILE_SIGMAS**2 * residual_variance(np.asarray(part.residuals), d)
            parts["profile"] = profile_losses(e, ui, laplace, threshold, options)
        std = largest(parts)
        own = u[i * d : (i + 1) * d]
        fit_args = (e, part, own, std, bounds, float(rpm), history, converged, t_start)
        method = dict(laplace=laplace, std_method=options.std.name, std_parts=parts)
        method |= dict(refined_starts=refined[i], set_median_loss=medians[i])
        results.append(result(*fit_args, loss=own_losses[i], path=path, **method))
    return JointIdentification(
        results=results,
        path=path,
        loss=float(sum(one.loss for one in results)),
        converged=bool(converged and np.isfinite(history[-1])),
        iterations=len(history) - 1,
        seconds=time.perf_counter() - t_start,
        alone_seconds=t_joint - t_start,
        joint_seconds=t_std - t_joint,
    )


def _for(progress, recording: int | None):
    """`identify`'s progress(iteration, loss) callback feeding `identify_many`'s."""
    if progress is None:
        return None
    return lambda iteration, loss: progress(recording, iteration, loss)
