"""`bearing-jax sweep`: a fault-severity sweep over defect width x depth x speed, resumable.

Simulates every combination of defect width, depth and shaft speed (batched, sharded over the JAX
devices) and writes into `--out DIR` the features of each (fault line amplitude and harmonics,
RMS, kurtosis, crest factor) as a sweep store (`manifest.json`, `configs.npy`, one
`chunk_XXXXX.npz` per finished chunk; see `bearing_jax.sweep`, reload with
`bearing_jax.load_sweep(DIR)`), and `line_amplitude.png`, the fault line's envelope amplitude
over width x depth, one panel per speed.
"""

from __future__ import annotations

import argparse
import math
import time
from functools import partial

from ..defects import DEFECT_FAULTS, defect_type
from ._common import (
    MAX_RPM,
    ProgressBar,
    UsageError,
    add_subcommand,
    as_options,
    check_integer,
    check_output_dir,
    note,
    print_json,
    write_atomically,
)
from .simulate import (
    add_run_options,
    check_defect_fits,
    check_run_options,
    run_geometry,
    step_warning_as_option,
)

PLOT_NAME = "line_amplitude.png"
EPILOG = "Interrupted? Run the same command again: finished chunks are kept."
MAX_CHUNK_SIZE = 2**16  # configurations per chunk; memory grows with it


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = add_subcommand(subparsers, __doc__, run, epilog=EPILOG)
    p.add_argument("--fault", choices=DEFECT_FAULTS, required=True, help="where the defect is")
    p.add_argument(
        "--widths-mm", required=True, metavar="W,W,...", help="defect widths (mm), comma-separated"
    )
    p.add_argument(
        "--depths-um",
        required=True,
        metavar="D,D,...",
        help="defect depths, the extra clearance (um), comma-separated; 0 is a healthy reference",
    )
    p.add_argument(
        "--rpms", required=True, metavar="R,R,...", help="shaft speeds (rev/min), comma-separated"
    )
    add_run_options(p, duration=0.5)
    p.add_argument("--out", required=True, metavar="DIR", help="directory of the store and plot")
    p.add_argument(
        "--chunk-size",
        type=int,
        metavar="N",
        help="configurations per compiled chunk (default 8 per device, or the store's; at most "
        f"{MAX_CHUNK_SIZE})",
    )
    p.add_argument("--signals", action="store_true", help="also store the signals (float32)")
    p.add_argument(
        "--json",
        action="store_true",
        help="print {devices, shape, line_amplitude [width][depth][rpm], seconds} as JSON",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    return p


def parse_list(
    option: str, text: str, *, allow_zero: bool = False, at_most: float = math.inf
) -> list[float]:
    """Comma-separated numbers, each finite and positive (or zero with `allow_zero`), and at
    most `at_most`."""
    items = [t.strip() for t in str(text).split(",")]
    if not any(items):
        raise UsageError(f"{option} is empty: give comma-separated numbers, e.g. 0.1,0.2")
    values = []
    for item in items:
        if not item:
            raise UsageError(f"{option}: empty entry in {text!r}")
        try:
            v = float(item)
        except ValueError:
            raise UsageError(f"{option}: {item!r} is not a number") from None
        if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
            rel = "zero or positive" if allow_zero else "positive"
            raise UsageError(f"{option} values must be {rel}, got {item}")
        if v > at_most:
            raise UsageError(f"{option} values must be at most {at_most:g}, got {item}")
        values.append(v)
    return values


class SweepProgress:
    """Feeds a `ProgressBar` and keeps its label at configurations done and their rate."""

    def __init__(self, n_configs: int, *, enabled: bool = True):
        self.n = n_configs
        self.bar = ProgressBar(self._label(0, None), enabled=enabled)
        self._first: tuple[float, float] | None = None

    @staticmethod
    def _label(done: int, n: int | None, rate: float | None = None) -> str:
        text = "sweep" if n is None else f"sweep {done}/{n} configs"
        return text + ("" if rate is None else f" {rate:.3g}/s")

    def __call__(self, fraction: float) -> None:
        now = time.monotonic()
        if self._first is None:
            self._first = (now, fraction)
        t0, f0 = self._first
        rate = (fraction - f0) * self.n / (now - t0) if now > t0 and fraction > f0 else None
        self.bar.label = self._label(round(fraction * self.n), self.n, rate)
        self.bar(fraction)

    def __enter__(self) -> SweepProgress:
        return self

    def __exit__(self, *exc) -> None:
        self.bar.__exit__(*exc)


def check_chunk_memory(args: argparse.Namespace, rpms: list[float], n_devices: int) -> None:
    """UsageError where one chunk's simulation would not fit in this machine's memory: the
    simulator's own check, run on the chunk's shapes (traced, not computed)."""
    import jax
    import jax.numpy as jnp

    from ..defects import DEFECT_TYPES
    from ..simulate import simulate
    from ..sweep._sweep import DEFAULT_PER_DEVICE

    chunk = args.chunk_size or DEFAULT_PER_DEVICE * n_devices
    batch = -(-chunk // n_devices)  # configurations per device

    def one_chunk(width, depth, rpm):
        defect = DEFECT_TYPES[args.fault](width, depth)
        run = dict(duration=args.duration, fs=args.fs, step_deg=args.step_deg)
        return simulate(
            defect,
            rpm=rpm,
            step_rpm=max(rpms),
            bearing=args.geometry,
            throw=False,
            checks=False,
            **run,
        )

    column = jax.ShapeDtypeStruct((batch,), jnp.float64)
    try:
        with step_warning_as_option():
            jax.eval_shape(one_chunk, column, column, column)
    except ValueError as exc:
        message = as_options(str(exc), args.option_names)
        raise UsageError(
            f"{message} (one chunk runs {batch} configuration(s) per device: lower --chunk-size)"
        ) from None


def run(args: argparse.Namespace) -> int:
    widths_mm = parse_list("--widths-mm", args.widths_mm)
    depths_um = parse_list("--depths-um", args.depths_um, allow_zero=True)
    rpms = parse_list("--rpms", args.rpms, at_most=MAX_RPM)
    check_defect_fits(
        args.fault,
        run_geometry(args),
        max(widths_mm),
        max(depths_um),
        width_option="--widths-mm",
        depth_option="--depths-um",
    )
    widths, depths = [w * 1e-3 for w in widths_mm], [d * 1e-6 for d in depths_um]
    n = len(widths) * len(depths) * len(rpms)
    check_run_options(args, max(rpms), rpm_option="--rpms", configs=n)
    check_integer("--chunk-size", args.chunk_size, 1, MAX_CHUNK_SIZE)
    out = check_output_dir("--out", args.out)

    import jax

    from ..plot.sweep import plot_sweep
    from ..sweep import sweep

    devices = jax.devices()
    check_chunk_memory(args, rpms, len(devices))
    note(
        f"sweep: {n} configurations ({len(widths)} widths x {len(depths)} depths x "
        f"{len(rpms)} speeds) on {len(devices)} {devices[0].platform} device(s)",
        quiet=args.quiet or args.json,
    )
    start = time.monotonic()
    with SweepProgress(n, enabled=not args.quiet) as progress, step_warning_as_option():
        result = sweep(
            args.fault,
            widths,
            depths,
            rpms,
            duration=args.duration,
            fs=args.fs,
            chunk_size=args.chunk_size,
            store=out,
            signals=args.signals,
            bearing=args.geometry,
            step_deg=args.step_deg,
            progress=progress,
            devices=devices,
        )
    seconds = time.monotonic() - start
    plot = write_atomically(out / PLOT_NAME, partial(plot_sweep, result))
    amplitude = result.gridded(result.line_amplitude[:, 0])
    if args.json:
        print_json(
            {
                "devices": len(devices),
                "shape": list(result.shape),
                "line_amplitude": amplitude.tolist(),
                "seconds": seconds,
                "geometry": args.geometry.as_dict(),
            }
        )
        return 0
    print(
        f"wrote {out}: {n} configurations in {seconds:.1f} s ({n / seconds:.3g} configs/s "
        f"on {len(devices)} device(s))"
    )
    print(f"wrote {plot}")
    bad = int((~result.finite).sum())
    if bad:
        print(f"warning: {bad} configuration(s) did not stay finite (NaN features)")
    line = defect_type(args.fault).family
    for j, rpm in enumerate(rpms):
        print(f"{line} line amplitude (m/s^2) at {rpm:g} rpm, rows width (mm), columns depth (um)")
        print("        " + "".join(f"{d * 1e6:>9.3g}" for d in depths))
        for i, w in enumerate(widths):
            print(f"{w * 1e3:>8.3g}" + "".join(f"{a:>9.3g}" for a in amplitude[i, :, j]))
    return 0
