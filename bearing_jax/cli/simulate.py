"""`bearing-jax simulate`: one simulation to an .npz file (and optionally its figure).

The .npz holds plain numpy arrays and scalars only (it loads with `allow_pickle=False`):
`signal` (m/s^2, with sensor noise if asked), `accel_x`, `accel_y` (m/s^2, noise-free), `fs` (Hz),
`rpm`, `duration` (s), `fault` ("none", "outer", "inner", "ball"), `width_m`, `depth_m` (m; 0 for
"none"), `bearing`, `step_deg`, `noise_snr_db` (dB) and `noise_rms` (m/s^2) as requested (NaN when
not), `seed` (of the noise) and `version`.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from ..defects import FAULTS
from ..geometry import BEARINGS
from ..simulate import DEFAULT_STEP_DEG
from ._common import (
    ProgressBar,
    UsageError,
    check_finite,
    check_nonnegative,
    check_output_file,
    check_positive,
    print_json,
)

DEFAULT_WIDTH_MM = 0.356  # CWRU's 0.014" pit
DEFAULT_DEPTH_UM = 3.0  # a little under the 4 um a 7.94 mm ball can sink into 0.356 mm
_FAULT_TEXT = {"none": "healthy", "outer": "outer-race", "inner": "inner-race", "ball": "ball"}


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "simulate",
        help="simulate a bearing's vibration and save it to .npz",
        description="Simulate a bearing's vibration and save it (and optionally its figure).",
        epilog="The .npz loads with numpy.load(path, allow_pickle=False).",
    )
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
    p.set_defaults(func=run)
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


def make_defect(fault: str, width_m: float, depth_m: float):
    """The defect object for a fault name."""
    from .. import defects

    if fault == "none":
        return defects.NoDefect()
    cls = {
        "outer": defects.OuterRaceDefect,
        "inner": defects.InnerRaceDefect,
        "ball": defects.BallDefect,
    }[fault]
    return cls(width_m, depth_m)


def describe(record: dict) -> str:
    """One line naming the fault, bearing, speed and sampling of a record."""
    fault = record["fault"]
    size = (
        ""
        if fault == "none"
        else f" {record['width_m'] * 1e3:.3g} mm x {record['depth_m'] * 1e6:.3g} um"
    )
    return (
        f"{_FAULT_TEXT[fault]} bearing" if fault == "none" else f"{_FAULT_TEXT[fault]} fault{size}"
    ) + (
        f", {record['bearing']} bearing, {record['rpm']:g} rpm, {record['duration']:g} s at "
        f"{record['fs']:g} Hz ({record['signal'].size} samples)"
    )


def simulate_record(
    *,
    fault: str,
    width_mm: float,
    depth_um: float,
    rpm: float,
    duration: float,
    fs: float,
    bearing: str,
    step_deg: float,
    noise_snr_db: float | None = None,
    noise_rms: float | None = None,
    seed: int = 0,
    quiet: bool = False,
    label: str | None = None,
) -> tuple[dict, np.ndarray]:
    """Check the options, simulate, add noise: the .npz contents as a dict of numpy values,
    and the noise-free `signal`.

    Raises `UsageError` naming the option for a bad value, and lets the library's own
    ValueErrors (fs above the solver rate, a defect wider than the ball spacing) through.
    """
    from .. import __version__
    from ..noise import add_sensor_noise
    from ..simulate import simulate

    if fault not in FAULTS:
        raise UsageError(f"--fault must be one of {', '.join(FAULTS)}, got {fault!r}")
    check_positive("--width-mm", width_mm)
    check_nonnegative("--depth-um", depth_um)
    check_positive("--rpm", rpm)
    check_positive("--duration", duration)
    check_positive("--fs", fs)
    check_positive("--step-deg", step_deg)
    if noise_snr_db is not None and noise_rms is not None:
        raise UsageError("--noise-snr-db and --noise-rms: give at most one of them")
    if noise_snr_db is not None:
        check_finite("--noise-snr-db", noise_snr_db)
    if noise_rms is not None:
        check_nonnegative("--noise-rms", noise_rms)
    if seed < 0:
        raise UsageError(f"--seed must be zero or positive, got {seed}")

    width_m, depth_m = (0.0, 0.0) if fault == "none" else (width_mm * 1e-3, depth_um * 1e-6)
    defect = make_defect(fault, width_m, depth_m)
    label = label or f"simulating {_FAULT_TEXT[fault]}"
    bar = ProgressBar(label, enabled=not quiet)
    import jax

    with bar:
        sim = simulate(
            defect,
            rpm=rpm,
            duration=duration,
            fs=fs,
            step_deg=step_deg,
            bearing_name=bearing,
            progress=None if quiet else bar,
        )
        clean = np.asarray(sim.signal)  # blocks until the run is done
        jax.effects_barrier()  # and every progress callback has been delivered
    signal = clean
    if noise_snr_db is not None or noise_rms is not None:
        signal = np.asarray(add_sensor_noise(clean, snr_db=noise_snr_db, rms=noise_rms, seed=seed))
    nan = math.nan
    record = {
        "signal": signal,
        "accel_x": np.asarray(sim.accel_x),
        "accel_y": np.asarray(sim.accel_y),
        "fs": np.float64(fs),
        "rpm": np.float64(rpm),
        "duration": np.float64(duration),
        "fault": np.str_(fault),
        "width_m": np.float64(width_m),
        "depth_m": np.float64(depth_m),
        "bearing": np.str_(bearing),
        "step_deg": np.float64(step_deg),
        "noise_snr_db": np.float64(nan if noise_snr_db is None else noise_snr_db),
        "noise_rms": np.float64(nan if noise_rms is None else noise_rms),
        "seed": np.int64(seed),
        "version": np.str_(__version__),
    }
    return record, clean


def save_record(path: str | Path, record: dict) -> Path:
    """Write the record to exactly `path` (np.savez would append .npz to other names)."""
    path = Path(path)
    with open(path, "wb") as f:
        np.savez(f, **record)
    return path


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def run(args: argparse.Namespace) -> int:
    out = check_output_file("--out", args.out)
    plot = None if args.plot is None else check_output_file("--plot", args.plot)
    start = time.monotonic()
    record, clean = simulate_record(
        fault=args.fault,
        width_mm=args.width_mm,
        depth_um=args.depth_um,
        rpm=args.rpm,
        duration=args.duration,
        fs=args.fs,
        bearing=args.bearing,
        step_deg=args.step_deg,
        noise_snr_db=args.noise_snr_db,
        noise_rms=args.noise_rms,
        seed=args.seed,
        quiet=args.quiet,
    )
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
