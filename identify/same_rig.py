"""Recordings of one rig fitted together (`identify_many`, `bearing-jax identify ... --same-rig`)
against the same recordings fitted one at a time.

Two parts:

- `cwru`: the CWRU drive-end records of one race at 12 kHz present in `../shared/data/cwru`
  (inner race 105-108, 0.007" at loads 0-3 hp, and 209, 0.021" at 0 hp; outer race 130-133
  and 234), speed from the diagnosis as the CLI takes it. Each race's records are fitted one at
  a time and together, both with the rig model (`FitModel.rig()`: the ball profile, a one-mode
  transfer path fitted from the recordings, the interval prior; what `--same-rig` fits), the
  widths compared with the nominal EDM diameters (0.007" = 0.178 mm, 0.021" = 0.533 mm).
- `scale`: `--recordings` N (default 12) simulated recordings of one rig: a housing resonator
  inside the ODE that the fit is not told (3.2 kHz, 5 % damping, 1 kg), inner-race defects of
  the ball profile, widths 0.15-1.2 mm and d_r 2-8 um (log-spaced, shuffled), speeds
  1720-1797 rpm, 20 dB SNR, `--duration` s each, fitted together: the wall time of the joint
  fit and each width's error.

    .venv/bin/python identify/same_rig.py --out /tmp/sr --readme
    .venv/bin/python identify/same_rig.py --part scale --recordings 12 --out /tmp/sr
    .venv/bin/python identify/same_rig.py --quick --out /tmp/sr     # smoke test

With `--every-core` JAX gets one host device per core, as the `bearing-jax` command gives it
(`bearing_jax.devices.use_every_core`): the joint fit's solver runs then go side by side.

Writes `same_rig.md` and `same_rig.json` into `--out` (with `--readme` also the section
`same_rig` of identify/README.md); progress goes to stderr. The `cwru` part is left out, with a
message, when the data folder is absent.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import jax
import numpy as np
from _study import fit_row, log, machine, machine_line, parser, table, write  # sibling module

import bearing_jax as bj
from bearing_jax.data import CWRU_CATALOG, load_recording
from bearing_jax.diagnose import diagnose
from bearing_jax.identify import FitModel, identify, identify_many

ROOT = Path(__file__).resolve().parents[1]
CWRU_DIR = ROOT / ".." / "shared" / "data" / "cwru"
INCH = 25.4e-3  # m
# One rig, one race, one sample rate (12 kHz): the 0.007" records at four loads, the 0.021" one.
CWRU_SETS = {"inner": (105, 106, 107, 108, 209), "outer": (130, 131, 132, 133, 234)}
QUICK_SETS = {"outer": (130, 234)}
# The fits' settings: the CLI's defaults (5 starts, at most 25 iterations); --quick cuts them.
N_STARTS, MAX_ITERATIONS = 5, 25
QUICK_STARTS, QUICK_ITERATIONS = 1, 3
# Within this relative error a CWRU width counts as sized (the catalog checks' target).
CWRU_TOLERANCE = 0.30
# "Below" means smaller by more than 2 %: two widths stuck at one value are a tie, not an order.
ORDER_MARGIN = 0.02
# The simulated rig: its resonator (the fit is not told), the draw of defects and speeds.
RIG_RESONATOR = bj.Resonator(frequency_hz=3200.0, damping_ratio=0.05)
SCALE_FS = 12_000.0
SCALE_WIDTH_MM = (0.15, 1.2)
SCALE_DEPTH_UM = (2.0, 8.0)
SCALE_RPM = (1720.0, 1797.0)
SCALE_SNR_DB = 20.0
# The recordings' defects have the profile the rig model fits (a ball entering a pit).
SCALE_PROFILE = FitModel.rig().profile
SCALE_SEED = 2024


def _progress(recording: int | None, iteration: int, loss: float) -> None:
    stage = "joint fit" if recording is None else f"recording {recording} alone"
    log(f"    {stage}, iteration {iteration}  loss {loss:.5g}")


def _row(name: str, fault: str, nominal: float, mode: str, fit) -> dict:
    return {"recording": name, "fault": fault, "mode": mode, **fit_row(fit, nominal)}


def cwru_part(sets: dict, n_starts: int, max_iterations: int) -> dict:
    """Each race's records fitted one at a time and together, with the rig model."""
    model = FitModel.rig()
    options = model.options(n_starts=n_starts, max_iterations=max_iterations)
    rows, joints = [], []
    for fault, records in sets.items():
        loaded = []
        for record in records:
            rec = load_recording(CWRU_DIR / f"{record}.mat", channel="DE")
            found = diagnose(rec.signal, rec.fs, rec.rpm, bearing="6205")
            loaded.append((record, rec, found.rpm))
            log(f"record {record}: {fault} race, speed {found.rpm:.1f} rpm from the diagnosis")
        t0 = time.perf_counter()
        for record, rec, rpm in loaded:
            log(f"  fitting {record} alone ...")
            fit = identify(rec.signal, rec.fs, rpm, fault=fault, options=options)
            nominal = CWRU_CATALOG[record].diameter_in * INCH
            rows.append(_row(str(record), fault, nominal, "alone", fit))
        alone_s = time.perf_counter() - t0
        log(f"  fitting {', '.join(str(r) for r, _, _ in loaded)} together ...")
        joint = identify_many(
            [rec.signal for _, rec, _ in loaded],
            loaded[0][1].fs,
            [rpm for _, _, rpm in loaded],
            fault=fault,
            options=options,
            progress=_progress,
        )
        for (record, _, _), fit in zip(loaded, joint.results, strict=True):
            nominal = CWRU_CATALOG[record].diameter_in * INCH
            rows.append(_row(str(record), fault, nominal, "together", fit))
        joints.append(
            {
                "fault": fault,
                "records": list(records),
                "path": joint.path.describe(),
                "loss": joint.loss,
                "converged": joint.converged,
                "iterations": joint.iterations,
                "seconds": joint.seconds,
                "alone_seconds": alone_s,
            }
        )
    return {"rows": rows, "joints": joints}


