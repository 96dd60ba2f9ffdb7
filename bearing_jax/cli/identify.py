"""`bearing-jax identify`: estimate a race defect's width and extra clearance from a recording.

Reads every format `bearing_jax.data.load_recording` reads, checks that neither the CWRU
catalog (for a `.mat` record) nor the diagnosis contradicts the fault asked for, fits with
`bearing_jax.identify.identify` in the model `--model` names (`bearing_jax.identify.FitModel`;
a progress line per iteration on stderr), and prints a summary or, with `--json`, exactly
`{width_mm, depth_um, width_std_mm, depth_std_um, std_method, rpm, loss, converged, iterations,
seconds}` (the std from `--std`: laplace or bootstrap; and `transfer_path`, the fitted path's
modes, where the model fits one). With `--same-rig`, every FILE is fitted together
(`bearing_jax.identify.identify_many`: one transfer path shared, one defect each), and the JSON
lists one such object per recording. Also reports on stderr the
model-free entry-exit interval (`identify.interval`) as a check.
Exit codes: 0 converged, 1 the fit did not converge (the JSON still says so), 2 bad input.
"""

from __future__ import annotations

import argparse
import dataclasses
from functools import partial

from ..defects import NoDefect, defect_type
from ..identify.features import FITTED_FAULTS
from ..identify.fit_model import FIT_MODELS, FitModel, choose_fit_model
from ..identify.uncertainty import STD_METHODS
from . import _common as common

HELP = "estimate a race defect's width and d_r from a recording"
DESCRIPTION = (
    "Fit the simulator's defect width and extra clearance d_r to a recording's envelope and"
    " spectrum features, by Levenberg-Marquardt through the solver."
)
MODEL_HELP = (
    "simulator: the paper's flat defect, as `bearing-jax simulate` makes recordings; rig: for a"
    " real test rig, the ball's effective drop, a one-mode transfer path fitted from the"
    " recording's own spectrum and the model-free entry-exit interval as one residual; cwru: the"
    " same with the CWRU drive end's 3.5 kHz resonance in place of the fitted path; default"
    " auto: cwru for a CWRU catalog record, simulator otherwise"
)
# The diagnosis contradicts the fault asked for from this confidence on.
CONTRADICTING_CONFIDENCE = 0.5
# Each start is one more simulation of the recording per evaluation, each iteration one more
# Jacobian: beyond these a run is a slip of a digit, not a fit.
MAX_STARTS = 100
MAX_ITERATIONS = 1000
# Sample rates above this are not a vibration recording's.
MAX_FS = 1e7


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("identify", help=HELP, description=DESCRIPTION)
    common.add_recording_arguments(p)
    p.add_argument(
        "more_files",
        nargs="*",
        metavar="FILE",
        help="more recordings of the same rig, fitted together with --same-rig",
    )
    p.add_argument("--fault", choices=FITTED_FAULTS, required=True)
    p.add_argument(
        "--same-rig",
        action="store_true",
        help="fit every FILE together: one transfer path shared (the rig's), one defect each",
    )
    p.add_argument("--model", choices=("auto", *FIT_MODELS), default="auto", help=MODEL_HELP)
    p.add_argument(
        "--profile",
        choices=("flat", "ball"),
        default=None,
        help="defect profile, overriding the model's: the paper's flat d_r, or capped at the "
        "ball's reach",
    )
    p.add_argument(
        "--jitter",
        action="store_true",
        help="also fit the impacts' rms timing jitter (a slipping bearing's smeared lines) with "
        "the defect; the raw lines are then read per window",
    )
    p.add_argument(
        "--starts", type=int, default=5, help=f"initial guesses (vmapped; 1 to {MAX_STARTS})"
    )
    p.add_argument(
        "--max-iterations",
        type=int,
        default=25,
        help=f"iteration budget (1 to {MAX_ITERATIONS}, default 25)",
    )
    p.add_argument(
        "--std",
        choices=STD_METHODS,
        default="laplace",
        help="error bars: the Laplace std from the fit's curvature (default), a parametric "
        "bootstrap over noise redraws of the fitted model, never below it (about 10 %% more "
        "time on a cold fit), or the loss profile along width and d_r out to the search box's "
        "edges, inf where the recording does not determine a parameter (about 3.4x a warm fit)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="fit even if the CWRU catalog or the diagnosis disagrees",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument(
        "--plot", metavar="PNG", help="write the loss curve and feature fit (.png/.pdf/.svg)"
    )
    p.add_argument("--overwrite", action="store_true", help="replace a --plot file that exists")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)
    return p


def _fault_phrase(fault: str) -> str:
    """ "a healthy bearing", "a ball fault", "an outer-race fault", ..."""
    kind = defect_type(fault)
    if kind is NoDefect:
        return "a healthy bearing"
    article = "an" if kind.description[0] in "aeiou" else "a"
    return f"{article} {kind.description} fault"


