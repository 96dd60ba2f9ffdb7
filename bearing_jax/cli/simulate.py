"""`bearing-jax simulate`: simulate a bearing's vibration and save it to .npz.

Simulates one bearing (and optionally saves its figure: waveform and envelope spectrum). The
file is the record of `bearing_jax.records`: plain numpy arrays and scalars.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from ..defects import FAULTS, defect_type
from ..geometry import BEARINGS
from ..records import SensorNoise, make_defect, save_record, simulate_record
from ..simulate import DEFAULT_STEP_DEG
from ._common import (
    ProgressBar,
    UsageError,
    add_subcommand,
    check_finite,
    check_nonnegative,
    check_output_file,
    check_positive,
    print_json,
)

EPILOG = "The .npz loads with numpy.load(path, allow_pickle=False)."
DEFAULT_WIDTH_MM = 0.356  # CWRU's 0.014" pit
DEFAULT_DEPTH_UM = 3.0  # a little under the 4 um a 7.94 mm ball can sink into 0.356 mm


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = add_subcommand(subparsers, __doc__, run, epilog=EPILOG)
    p.add_argument("--fault", choices=FAULTS, required=True, help="where the defect is")
    add_defect_options(p)
    p.add_argument("--rpm", type=float, required=True, help="shaft speed (rev/min)")
    add_run_options(p)
    noise = p.add_mutually_exclusive_group()
    noise.add_argument(
        "--noise-snr-db", type=float, metavar="X", help="add white sensor noise at this SNR (dB)"
    )
    noise.add_argument(
        "--noise-rms", type=float, metavar="A", help="add white sensor noise of this rms (m/s^2)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise (default 0)")
    p.add_argument("--out", required=True, metavar="FILE.npz", help="output file")
    p.add_argument("--plot", metavar="FILE.png", help="also save the figure (waveform, envelope)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    return p


def add_defect_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--width-mm",
        type=float,
        default=DEFAULT_WIDTH_MM,
        metavar="W",
        help=f"defect width along the race or ball (mm, default {DEFAULT_WIDTH_MM})",
    )
    p.add_argument(
        "--depth-um",
        type=float,
        default=DEFAULT_DEPTH_UM,
        metavar="D",
        help=f"defect depth, the extra clearance (um, default {DEFAULT_DEPTH_UM:g})",
    )


def add_run_options(p: argparse.ArgumentParser, *, duration: float = 1.0) -> None:
    p.add_argument(
        "--duration",
        type=float,
        default=duration,
        metavar="S",
        help=f"length of the signal (s, default {duration:g})",
    )
    p.add_argument(
        "--fs",
        type=float,
        default=12_000.0,
        metavar="F",
        help="sample rate (Hz, default 12000, CWRU's)",
    )
    p.add_argument(
        "--bearing",
        choices=sorted(BEARINGS),
        default="6205",
        help="geometry preset (default 6205, CWRU's drive end)",
    )
    p.add_argument(
        "--step-deg",
        type=float,
        default=DEFAULT_STEP_DEG,
        metavar="DEG",
        help=f"solver step, degrees of shaft rotation (default {DEFAULT_STEP_DEG:g}, the paper's)",
    )


def describe(record: dict) -> str:
    """One line naming the fault, bearing, speed and sampling of a record."""
    cls = defect_type(str(record["fault"]))
    what = f"{cls.description} bearing"
    if cls.fault != "none":
        what = (
            f"{cls.description} fault {record['width_m'] * 1e3:.3g} mm x "
            f"{record['depth_m'] * 1e6:.3g} um"
        )
    return what + (
        f", {record['bearing']} bearing, {record['rpm']:g} rpm, {record['duration']:g} s at "
        f"{record['fs']:g} Hz ({record['signal'].size} samples)"
    )


def check_run_options(args: argparse.Namespace) -> None:
    """The checks of `add_run_options`' values (UsageError naming the option)."""
    check_positive("--duration", args.duration)
    check_positive("--fs", args.fs)
    check_positive("--step-deg", args.step_deg)


def simulate_args(
    args: argparse.Namespace, fault: str, *, label: str | None = None
) -> tuple[dict, np.ndarray]:
    """Check the defect, run and noise options, then `records.simulate_record` under a
    progress bar: the record and the noise-free signal.

    Raises `UsageError` naming the option for a bad value, and lets the library's own
    ValueErrors (fs above the solver rate, a defect wider than the ball spacing) through.
    """
    check_positive("--width-mm", args.width_mm)
    check_nonnegative("--depth-um", args.depth_um)
    check_positive("--rpm", args.rpm)
    check_run_options(args)
    defect = make_defect(fault, args.width_mm * 1e-3, args.depth_um * 1e-6)
    noise = _noise(args)
    label = label or f"simulating {defect_type(fault).description}"
    run = dict(duration=args.duration, fs=args.fs, bearing=args.bearing, step_deg=args.step_deg)
    with ProgressBar(label, enabled=not args.quiet) as bar:
        progress = None if args.quiet else bar
        return simulate_record(defect, rpm=args.rpm, **run, noise=noise, progress=progress)


def _noise(args: argparse.Namespace) -> SensorNoise:
    """The sensor noise of --noise-snr-db / --noise-rms and --seed, checked."""
    snr_db = check_finite("--noise-snr-db", args.noise_snr_db)
    noise_rms = check_nonnegative("--noise-rms", args.noise_rms)
    if args.seed < 0:
        raise UsageError(f"--seed must be zero or positive, got {args.seed}")
    return SensorNoise(snr_db, noise_rms, args.seed)


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def run(args: argparse.Namespace) -> int:
    out = check_output_file("--out", args.out)
    plot = None if args.plot is None else check_output_file("--plot", args.plot)
    start = time.monotonic()
    record, clean = simulate_args(args, args.fault)
    seconds = time.monotonic() - start
    save_record(out, record)
    if plot is not None:
        from ..plot import plot_simulation

        plot_simulation(record["signal"], args.fs, args.rpm, args.bearing, args.fault, plot)
    clean_rms = rms(clean)
    noise = record["signal"] - clean
    noisy = args.noise_snr_db is not None or args.noise_rms is not None
    if args.json:
        print_json(
            {
                "out": str(out),
                "plot": None if plot is None else str(plot),
                "fault": args.fault,
                "samples": int(record["signal"].size),
                "fs": args.fs,
                "rms": rms(record["signal"]),
                "rms_clean": clean_rms,
                "noise_rms": rms(noise) if noisy else 0.0,
                "seconds": seconds,
            }
        )
        return 0
    print(f"wrote {out}: {describe(record)}")
    text = f"signal rms {rms(record['signal']):.4g} m/s^2"
    if noisy:
        snr = 20 * math.log10(clean_rms / rms(noise)) if rms(noise) > 0 else math.inf
        text += f" (noise rms {rms(noise):.3g} m/s^2, SNR {snr:.1f} dB)"
    print(f"{text}; simulated in {seconds:.1f} s")
    if plot is not None:
        print(f"wrote {plot}")
    return 0