def scale_draw(n: int, seed: int) -> list[dict]:
    """n inner-race defects and speeds: log-spaced widths and d_r, shuffled against each other."""
    rng = np.random.default_rng(seed)
    widths = np.geomspace(*SCALE_WIDTH_MM, n)
    depths = rng.permutation(np.geomspace(*SCALE_DEPTH_UM, n))
    rpms = rng.uniform(*SCALE_RPM, n)
    return [
        {"width_mm": float(w), "depth_um": float(d), "rpm": float(r)}
        for w, d, r in zip(rng.permutation(widths), depths, rpms, strict=True)
    ]


def scale_part(n: int, duration: float, n_starts: int, max_iterations: int) -> dict:
    """n simulated recordings of one rig fitted together: the joint fit's time and errors."""
    cases = scale_draw(n, SCALE_SEED)
    params = bj.ModelParameters(resonator=RIG_RESONATOR)
    xs = []
    for k, case in enumerate(cases):
        width, depth = case["width_mm"] * 1e-3, case["depth_um"] * 1e-6
        defect = bj.InnerRaceDefect(width, depth, profile=SCALE_PROFILE)
        sim = bj.simulate(defect, rpm=case["rpm"], duration=duration, fs=SCALE_FS, params=params)
        xs.append(np.asarray(bj.add_sensor_noise(sim.signal, snr_db=SCALE_SNR_DB, seed=k)))
    log(f"simulated {n} recordings of {duration:g} s; fitting them together ...")
    model = FitModel.rig()
    options = model.options(n_starts=n_starts, max_iterations=max_iterations)
    rpms = [c["rpm"] for c in cases]
    joint = identify_many(xs, SCALE_FS, rpms, fault="inner", options=options, progress=_progress)
    rows = [
        _row(f"sim {k}", "inner", c["width_mm"] * 1e-3, "together", fit)
        for k, (c, fit) in enumerate(zip(cases, joint.results, strict=True))
    ]
    return {
        "rows": rows,
        "joint": {
            "recordings": n,
            "duration_s": duration,
            "path": joint.path.describe(),
            "resonator_hz": float(RIG_RESONATOR.frequency_hz),
            "loss": joint.loss,
            "converged": joint.converged,
            "iterations": joint.iterations,
            "seconds": joint.seconds,
            "alone_seconds": joint.alone_seconds,
            "joint_seconds": joint.joint_seconds,
        },
    }


def _rows_table(rows: list[dict]) -> list[str]:
    columns = ["recording", "race", "nominal mm", "fitted", "width mm +- std", "err %"]
    columns += ["d_r um", "loss", "converged", "refined"]
    cells = [
        [
            r["recording"],
            r["fault"],
            f"{r['nominal_mm']:.3f}",
            r["mode"],
            f"{r['width_mm']:.3f} +- {r['width_std_mm']:.3f}",
            f"{r['width_err_pct']:+.0f}",
            f"{r['depth_um']:.2f}",
            f"{r['loss']:.3g}",
            "yes" if r["converged"] else "NO",
            str(r.get("refined_starts", 0)),
        ]
        for r in rows
    ]
    return table(columns, cells)