def _check_catalog(args: argparse.Namespace, info: dict) -> None:
    """Refuse a fault the CWRU catalog contradicts; warn where the model cannot follow it."""
    fault = info.get("fault")
    if fault is not None and fault != args.fault and not args.force:
        raise common.UsageError(
            f"the CWRU catalog lists {args.file} as {_fault_phrase(fault)}, not"
            f" {_fault_phrase(args.fault)}: fitting would size the wrong defect (pass --force"
            " to fit anyway)"
        )
    location = info.get("location")
    if args.fault == "outer" and location not in (None, "6"):
        # The model's bearing carries gravity only: a defect at 3 or 12 o'clock is outside its
        # load zone, where no ball touches it (the signal is the healthy bearing's).
        common.note(
            f"warning: the CWRU catalog puts this outer-race defect at {location} o'clock,"
            " outside the load zone of the model's gravity-loaded bearing, where no ball would"
            " touch it; it is fitted as a defect at 6 o'clock, so read the width as a rough"
            " size and d_r as not comparable",
            quiet=False,
        )


def _check_arguments(args: argparse.Namespace) -> None:
    common.check_positive("--fs", args.fs)
    common.check_at_most("--fs", args.fs, MAX_FS, "Hz, above any vibration recording's rate")
    common.check_rpm(args.rpm)
    common.check_integer("--starts", args.starts, 1, MAX_STARTS)
    common.check_integer("--max-iterations", args.max_iterations, 1, MAX_ITERATIONS)


def _load(args: argparse.Namespace):
    """The checked recording, its speed and the bearing geometry to fit it with."""
    recording, rpm, geometry = common.open_recording(args, quiet=args.quiet)
    _check_catalog(args, recording.info)
    if not args.force:
        rpm = _check_diagnosis(args, recording, rpm, geometry)
    return recording, rpm, geometry


def _check_diagnosis(args, recording, rpm: float, geometry) -> float:
    """Refuse a fault the diagnosis contradicts; return the speed it refines from the lines."""
    from ..diagnose import UNCERTAIN, diagnose

    found = diagnose(recording.signal, recording.fs, rpm, bearing=geometry)
    if (
        found.fault in FITTED_FAULTS
        and found.fault != args.fault
        and found.confidence >= CONTRADICTING_CONFIDENCE
    ):
        raise common.UsageError(
            f"the diagnosis finds {_fault_phrase(found.fault)} (confidence "
            f"{found.confidence:.2f}), not {args.fault}: fitting would size the wrong "
            "defect (pass --force to fit anyway)"
        )
    if found.fault == UNCERTAIN and args.fault not in found.candidates:
        named = " or ".join(found.candidates)
        common.note(
            f"warning: the diagnosis is uncertain and points to {named}, not {args.fault}: "
            "the fit sizes the fault asked for",
            quiet=False,
        )
    return found.rpm


def _with_jitter(args, model: FitModel) -> FitModel:
    """The model, fitting the impacts' timing jitter too where --jitter asks for it."""
    return dataclasses.replace(model, jitter=True) if args.jitter else model


def _fit(args, recording, rpm: float, geometry, model: FitModel):
    from ..identify import identify

    settings = {"n_starts": args.starts, "max_iterations": args.max_iterations}
    settings["std"] = STD_METHODS[args.std]
    if args.profile is not None:
        settings["profile"] = args.profile
    with common.ProgressBar("compiling, evaluating the starts", enabled=not args.quiet) as bar:

        def report(iteration: int, loss: float) -> None:
            bar.label = f"iteration {iteration}/{args.max_iterations}, loss {loss:.4g}"
            bar(iteration / args.max_iterations)

        return identify(
            recording.signal,
            recording.fs,
            rpm,
            fault=args.fault,
            bearing=geometry,
            params=model.params,
            bounds=model.bounds(geometry, args.fault),
            weights=model.weights(),
            options=model.options(**settings),
            progress=report,
        )


def _print_result(out: dict, as_json: bool) -> None:
    if as_json:
        common.print_json(out)
        return
    print(
        f"width {out['width_mm']:.3f} +- {out['width_std_mm']:.3f} mm, "
        f"d_r {out['depth_um']:.2f} +- {out['depth_std_um']:.2f} um at {out['rpm']:.1f} rpm"
    )
    if "jitter_us" in out:
        print(f"impact timing jitter {out['jitter_us']:.1f} us rms")
    refined = out.get("refined_starts", 0)
    further = f" (the best of {refined + 1} starts fitted)" if refined else ""
    print(
        f"loss {out['loss']:.4g}, {'converged' if out['converged'] else 'NOT converged'} "
        f"after {out['iterations']} iterations{further}, {out['seconds']:.1f} s"
    )


