"""`bearing-jax simulate`: simulate a bearing's vibration and save it to .npz.

Simulates one bearing (and optionally saves its figure: waveform and envelope spectrum). The
file is the record of `bearing_jax.records`: plain numpy arrays and scalars.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import time
import warnings
from functools import partial

import numpy as np

from ..defects import FAULTS, NoDefect, defect_type
from ..geometry import DEFAULT_BEARING, BearingGeometry, bearing
from ..records import SensorNoise, make_defect, save_record, simulate_record
from ..simulate import (
    DEFAULT_MAX_STEPS,
    DEFAULT_STEP_DEG,
    MAX_MEASURED_STEP_DEG,
    MIN_OUTPUT_SAMPLES,
    solver_steps,
)
from ._common import (
    NPZ_SUFFIXES,
    ProgressBar,
    UsageError,
    add_subcommand,
    check_at_most,
    check_finite,
    check_nonnegative,
    check_output_file,
    check_positive,
    check_rpm,
    check_seed,
    note,
    print_json,
    write_atomically,
)
from ._geometry import add_geometry_arguments, geometry_from_args

DEFAULT_WIDTH_MM = 0.356  # CWRU's 0.014" pit
DEFAULT_DEPTH_UM = 3.0  # a little under the 4 um a 7.94 mm ball can sink into 0.356 mm
# Solver steps per configuration a command runs without --force: about 40 s at the measured
# 0.4 us a step on one CPU core. A slip of a unit (--rpm 1e7, --step-deg 1e-6) asks for hours.
MAX_STEPS = 10**8
SECONDS_PER_STEP = 0.4e-6  # one CPU core (benchmarks/README.md), for the refusal's estimate
# Sensor noise beyond these is a slip: float64 resolves about 320 dB, and 1e6 m/s^2 (100 000 g)
# is above any accelerometer's range.
MAX_NOISE_SNR_DB = 300.0
MAX_NOISE_RMS = 1e6
EPILOG = (
    "The .npz loads with numpy.load(path, allow_pickle=False). Outputs are new files (an "
    f"existing one only with --overwrite); a run above {MAX_STEPS:.0e} solver steps needs --force."
)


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
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the sensor noise (default 0; 0 to 2**63-1)"
    )
    p.add_argument("--out", required=True, metavar="FILE.npz", help="output file (.npz)")
    p.add_argument(
        "--plot",
        metavar="FILE.png",
        help="also save the figure (waveform, envelope; .png/.pdf/.svg)",
    )
    add_overwrite_option(p)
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
        "--step-deg",
        type=float,
        default=DEFAULT_STEP_DEG,
        metavar="DEG",
        help=f"solver step, degrees of shaft rotation (default {DEFAULT_STEP_DEG:g}, the paper's)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help=f"run even above MAX_STEPS = {MAX_STEPS:.0e} solver steps per configuration (about "
        f"{_cpu_time(MAX_STEPS)} on one CPU core)",
    )

    add_geometry_arguments(p, default_help=f"default {DEFAULT_BEARING}, CWRU's drive end")


def run_geometry(args: argparse.Namespace) -> BearingGeometry:
    """The bearing of the run options (`_geometry.geometry_from_args`; default the 6205),
    resolved once and kept as `args.geometry`."""
    if getattr(args, "geometry", None) is None:
        args.geometry = geometry_from_args(args, DEFAULT_BEARING)
    return args.geometry


def add_overwrite_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--overwrite", action="store_true", help="replace output files that exist already"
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


def check_run_options(
    args: argparse.Namespace, rpm: float, *, rpm_option: str = "--rpm", configs: int = 1
) -> None:
    """The checks of `add_run_options`' values at shaft speed `rpm` (the fastest of a sweep,
    given as `rpm_option`), before anything runs: UsageError naming the option, for a
    signal shorter than the simulator's filter, a sample rate above the solver's, or a run
    above `MAX_STEPS` solver steps (without --force) or the simulator's own limit; a warning
    for a step coarser than the measured ones."""
    duration = check_positive("--duration", args.duration)
    fs = check_positive("--fs", args.fs)
    step_deg = check_positive("--step-deg", args.step_deg)
    samples = duration * fs
    if math.isfinite(samples) and round(samples) < MIN_OUTPUT_SAMPLES:
        raise UsageError(
            f"--duration {duration:g} s at --fs {fs:g} Hz gives {round(samples)} samples: at "
            f"least {MIN_OUTPUT_SAMPLES} are needed (--duration >= {MIN_OUTPUT_SAMPLES / fs:.3g} s)"
        )
    requested_dt = step_deg / (6.0 * rpm)  # s: a step of step_deg at this speed (6 rpm deg/s)
    if not 1.0 / fs >= requested_dt:
        raise UsageError(
            f"--fs {fs:g} Hz is above the solver rate ({1.0 / requested_dt:.4g} Hz: --step-deg "
            f"{step_deg:g} at {rpm_option} {rpm:g}): lower --fs or --step-deg, or check "
            f"{rpm_option}"
        )
    steps = solver_steps(rpm, duration, fs, step_deg)
    what = f"{steps:.3g} solver steps per configuration"
    if steps > DEFAULT_MAX_STEPS:
        raise UsageError(
            f"this run takes {what}, above the simulator's limit of {DEFAULT_MAX_STEPS:.0e}: "
            f"check --duration, {rpm_option} and --step-deg"
        )
    if steps > MAX_STEPS and not args.force:
        raise UsageError(
            f"this run takes {what} (about {_cpu_time(steps * configs)} on one CPU core), above "
            f"MAX_STEPS = {MAX_STEPS:.0e}: check --duration, {rpm_option} and --step-deg, or "
            "pass --force to run it"
        )
    if step_deg > MAX_MEASURED_STEP_DEG:
        note(
            f"warning: --step-deg {step_deg:g} is coarser than {MAX_MEASURED_STEP_DEG} deg, the "
            "coarsest step whose accuracy is measured (docs/solver.md): the signal may be far "
            "from the converged one"
        )


def _cpu_time(steps: float) -> str:
    seconds = steps * SECONDS_PER_STEP
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.0f} min"


@contextlib.contextmanager
def step_warning_as_option():
    """Silence the simulator's coarse-step warning, which `check_run_options` gives naming
    --step-deg."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"step_deg = ", category=UserWarning)
        yield