def _summary(rows: list[dict], fault: str, mode: str) -> str:
    mine = [r for r in rows if r["fault"] == fault and r["mode"] == mode]
    errors = [abs(r["width_err_pct"]) for r in mine]
    sized = sum(e <= 100 * CWRU_TOLERANCE for e in errors)
    small = [r["width_mm"] for r in mine if r["nominal_mm"] < 0.3]
    large = [r["width_mm"] for r in mine if r["nominal_mm"] > 0.3]
    order = sum(w < min(large) * (1.0 - ORDER_MARGIN) for w in small) if large else 0
    return (
        f"{fault} race, {mode}: {sized} of {len(mine)} widths within "
        f"{100 * CWRU_TOLERANCE:.0f} %, median |error| {statistics.median(errors):.0f} %, "
        f'{order} of {len(small)} 0.007" widths below the 0.021" one'
    )


def _devices(payload: dict) -> str:
    """How the fits ran, where not on one JAX device (the default)."""
    n = payload.get("devices", 1)
    return "" if n == 1 else f" on {n} JAX devices (one per core)"


def markdown(payload: dict) -> str:
    lines = ["# Recordings of one rig fitted together", ""]
    lines += [machine_line(payload["machine"]), ""]
    cwru = payload.get("cwru")
    if cwru is not None:
        lines += [
            "`same_rig.py --part cwru`: the CWRU 12 kHz drive-end records of each race, speed "
            "from the diagnosis, fitted one at a time (`identify`) and together (`identify_many`,"
            " one transfer path shared), both with the rig model (`FitModel.rig()`), "
            f"{payload['n_starts']} start(s), at most {payload['max_iterations']} iterations; "
            "`refined`: the further starts of a fit alone (`IdentifyOptions.refine_starts`).",
            "",
            *_rows_table(cwru["rows"]),
            "",
        ]
        for joint in cwru["joints"]:
            for mode in ("alone", "together"):
                lines.append(f"- {_summary(cwru['rows'], joint['fault'], mode)}")
            lines.append(
                f"- {joint['fault']} race, the joint fit: path {joint['path']}, loss "
                f"{joint['loss']:.4g}, {'converged' if joint['converged'] else 'NOT converged'}"
                f" in {joint['iterations']} iterations, {joint['seconds']:.0f} s (one at a time:"
                f" {joint['alone_seconds']:.0f} s for the {len(joint['records'])})"
            )
        lines.append("")
    scale = payload.get("scale")
    if scale is not None:
        j = scale["joint"]
        errors = [abs(r["width_err_pct"]) for r in scale["rows"]]
        lines += [
            f"`same_rig.py --part scale`: {j['recordings']} simulated inner-race recordings of "
            f"one rig (ball-profile defects, {j['duration_s']:g} s each, 12 kHz, "
            f"{SCALE_SNR_DB:g} dB SNR, a "
            f"{j['resonator_hz'] / 1e3:g} kHz housing resonator inside the ODE that the fit is "
            "not told), fitted together with the rig model; `refined`: the further starts of a "
            "recording's fit alone (`IdentifyOptions.refine_starts`, where it ended far above "
            "the median of the set's others).",
            "",
            *_rows_table(scale["rows"]),
            "",
            f"- The joint fit: path {j['path']}, loss {j['loss']:.4g}, "
            f"{'converged' if j['converged'] else 'NOT converged'} in {j['iterations']} "
            f"iterations, **{j['seconds']:.0f} s** for {j['recordings']} recordings"
            f"{_devices(payload)} "
            f"(compilation included: the fits alone {j['alone_seconds']:.0f} s, the joint "
            f"iterations {j['joint_seconds']:.0f} s); widths within 10 % in "
            f"{sum(e <= 10 for e in errors)} of {len(errors)}, median |error| "
            f"{statistics.median(errors):.1f} %.",
            "",
        ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__, "two records of the outer race, 2 simulated recordings of 0.5 s")
    p.add_argument("--part", choices=("cwru", "scale", "both"), default="both")
    p.add_argument("--recordings", type=int, default=12, help="recordings of the scale part")
    p.add_argument("--duration", type=float, default=1.0, help="s per simulated recording")
    args = p.parse_args(argv)
    n_starts, max_iterations = (
        (QUICK_STARTS, QUICK_ITERATIONS) if args.quick else (N_STARTS, MAX_ITERATIONS)
    )
    payload: dict = {
        "machine": machine(),
        "n_starts": n_starts,
        "max_iterations": max_iterations,
        "devices": len(jax.devices()),
    }
    if args.part in ("cwru", "both"):
        if CWRU_DIR.is_dir():
            payload["cwru"] = cwru_part(
                QUICK_SETS if args.quick else CWRU_SETS, n_starts, max_iterations
            )
        else:
            log(f"CWRU records not found at {CWRU_DIR}: the cwru part is left out")
    if args.part in ("scale", "both"):
        n, duration = (2, 0.5) if args.quick else (args.recordings, args.duration)
        payload["scale"] = scale_part(n, duration, n_starts, max_iterations)
    write(args, "same_rig", markdown(payload), payload)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
