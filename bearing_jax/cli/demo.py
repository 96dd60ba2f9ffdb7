"""`bearing-jax demo`: simulate and plot an outer- and an inner-race fault.

Simulates an outer-race and an inner-race fault (0.356 mm x 3 um defects in the 6205 bearing),
writes `outer_race.npz`, `outer_race.png`, `inner_race.npz` and `inner_race.png` (waveform and
envelope spectrum) into the output folder, and reports for each the strongest envelope line
found against the expected fault frequency.
"""

from __future__ import annotations

import argparse
from functools import partial

from ..geometry import bearing
from ..records import save_record
from ._common import (
    NPZ_SUFFIXES,
    add_subcommand,
    check_output_dir,
    check_output_file,
    note,
    print_json,
    write_atomically,
)
from .simulate import (
    DEFAULT_DEPTH_UM,
    DEFAULT_WIDTH_MM,
    add_overwrite_option,
    check_simulate_args,
    simulate_args,
)

CASES = (("outer", "outer_race"), ("inner", "inner_race"))
BEARING = "6205"
STEP_DEG = 0.01


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = add_subcommand(subparsers, __doc__, run)
    p.add_argument(
        "--out",
        default="bearing-jax-demo",
        metavar="DIR",
        help="output folder, created if missing (default ./bearing-jax-demo)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=1.0,
        metavar="S",
        help="length of each signal (s, default 1)",
    )
    p.add_argument("--rpm", type=float, default=1750.0, help="shaft speed (rev/min, default 1750)")
    p.add_argument("--fs", type=float, default=12_000.0, help="sample rate (Hz, default 12000)")
    add_overwrite_option(p)
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    # What `simulate_args` reads and the demo fixes (its runs are far below MAX_STEPS).
    p.set_defaults(
        width_mm=DEFAULT_WIDTH_MM,
        depth_um=DEFAULT_DEPTH_UM,
        geometry=bearing(BEARING),
        step_deg=STEP_DEG,
        noise_snr_db=None,
        noise_rms=None,
        seed=0,
        force=False,
    )
    return p


def _relation(lines: dict, rpm: float) -> str:
    """The strongest line as a multiple of the fault frequency or of fr, e.g. "1.00 x BPFO"."""
    f = lines["strongest_hz"]
    for name, base in ((lines["expected"], lines["expected_hz"]), ("fr", rpm / 60.0)):
        mult = f / base
        if round(mult) >= 1 and abs(mult - round(mult)) < 0.05:
            return f"{mult:.2f} x {name}"
    return f"{f / lines['expected_hz']:.2f} x {lines['expected']}"


def run(args: argparse.Namespace) -> int:
    from ..plot import plot_simulation
    from ..reproduction import fault_line_report

    out = check_output_dir("--out", args.out)
    for fault, _ in CASES:
        check_simulate_args(args, fault)
    if out.is_dir():  # a new folder holds none of the files
        for _, stem in CASES:
            for suffix in (".npz", ".png"):
                check_output_file(
                    "--out",
                    out / f"{stem}{suffix}",
                    suffixes=NPZ_SUFFIXES if suffix == ".npz" else (".png",),
                    overwrite=args.overwrite,
                )
    out.mkdir(parents=True, exist_ok=True)
    written, report = [], {}
    for fault, stem in CASES:
        record, _ = simulate_args(args, fault, label=f"{stem:<10}")
        npz = write_atomically(out / f"{stem}.npz", partial(save_record, record=record))
        figure = partial(plot_simulation, record["signal"], args.fs, args.rpm, BEARING, fault)
        png = write_atomically(out / f"{stem}.png", figure)
        written += [npz, png]
        lines = fault_line_report(record["signal"], args.fs, args.rpm, fault, bearing=BEARING)
        report[stem] = lines
        note(f"wrote {npz} and {png}", quiet=args.quiet or not args.json)
        if not args.json:
            print(f"wrote {npz}")
            print(f"wrote {png}")
            print(
                f"  {stem}: expected {lines['expected']} {lines['expected_hz']:.1f} Hz; "
                f"found {lines['found_hz']:.1f} Hz, {lines['found_amplitude']:.3g} m/s^2, "
                f"{lines['prominence_db']:.1f} dB above the local median"
            )
            print(
                f"  {stem}: strongest envelope line {lines['strongest_hz']:.1f} Hz "
                f"({_relation(lines, args.rpm)}), "
                f"{lines['strongest_amplitude']:.3g} m/s^2 "
                f"(resolution {lines['resolution_hz']:.3g} Hz)"
            )
    if args.json:
        print_json({"out": str(out), "files": [str(p) for p in written], "lines": report})
    return 0
