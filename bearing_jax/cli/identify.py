"""`bearing-jax identify`: estimate a race defect's width and extra clearance from a recording.

Reads every format `bearing_jax.data.load_recording` reads, checks that neither the CWRU
catalog (for a `.mat` record) nor the diagnosis contradicts the fault asked for, fits with
`bearing_jax.identify.identify` (a progress line per iteration on stderr), and prints a
summary or, with `--json`, exactly
`{width_mm, depth_um, width_std_mm, depth_std_um, rpm, loss, converged, iterations, seconds}`.
Also reports on stderr the model-free entry-exit interval (`identify.interval`) as a check.
Exit codes: 0 converged, 1 the fit did not converge (the JSON still says so), 2 bad input.
"""

from __future__ import annotations

import argparse

from ..geometry import BEARINGS
from ..model import ModelParameters, Resonator
from ._common import (
    ProgressBar,
    UsageError,
    catalog_bearing,
    check_output_file,
    check_positive,
    load_fault_channel,
    note,
    print_json,
)


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "identify",
        help="estimate a race defect's width and d_r from a recording",
        description=(
            "Fit the simulator's defect width and extra clearance d_r to a recording's "
            "envelope and spectrum features, by Levenberg-Marquardt through the solver."
        ),
    )
    p.add_argument("file", metavar="FILE", help="recording: .mat, .npz, .wav, .csv or .txt")
    p.add_argument("--fault", choices=("outer", "inner"), required=True)
    p.add_argument("--rpm", type=float, help="shaft speed (rev/min); default: from the file")
    p.add_argument("--fs", type=float, help="sample rate (Hz); needed for .csv/.txt")
    p.add_argument(
        "--bearing",
        choices=sorted(BEARINGS),
        default=None,
        help="geometry preset; default: the CWRU catalog's for the record, else 6205",
    )
    p.add_argument(
        "--channel",
        default=None,
        help="CWRU channel DE, FE or BA (default: the faulty bearing's end, DE or FE)",
    )
    p.add_argument(
        "--model",
        choices=("auto", *MODELS),
        default="auto",
        help=(
            "simulator: the paper's flat defect, as `bearing-jax simulate` makes recordings; "
            "rig: for a real test rig, the ball's effective drop, a 3.5 kHz housing resonator "
            "and the model-free entry-exit interval as one residual (the variant "
            "identify/cwru_sizes.py measured best on CWRU); default auto: rig for a CWRU "
            "catalog record, simulator otherwise"
        ),
    )
    p.add_argument(
        "--profile",
        choices=("flat", "ball"),
        default=None,
        help="defect profile, overriding the model's: the paper's flat d_r, or capped at the "
        "ball's reach",
    )
    p.add_argument("--starts", type=int, default=5, help="initial guesses (vmapped)")
    p.add_argument("--max-iterations", type=int, default=25)
    p.add_argument(
        "--force",
        action="store_true",
        help="fit even if the CWRU catalog or the diagnosis disagrees",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--plot", metavar="PNG", help="write the loss curve and feature fit")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)
    return p


# The rig's resonator is `Resonator()`'s default, 3.5 kHz: where reports put the CWRU
# drive-end fault resonance (physics.md).
MODELS = {
    "simulator": "the paper's flat defect, no resonator",
    "rig": "ball profile, 3.5 kHz housing resonator, entry-exit interval prior",
}

_CATALOG_FAULT = {
    "none": "a healthy bearing",
    "ball": "a ball fault",
    "inner": "an inner-race fault",
    "outer": "an outer-race fault",
}


def _check_catalog(args: argparse.Namespace, info: dict) -> None:
    """Refuse a fault the CWRU catalog contradicts; warn where the model cannot follow it."""
    fault = info.get("fault")
    if fault is not None and fault != args.fault and not args.force:
        raise UsageError(
            f"the CWRU catalog lists {args.file} as {_CATALOG_FAULT.get(fault, fault)}, not"
            f" an {args.fault}-race fault: fitting would size the wrong defect (pass --force"
            " to fit anyway)"
        )
    location = info.get("location")
    if args.fault == "outer" and location not in (None, "6"):
        # Measured (6205, 1750 rpm, 0.178 mm, 12 kHz): a 6 o'clock defect gives an rms of
        # 0.41, one at 3 or 12 o'clock 0.017, the healthy bearing's own (no ball touches it).
        note(
            f"warning: the CWRU catalog puts this outer-race defect at {location} o'clock,"
            " outside the load zone of the model's gravity-loaded bearing, where no ball would"
            " touch it; it is fitted as a defect at 6 o'clock, so read the width as a rough"
            " size and d_r as not comparable",
            quiet=False,
        )


def run(args: argparse.Namespace) -> int:
    from ..identify import IdentifyOptions, identify

    if args.fs is not None:
        check_positive("--fs", args.fs)
    if args.rpm is not None:
        check_positive("--rpm", args.rpm)
    if args.starts < 1:
        raise UsageError(f"--starts must be at least 1, got {args.starts}")
    if args.max_iterations < 1:
        raise UsageError(f"--max-iterations must be at least 1, got {args.max_iterations}")
    plot = check_output_file("--plot", args.plot) if args.plot else None
    recording = load_fault_channel(args.file, args.channel, args.fs, args.rpm, quiet=args.quiet)
    rpm = args.rpm if args.rpm is not None else recording.rpm
    if rpm is None:
        raise UsageError(f"{args.file} stores no shaft speed: pass --rpm")
    bearing_name, unknown = catalog_bearing(args.bearing, recording)
    if unknown is not None:
        # The fault frequencies, the contact and the width's angle all follow the geometry.
        raise UsageError(
            f"the CWRU catalog's bearing for {args.file} is {unknown!r}, whose geometry has no"
            f" preset: pass --bearing ({', '.join(sorted(BEARINGS))}) to fit with one anyway"
        )
    _check_catalog(args, recording.info)

    if not args.force:
        from ..diagnose import diagnose

        found = diagnose(recording.signal, recording.fs, rpm, bearing=bearing_name)
        if (
            found.fault in ("outer", "inner")
            and found.fault != args.fault
            and (found.confidence >= 0.5)
        ):
            raise UsageError(
                f"the diagnosis finds an {found.fault}-race fault (confidence "
                f"{found.confidence:.2f}), not {args.fault}: fitting would size the wrong "
                "defect (pass --force to fit anyway)"
            )
        rpm = found.rpm  # the speed refined from the fault lines

    model, why = args.model, ""
    if model == "auto":
        model = "rig" if "fault" in recording.info else "simulator"
        why = "; auto: " + ("a" if model == "rig" else "not a") + " CWRU catalog record"
        why += ", --model to choose"
    note(
        f"fitting {args.fault}-race defect to {args.file} at {rpm:.1f} rpm with the {model}"
        f" model ({MODELS[model]}{why}) ...",
        quiet=args.quiet,
    )
    rig = model == "rig"
    params = ModelParameters(resonator=Resonator()) if rig else None
    options = IdentifyOptions(
        n_starts=args.starts,
        max_iterations=args.max_iterations,
        profile=args.profile or ("ball" if rig else "flat"),
        interval_prior=rig,
    )
    with ProgressBar("compiling, evaluating the starts", enabled=not args.quiet) as bar:

        def report(iteration: int, loss: float) -> None:
            bar.label = f"iteration {iteration}/{args.max_iterations}, loss {loss:.4g}"
            bar(iteration / args.max_iterations)

        result = identify(
            recording.signal,
            recording.fs,
            rpm,
            fault=args.fault,
            bearing_name=bearing_name,
            params=params,
            options=options,
            progress=report,
        )
    if plot is not None:
        from ..plot.identify import plot_identification

        plot_identification(result, plot)
    out = result.as_dict()
    if args.json:
        print_json(out)
    else:
        print(
            f"width {out['width_mm']:.3f} +- {out['width_std_mm']:.3f} mm, "
            f"d_r {out['depth_um']:.2f} +- {out['depth_std_um']:.2f} um at {out['rpm']:.1f} rpm"
        )
        print(
            f"loss {out['loss']:.4g}, {'converged' if out['converged'] else 'NOT converged'} "
            f"after {out['iterations']} iterations, {out['seconds']:.1f} s"
        )
    from ..identify.interval import entry_exit_interval

    iv = entry_exit_interval(recording.signal, recording.fs, rpm, bearing_name=bearing_name)
    if iv.resolved:
        note(
            f"model-free check: entry-exit interval {iv.interval_s * 1e3:.3f} ms, i.e. a width of"
            f" {iv.width_m * 1e3:.3f} +- {iv.width_std_m * 1e3:.3f} mm",
            quiet=args.quiet,
        )
    else:
        note(
            "model-free check: no entry-exit interval resolved (a defect narrower than"
            f" {iv.min_width_m * 1e3:.2f} mm at this sample rate, or no clear pair of events)",
            quiet=args.quiet,
        )
    for warning in result.warnings():
        note(f"warning: {warning}", quiet=False)
    return 0 if result.converged else 1