def check_defect_fits(
    fault: str,
    geometry: BearingGeometry,
    width_mm: float,
    depth_um: float,
    *,
    width_option: str = "--width-mm",
    depth_option: str = "--depth-um",
) -> None:
    """UsageError for a defect (the widest and deepest of a sweep) that the bearing cannot
    hold: wider than the ball spacing on its race, or deeper than the ball's radius."""
    cls = defect_type(fault)
    if cls is NoDefect:
        return
    geometry = bearing(geometry)
    spacing_mm = geometry.ball_spacing * float(cls(1.0, 0.0).race_radius(geometry)) * 1e3
    if width_mm >= spacing_mm:
        raise UsageError(
            f"{width_option} {width_mm:g} is wider than the ball spacing on the defect's race "
            f"({spacing_mm:.3g} mm for the {geometry.name}): two balls would sit in it at once"
        )
    radius_um = float(geometry.ball_radius) * 1e6
    check_at_most(depth_option, depth_um, radius_um, f"um, the {geometry.name}'s ball radius")


def simulate_args(
    args: argparse.Namespace, fault: str, *, label: str | None = None
) -> tuple[dict, np.ndarray]:
    """`records.simulate_record` of the checked defect, run and noise options
    (`check_simulate_args`) under a progress bar: the record and the noise-free signal."""
    defect = make_defect(fault, args.width_mm * 1e-3, args.depth_um * 1e-6)
    noise = _noise(args)
    label = label or f"simulating {defect_type(fault).description}"
    run = dict(
        duration=args.duration, fs=args.fs, bearing=run_geometry(args), step_deg=args.step_deg
    )
    with ProgressBar(label, enabled=not args.quiet) as bar, step_warning_as_option():
        progress = None if args.quiet else bar
        return simulate_record(defect, rpm=args.rpm, **run, noise=noise, progress=progress)


def check_simulate_args(args: argparse.Namespace, fault: str) -> None:
    """Check the defect, speed, run and noise options of `simulate_args`, before anything
    runs (UsageError naming the option)."""
    check_positive("--width-mm", args.width_mm)
    check_nonnegative("--depth-um", args.depth_um)
    check_defect_fits(fault, run_geometry(args), args.width_mm, args.depth_um)
    check_rpm(args.rpm)
    check_run_options(args, args.rpm)
    _noise(args)


def _noise(args: argparse.Namespace) -> SensorNoise:
    """The sensor noise of --noise-snr-db / --noise-rms and --seed, checked."""
    snr_db = check_finite("--noise-snr-db", args.noise_snr_db)
    if snr_db is not None and abs(snr_db) > MAX_NOISE_SNR_DB:
        raise UsageError(
            f"--noise-snr-db must be from {-MAX_NOISE_SNR_DB:g} to {MAX_NOISE_SNR_DB:g} dB "
            f"(float64 resolves no more), got {snr_db:g}"
        )
    noise_rms = check_nonnegative("--noise-rms", args.noise_rms)
    check_at_most("--noise-rms", noise_rms, MAX_NOISE_RMS, "m/s^2, above any accelerometer's range")
    return SensorNoise(snr_db, noise_rms, check_seed(args.seed))


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def run(args: argparse.Namespace) -> int:
    overwrite = args.overwrite
    out = check_output_file("--out", args.out, suffixes=NPZ_SUFFIXES, overwrite=overwrite)
    plot = (
        None if args.plot is None else check_output_file("--plot", args.plot, overwrite=overwrite)
    )
    check_simulate_args(args, args.fault)
    start = time.monotonic()
    record, clean = simulate_args(args, args.fault)
    seconds = time.monotonic() - start
    write_atomically(out, partial(save_record, record=record))
    if plot is not None:
        from ..plot import plot_simulation

        signal = record["signal"]
        write_atomically(
            plot, partial(plot_simulation, signal, args.fs, args.rpm, args.geometry, args.fault)
        )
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
                "geometry": args.geometry.as_dict(),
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
