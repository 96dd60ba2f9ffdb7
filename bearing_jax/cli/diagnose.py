"""`bearing-jax diagnose`: which bearing fault a recording shows (envelope analysis).

Reads any file `bearing_jax.data.load_recording` reads (a CWRU `.mat`, whose sample rate comes
from the record-number catalog; `.npz`; `.wav`; `.csv` / `.txt` with `--fs`), runs
`bearing_jax.diagnose.diagnose` and prints a table, or with `--json` exactly one JSON object
`{fault, confidence, rpm, fs, band_hz, lines: [{name, hz, prominence_db}]}` on stdout.
Messages go to stderr; a bad file or value exits 2 with `bearing-jax: error: ...`.
"""

from __future__ import annotations

import argparse

from ..geometry import BEARINGS
from ._common import (
    UsageError,
    catalog_bearing,
    check_output_file,
    check_positive,
    load_fault_channel,
    note,
    print_json,
    run_guarded,
)

CHANNELS = ("DE", "FE", "BA")
_FAULT_TEXT = {
    "none": "no bearing fault found",
    "outer": "outer-race fault",
    "inner": "inner-race fault",
    "ball": "ball fault",
}
_VIEW_TEXT = {"prewhitened": "pre-whitened signal", "raw": "raw signal"}


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "diagnose",
        help="diagnose a bearing fault from a recording (envelope analysis)",
        description=(
            "Diagnose a bearing fault (none, outer, inner, ball) from one vibration channel: "
            "fast-kurtogram band, squared envelope spectrum of the raw and the cepstrally "
            "pre-whitened signal, and the strength of each fault family's lines over a search "
            "of the shaft speed."
        ),
        epilog=(
            "Files: CWRU .mat (fs from the record number), .npz (signal, fs, rpm), .wav, "
            ".csv/.txt (one column; needs --fs). Exit codes: 0 diagnosed (whatever the "
            "fault), 2 bad file or option."
        ),
    )
    p.add_argument("file", metavar="FILE", help="recording: .mat, .npz, .wav, .csv or .txt")
    p.add_argument(
        "--rpm", type=float, help="shaft speed (rev/min); default: the one the file stores"
    )
    p.add_argument("--fs", type=float, help="sample rate (Hz); needed for .csv/.txt files")
    p.add_argument(
        "--bearing",
        choices=sorted(BEARINGS),
        help="geometry preset; default: the CWRU catalog's for the record, else 6205",
    )
    p.add_argument(
        "--channel",
        choices=CHANNELS,
        type=str.upper,
        help="CWRU channel: DE drive end, FE fan end, BA base (default: the faulty bearing's end)",
    )
    p.add_argument(
        "--rpm-tolerance",
        type=float,
        default=0.01,
        metavar="X",
        help="relative speed uncertainty searched (default 0.01)",
    )
    p.add_argument(
        "--method",
        choices=("auto", "prewhitened", "raw"),
        default="auto",
        help="views analysed (default auto: both)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--plot", metavar="PNG", help="also save the diagnosis figure")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; errors print on stderr and return 2 (also when called directly)."""
    return run_guarded(_run, args)


def _run(args: argparse.Namespace) -> int:
    from ..diagnose import diagnose_recording

    if args.rpm is not None:
        check_positive("--rpm", args.rpm)
    if args.fs is not None:
        check_positive("--fs", args.fs)
    plot_path = check_output_file("--plot", args.plot) if args.plot else None
    recording = load_fault_channel(args.file, args.channel, args.fs, args.rpm, quiet=False)
    if recording.rpm is None:
        raise UsageError(f"{args.file}: the file stores no shaft speed: pass --rpm (rev/min)")
    bearing, unknown = catalog_bearing(args.bearing, recording)
    if unknown is not None:
        note(f"note: the catalog's bearing {unknown!r} has no preset; using 6205 (--bearing)")
    diagnosis = diagnose_recording(
        recording,
        bearing=bearing,
        rpm_tolerance=args.rpm_tolerance,
        method=args.method,
    )
    if plot_path is not None:
        from ..plot.diagnosis import plot_diagnosis

        units = "" if recording.units == "unknown" else recording.units
        plot_diagnosis(recording.signal, recording.fs, diagnosis, plot_path, units=units)
        note(f"figure saved to {plot_path}")
    if args.json:
        print_json(diagnosis.as_dict())
    else:
        _print_table(args.file, recording, diagnosis)
    return 0


def _print_table(file: str, recording, diagnosis) -> None:
    what = f"record {recording.record}, " if recording.record is not None else ""
    channel = f"{what}channel {recording.channel}" if recording.channel else what.rstrip(", ")
    print(f"{file}" + (f" ({channel})" if channel else ""))
    print(f"  diagnosis   {_FAULT_TEXT[diagnosis.fault]}, confidence {diagnosis.confidence:.2f}")
    print(
        f"  speed       {diagnosis.rpm:.1f} rpm (given {diagnosis.rpm_given:g}), "
        f"bearing {diagnosis.bearing}, fs {diagnosis.fs:g} Hz"
    )
    lo, hi = diagnosis.band_hz
    print(f"  band        {lo:.0f}-{hi:.0f} Hz of the {_VIEW_TEXT[diagnosis.method]}")
    evidence = ", ".join(f"{f} {e:.1f}" for f, e in diagnosis.evidence_db.items())
    print(f"  evidence    {evidence} dB (threshold {diagnosis.threshold_db:g} dB)")
    print(f"  {'line':<12} {'Hz':>9} {'prominence (dB)':>16}")
    for line in diagnosis.lines:
        print(f"  {line.name:<12} {line.hz:9.2f} {line.prominence_db:16.1f}")