def _note_interval(recording, rpm: float, geometry, quiet: bool) -> None:
    """The model-free entry-exit interval, as a check of the fitted width."""
    from ..identify.interval import entry_exit_interval

    iv = entry_exit_interval(recording.signal, recording.fs, rpm, bearing=geometry)
    if iv.resolved:
        common.note(
            f"model-free check: entry-exit interval {iv.interval_s * 1e3:.3f} ms, i.e. a width of"
            f" {iv.width_m * 1e3:.3f} +- {iv.width_std_m * 1e3:.3f} mm",
            quiet=quiet,
        )
    else:
        common.note(
            "model-free check: no entry-exit interval resolved (a defect narrower than"
            f" {iv.min_width_m * 1e3:.2f} mm at this sample rate, or no clear pair of events)",
            quiet=quiet,
        )


def run(args: argparse.Namespace) -> int:
    _check_arguments(args)
    if args.more_files and not args.same_rig:
        raise common.UsageError(
            "several recordings are fitted together only with --same-rig (one rig's"
            " recordings); fit recordings of different rigs one at a time"
        )
    if args.same_rig:
        return _run_same_rig(args)
    plot = None
    if args.plot is not None:
        plot = common.check_output_file("--plot", args.plot, overwrite=args.overwrite)
    recording, rpm, geometry = _load(args)
    catalog_record = "fault" in recording.info
    name, model = choose_fit_model(args.model, catalog_record=catalog_record)
    model = _with_jitter(args, model)
    why = ""
    if args.model == "auto":
        why = f"; auto: {'a' if catalog_record else 'not a'} CWRU catalog record, --model to choose"
    common.note(
        f"fitting {args.fault}-race defect to {args.file} at {rpm:.1f} rpm with the {name}"
        f" model ({model.description()}{why}) ...",
        quiet=args.quiet,
    )
    result = _fit(args, recording, rpm, geometry, model)
    if plot is not None:
        from ..plot.identify import plot_identification

        common.write_atomically(plot, partial(plot_identification, result))
    _print_result(result.as_dict() | {"geometry": geometry.as_dict()}, args.json)
    _note_interval(recording, rpm, geometry, args.quiet)
    for warning in result.warnings():
        common.note(f"warning: {warning}", quiet=False)
    return 0 if result.converged else 1


def _run_same_rig(args: argparse.Namespace) -> int:
    """Every FILE fitted together (`identify_many`): one transfer path, one defect each."""
    from ..identify import identify_many
    from ..identify.many import DEFAULT_PATH

    if args.plot is not None:
        raise common.UsageError("--plot draws one fit: leave it out with --same-rig")
    files = [args.file, *args.more_files]
    loaded = [_load(argparse.Namespace(**{**vars(args), "file": f})) for f in files]
    rates = {float(rec.fs) for rec, _, _ in loaded}
    geometries = {geometry for _, _, geometry in loaded}
    if len(rates) > 1 or len(geometries) > 1:
        raise common.UsageError(
            "--same-rig needs one sample rate and one bearing across the recordings, got"
            f" {', '.join(f'{r:g} Hz' for r in sorted(rates))}"
        )
    # What the recordings share is the rig's transfer path: "auto" is the rig model, which
    # fits one.
    name, model = choose_fit_model(
        "rig" if args.model == "auto" else args.model, catalog_record=False
    )
    model = _with_jitter(args, model)
    settings = {"n_starts": args.starts, "max_iterations": args.max_iterations}
    settings["std"] = STD_METHODS[args.std]
    settings["transfer_path"] = model.path or DEFAULT_PATH
    if args.profile is not None:
        settings["profile"] = args.profile
    common.note(
        f"fitting {len(files)} recordings of one rig together ({args.fault} race, the {name}"
        f" model, one transfer path shared) ...",
        quiet=args.quiet,
    )
    n, budget = len(files), max(args.max_iterations, 1)
    with common.ProgressBar("compiling, evaluating the starts", enabled=not args.quiet) as bar:

        def report(recording: int | None, iteration: int, loss: float) -> None:
            # Each fit alone and the joint one get an equal share of the bar.
            stage = n if recording is None else recording
            name = "joint fit" if recording is None else f"recording {recording + 1}/{n} alone"
            bar.label = f"{name}, iteration {iteration}/{args.max_iterations}, loss {loss:.4g}"
            bar((stage + min(iteration, budget) / budget) / (n + 1))

        joint = identify_many(
            [rec.signal for rec, _, _ in loaded],
            rates.pop(),
            [rpm for _, rpm, _ in loaded],
            fault=args.fault,
            bearing=loaded[0][2],
            params=model.params,
            bounds=model.bounds(loaded[0][2], args.fault),
            weights=model.weights(),
            options=model.options(**settings),
            progress=report,
        )
    outs = [{"file": f, **r.as_dict()} for f, r in zip(files, joint.results, strict=True)]
    if args.json:
        common.print_json({"recordings": outs, "loss": joint.loss, "converged": joint.converged})
    else:
        print(f"transfer path: {joint.path.describe()}")
        for out in outs:
            print(out["file"])
            _print_result(out, False)
    for f, result in zip(files, joint.results, strict=True):
        for warning in result.warnings():
            common.note(f"warning: {f}: {warning}", quiet=False)
    return 0 if joint.converged else 1
