"""Fit speed: the fitted features' error against the solver step, and the time of a fit.

Two parts, both in one run:

- `accuracy`: for each case (race, defect size and profile, speed, sample rate, bearing), the
  features `identify` fits (bands, raw lines, envelope lines) and their Jacobian columns
  (d/d width, d/d d_r in the fit's unconstrained numbers) at each solver step, against the
  paper's 0.01 deg. The loss divides each residual by about `loss.MODEL_TOLERANCE` (2 %) of
  the feature, so a group whose entries are off by e (relative, root mean square) adds about
  (e / 0.02)^2 times its weight to the loss of a perfect fit.
- `timing`: `identify` with its defaults on a canonical recording (a 4 s 12 kHz synthetic
  outer-race recording at 20 dB SNR, and CWRU records 105 and 209 where ../shared/data/cwru
  holds them), warm (in-process, after a first call) and cold (a fresh process with no
  compilation cache), at the fit's default step and at 0.01 deg as the peer, interleaved.
  `--quick` times the first and a warm call only (no fresh process).
- `std` (not part of `both`): the cost of each std method (`IdentifyOptions.std`) on the
  synthetic recording, warm, interleaved, at the fit's default step: the Laplace std alone,
  the parametric bootstrap, the loss profile with d_r held along the width, and the profile
  (d_r profiled), each with the width std it reports.
- `grid` (not part of `both`): the width grid's coarse rows (`fit.grid_widths`, each width at
  both depth rules) on synthetic rig recordings (the rig model's evaluator, a one-mode path)
  at 12, 48 and 51.2 kHz, their losses read one forward run per row (`Evaluator.losses`, how
  the starts are ranked) against vmapped batches split over the devices (`fit._grid_losses`,
  how the grid is read), warm, interleaved, with the largest relative difference of the two.
- `compiles` (not part of `both`): the programs one cold `identify` of the synthetic recording
  compiles, in a fresh process with no compilation cache: for each, its trace, lowering and
  XLA seconds (JAX's '/jax/core/compile/...' duration events), and the fit's wall time.

    python benchmarks/fit_speed.py                 # accuracy and timing
    python benchmarks/fit_speed.py --quick --json /tmp/fit_speed.json   # smoke test
    python benchmarks/fit_speed.py --part accuracy
    python benchmarks/fit_speed.py --part compiles
    python benchmarks/fit_speed.py --part std
    python benchmarks/fit_speed.py --part grid
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _common  # sibling module; sets the device count and x64 before JAX starts
import jax
import numpy as np

import bearing_jax as bj
from bearing_jax.antialias import DEFAULT_OVERSAMPLE
from bearing_jax.identify import IdentifyOptions, identify
from bearing_jax.identify.loss import MODEL_TOLERANCE, LossWeights
from bearing_jax.identify.options import FIT_STEP_DEG
from bearing_jax.identify.parameters import Bounds, to_unconstrained
from bearing_jax.identify.problem import Evaluator
from bearing_jax.identify.uncertainty import BootstrapStd, LaplaceStd, ProfileStd
from bearing_jax.simulate import solver_step

REFERENCE_STEP_DEG = 0.01  # the paper's step, the reference of the accuracy part
# The steps compared (deg, as asked: the solver shrinks each to a whole number of RK4 steps per
# internal sample), and the coarsest the internal grid allows (one RK4 step per sample).
STEPS_DEG = (0.02, 0.05, 0.1, 0.12)
GROUPS = ("bands", "raw_lines", "envelope_lines")
# The cases: a base (6205, 12 kHz, 1750 rpm, outer race, a small flat defect) and one change
# of it at a time, plus an inner-race spall; (name, fault, width m, d_r m, profile, rpm, fs,
# bearing).
CASES = (
    ("base: outer, 0.15 mm x 2 um flat", "outer", 0.15e-3, 2e-6, "flat", 1750.0, 12e3, "6205"),
    ("outer spall 3 mm x 30 um ball", "outer", 3e-3, 30e-6, "ball", 1750.0, 12e3, "6205"),
    ("1200 rpm", "outer", 0.15e-3, 2e-6, "flat", 1200.0, 12e3, "6205"),
    ("48 kHz", "outer", 0.15e-3, 2e-6, "flat", 1750.0, 48e3, "6205"),
    ("6203", "outer", 0.15e-3, 2e-6, "flat", 1750.0, 12e3, "6203"),
    ("inner race", "inner", 0.15e-3, 2e-6, "flat", 1750.0, 12e3, "6205"),
    ("inner spall 2 mm x 20 um ball", "inner", 2e-3, 20e-6, "ball", 1750.0, 12e3, "6205"),
    ("6203 inner", "inner", 0.15e-3, 2e-6, "flat", 1750.0, 12e3, "6203"),
)
QUICK_CASES = CASES[:1]
# The timing part's canonical recording: the CWRU outer-race fault size, 4 s at 12 kHz, 20 dB.
TIMING_DURATION_S, TIMING_SNR_DB, TIMING_SEED = 4.0, 20.0, 0
QUICK_DURATION_S = 1.0  # --quick: a 1 s recording, one start, two iterations
CWRU_FOLDER = Path(__file__).resolve().parent.parent.parent / "shared/data/cwru"
# CWRU records timed: 12 kHz drive-end inner-race faults of 0.007" and 0.021", 0 hp.
CWRU_RECORDS = (105, 209)
# The grid part's recordings: (fault, rpm, fs); a 0.5 mm x 20 um ball-profile spall, 20 dB.
GRID_CASES = (("outer", 1797.0, 12e3), ("inner", 1797.0, 48e3), ("inner", 900.0, 51.2e3))
QUICK_GRID_CASES = GRID_CASES[:1]
GRID_RECORDING_S = 0.6
# The compiles part: programs that took less XLA time than this are summed in one row.
SMALL_PROGRAM_S = 0.2


def coarsest_step_deg(rpm: float, fs: float) -> float:
    """The step (deg) of one RK4 step per internal sample."""
    return rpm * 6.0 / (DEFAULT_OVERSAMPLE * fs)


def case_errors(case, steps: list[float]) -> dict:
    """The fitted features' and Jacobian columns' relative errors at each of `steps` (deg)
    against `REFERENCE_STEP_DEG`, one case."""
    _, fault, width, depth, profile, rpm, fs, name = case
    geometry = bj.bearing(name)
    # The simulated features depend on the recording only through the feature spec (its
    # length, rate, speed and fault): noise serves as the recording.
    noise = np.random.default_rng(0).standard_normal(int(2.0 * fs))
    bounds = Bounds.for_bearing(geometry, fault)
    u = np.asarray(to_unconstrained(width, depth, bounds, rpm, rpm))
    out = {}
    ref = None
    for step in [REFERENCE_STEP_DEG, *steps]:
        options = IdentifyOptions(step_deg=step, profile=profile)
        args = (noise, fs, rpm, fault, geometry, None, bounds, LossWeights(), options, None)
        simulation = Evaluator.create(*args).simulate(u)
        groups = {
            g: (
                np.asarray(getattr(simulation.features, g)),
                np.asarray(getattr(simulation.jacobian, g)),
            )
            for g in GROUPS
        }
        if ref is None:
            ref = groups
            continue
        row = {}
        for g in GROUPS:
            (f, jac), (f0, jac0) = groups[g], ref[g]
            rel = (f - f0) / np.abs(f0)
            # A column that is zero at the reference (d_r where the ball no longer reaches the
            # pit's floor) is compared as it is: 0 where it stays zero.
            norm0, diff = np.linalg.norm(jac0, axis=0), np.linalg.norm(jac - jac0, axis=0)
            col = np.where(norm0 > 0, diff / np.where(norm0 > 0, norm0, 1.0), diff)
            row[g] = {
                "feature_rms": float(np.sqrt(np.mean(rel**2))),
                "feature_max": float(np.max(np.abs(rel))),
                "d_width": float(col[0]),
                "d_depth": float(col[1]),
                "loss_added": float(np.mean(rel**2) / MODEL_TOLERANCE**2),
                # The d_r column's size against the width column's at the reference, and its
                # error on the width column's scale (where d_r barely moves the features).
                "depth_scale": float(norm0[1] / norm0[0]),
                "d_depth_on_width_scale": float(diff[1] / norm0[0]),
            }
        n_sub, dt = solver_step(rpm, fs, step, DEFAULT_OVERSAMPLE)
        row["substeps"] = n_sub
        row["step_deg"] = dt * rpm * 6.0
        out[f"{step:.4g}"] = row
    return out


def accuracy(quick: bool) -> dict:
    results = {}
    for case in QUICK_CASES if quick else CASES:
        rpm, fs = case[5], case[6]
        coarsest = coarsest_step_deg(rpm, fs)
        steps = [FIT_STEP_DEG] if quick else [*STEPS_DEG, coarsest]
        steps = sorted({s for s in steps if s <= coarsest + 1e-12})
        t = time.perf_counter()
        results[case[0]] = case_errors(case, steps)
        print(f"  {case[0]}: {time.perf_counter() - t:.1f} s", flush=True)
    return results


def print_accuracy(results: dict) -> None:
    rows = []
    for name, by_step in results.items():
        for row in by_step.values():
            cells = [name, f"{row['step_deg']:.3f} ({row['substeps']})"]
            for g in GROUPS:
                r = row[g]
                cells.append(f"{r['feature_rms']:.1e} / {max(r['d_width'], r['d_depth']):.1e}")
            cells.append(f"{sum(row[g]['loss_added'] for g in GROUPS):.2g}")
            rows.append(cells)
    header = [
        "case",
        "step deg (RK4 steps per sample)",
        *[f"{g}: rms / jac" for g in GROUPS],
        "loss added",
    ]
    print(_common.table(rows, header))


def canonical_recording(duration: float = TIMING_DURATION_S):
    """The timing part's synthetic recording (signal, fs, rpm)."""
    sim = bj.simulate(
        bj.OuterRaceDefect(_common.WIDTH, _common.DEPTH),
        rpm=_common.RPM,
        duration=duration,
        fs=_common.FS,
    )
    x = bj.add_sensor_noise(np.asarray(sim.signal), snr_db=TIMING_SNR_DB, seed=TIMING_SEED)
    return np.asarray(x), _common.FS, _common.RPM


def cwru_recording(record: int):
    """CWRU `record` (signal, fs, rpm, fault) and the fit model the CLI picks for a catalog
    record, or None where the record is not there. The speed is the diagnosis's refinement of
    the file's, as `bearing-jax identify` fits at."""
    path = CWRU_FOLDER / f"{record}.mat"
    if not path.exists():
        return None
    from bearing_jax.data import catalog_entry, load_recording
    from bearing_jax.diagnose import diagnose
    from bearing_jax.identify import choose_fit_model

    rec = load_recording(path)
    _, model = choose_fit_model("auto", catalog_record=True)
    fault = catalog_entry(record).fault
    x = np.asarray(rec.signal, dtype=np.float64)
    rpm = diagnose(x, rec.fs, rec.rpm).rpm
    return x, rec.fs, rpm, fault, model


def fit_once(x, fs, rpm, fault, step_deg, quick, model=None) -> dict:
    """One `identify` with the CLI's defaults (quick: one start, two iterations) at
    `step_deg`; its wall time (s) and estimate."""
    settings = {"step_deg": step_deg}
    if quick:
        settings.update(n_starts=1, max_iterations=2)
    options = IdentifyOptions(**settings) if model is None else model.options(**settings)
    params = None if model is None else model.params
    t = time.perf_counter()
    r = identify(x, fs, rpm, fault=fault, params=params, options=options)
    seconds = time.perf_counter() - t
    return {"seconds": seconds, "width_mm": r.width * 1e3, "depth_um": r.depth * 1e6,
            "loss": r.loss, "iterations": r.iterations}  # fmt: skip


def cold_fit(recording: Path, step_deg: float | None, quick: bool) -> dict:
    """`fit_once` of the recording saved at `recording` (`save_recording`) in a fresh process
    with the compilation cache off: the fit's own time, and the process's (imports included)."""
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": ""}
    step = "default" if step_deg is None else repr(step_deg)
    command = [sys.executable, __file__, "--cold", str(recording), "--step", step]
    t = time.perf_counter()
    out = subprocess.run(
        command + (["--quick"] if quick else []), env=env, capture_output=True, text=True
    )
    wall = time.perf_counter() - t
    if out.returncode != 0:
        raise RuntimeError(out.stdout[-2000:] + out.stderr[-2000:])
    return {**json.loads(out.stdout.strip().splitlines()[-1]), "process_s": wall}


def save_recording(path: Path, x, fs, rpm, fault, model) -> Path:
    """The recording and its settings in one .npz, for `cold_fit`."""
    np.savez(path, x=x, fs=fs, rpm=rpm, fault=fault, cwru_model=model is not None)
    return path


def load_recording_file(path: str):
    """What `save_recording` wrote: (signal, fs, rpm, fault, fit model or None)."""
    from bearing_jax.identify import choose_fit_model

    z = np.load(path)
    model = choose_fit_model("auto", catalog_record=True)[1] if bool(z["cwru_model"]) else None
    return z["x"], float(z["fs"]), float(z["rpm"]), str(z["fault"]), model


def recordings(quick: bool, cwru: bool = True) -> dict:
    """The timing part's recordings: name -> (signal, fs, rpm, fault, fit model or None)."""
    duration = QUICK_DURATION_S if quick else TIMING_DURATION_S
    x, fs, rpm = canonical_recording(duration)
    out = {f"synthetic outer {duration:g} s 12 kHz 20 dB": (x, fs, rpm, "outer", None)}
    for record in CWRU_RECORDS if cwru and not quick else ():
        found = cwru_recording(record)
        if found is not None:
            out[f"CWRU {record} ({found[3]})"] = found
    return out


def timing(quick: bool, repeats: int, cwru: bool = True, cold_runs: bool = True) -> dict:
    # --quick: the default step alone (the 0.01 deg peer adds compilations, not a check).
    steps = {"default": None} if quick else {"default": None, "0.01 deg": REFERENCE_STEP_DEG}
    results = {}
    folder = Path(tempfile.mkdtemp(prefix="fit_speed_"))
    for i, (name, (x, fs, rpm, fault, model)) in enumerate(recordings(quick, cwru).items()):
        saved = save_recording(folder / f"recording{i}.npz", x, fs, rpm, fault, model)
        first = {k: fit_once(x, fs, rpm, fault, s, quick, model) for k, s in steps.items()}
        warm = {k: [] for k in steps}
        cold = {k: [] for k in steps}
        for _ in range(repeats):
            for k, s in steps.items():
                warm[k].append(fit_once(x, fs, rpm, fault, s, quick, model))
                if cold_runs and not quick:
                    cold[k].append(cold_fit(saved, s, quick))
        row = {}
        for k in steps:

            def med(runs, key):
                return statistics.median(r[key] for r in runs) if runs else None

            n_sub = IdentifyOptions(step_deg=steps[k]).substeps(rpm, fs)
            row[k] = {
                "substeps": n_sub,
                "step_deg": 6.0 * rpm / (DEFAULT_OVERSAMPLE * fs * n_sub),
                "first_call_s": first[k]["seconds"],
                "warm_s": med(warm[k], "seconds"),
                "cold_s": med(cold[k], "seconds"),
                "cold_process_s": med(cold[k], "process_s"),
                "width_mm": warm[k][-1]["width_mm"],
                "depth_um": warm[k][-1]["depth_um"],
                "iterations": warm[k][-1]["iterations"],
                "loss": warm[k][-1]["loss"],
            }
        results[name] = row
        for k, r in row.items():
            cold_text = "cold not timed"
            if r["cold_s"] is not None:
                cold_text = f"cold {r['cold_s']:.2f} s ({r['cold_process_s']:.1f} s with imports)"
            print(
                f"  {name}, {k} ({r['step_deg']:.3f} deg, {r['substeps']} RK4 steps per"
                f" sample): first call {r['first_call_s']:.2f} s, warm {r['warm_s']:.2f} s,"
                f" {cold_text}, width {r['width_mm']:.4f} mm, d_r {r['depth_um']:.3f} um,"
                f" {r['iterations']} it.",
                flush=True,
            )
    return results


# The std methods the `std` part times: name -> IdentifyOptions.std.
STD_METHODS = {
    "laplace": LaplaceStd(),
    "bootstrap": BootstrapStd(),
    "profile, d_r held": ProfileStd(depths=0),
    "profile": ProfileStd(),
}


def std_cost(quick: bool, repeats: int) -> dict:
    """Warm `identify` times of the synthetic recording with each of `STD_METHODS` (after a
    first call of each), interleaved; medians, the first call, and the std reported."""
    duration = QUICK_DURATION_S if quick else TIMING_DURATION_S
    x, fs, rpm = canonical_recording(duration)
    settings = {"n_starts": 1, "max_iterations": 2} if quick else {}

    def fit(method):
        options = IdentifyOptions(std=method, **settings)
        t = time.perf_counter()
        r = identify(x, fs, rpm, fault="outer", options=options)
        return time.perf_counter() - t, r

    first = {name: fit(method)[0] for name, method in STD_METHODS.items()}
    runs = {name: [] for name in STD_METHODS}
    for _ in range(repeats):
        for name, method in STD_METHODS.items():
            runs[name].append(fit(method))
    out = {}
    for name, done in runs.items():
        r = done[-1][1]
        out[name] = {
            "first_call_s": first[name],
            "warm_s": statistics.median(seconds for seconds, _ in done),
            "width_mm": r.width * 1e3,
            "width_std_mm": r.width_std * 1e3,
            "depth_std_um": r.depth_std * 1e6,
        }
        print(
            f"  {name}: first call {first[name]:.2f} s, warm {out[name]['warm_s']:.2f} s,"
            f" width {r.width * 1e3:.4f} +- {r.width_std * 1e3:.4f} mm,"
            f" d_r std {r.depth_std * 1e6:.3g} um",
            flush=True,
        )
    return {"recording": f"synthetic outer {duration:g} s 12 kHz 20 dB", "methods": out}


def grid_cost(quick: bool, repeats: int) -> dict:
    """The width grid's coarse rows read one run per row and in batches (see the module's
    docstring): median seconds of each over `repeats` interleaved, warm."""
    from bearing_jax.identify import FitModel
    from bearing_jax.identify import fit as fit_module

    out = {}
    for fault, rpm, fs in QUICK_GRID_CASES if quick else GRID_CASES:
        defect = bj.defect_type(fault)(0.5e-3, 20e-6, profile="ball")
        sim = bj.simulate(defect, rpm=rpm, duration=GRID_RECORDING_S, fs=fs)
        x = np.asarray(bj.add_sensor_noise(np.asarray(sim.signal), snr_db=20.0, seed=1))
        params, bounds, weights, options = fit_module.fit_settings(
            FitModel.rig(), "6205", fault, None, None, None, IdentifyOptions()
        )
        ev = Evaluator.create(x, fs, rpm, fault, "6205", params, bounds, weights, options, None)
        rows = np.concatenate(fit_module.coarse_grid(ev, options.width_grid.step)[1])
        ways = {
            "one run per row": lambda ev=ev, rows=rows: ev.losses(rows),
            "batches": lambda ev=ev, rows=rows, o=options: fit_module._grid_losses(ev, rows, o),
        }
        first = {name: way() for name, way in ways.items()}
        times = {name: [] for name in ways}
        for _ in range(repeats):
            for name, way in ways.items():
                t = time.perf_counter()
                way()
                times[name].append(time.perf_counter() - t)
        a, b = first["one run per row"], first["batches"]
        name = f"{fault} {rpm:g} rpm {fs / 1e3:g} kHz"
        out[name] = {
            "rows": len(rows),
            **{f"{way} s": statistics.median(t) for way, t in times.items()},
            "max relative difference": float(np.max(np.abs(a - b) / np.abs(a))),
        }
        row = out[name]
        print(
            f"  {name}: {len(rows)} rows, one run per row {row['one run per row s']:.2f} s,"
            f" batches {row['batches s']:.2f} s (relative difference"
            f" {row['max relative difference']:.1e})",
            flush=True,
        )
    return {"devices": len(jax.devices()), "cases": out}


def compile_table(duration: float) -> dict:
    """In this (fresh) process: one `identify` of the synthetic recording, and what each
    program it compiled cost (trace, lowering, XLA seconds, by JAX's duration events)."""
    from jax import monitoring

    x, fs, rpm = canonical_recording(duration)
    events = []

    def listen(event, seconds, **info):
        events.append((event.rsplit("/", 1)[-1], info.get("fun_name", "?"), seconds))

    monitoring.register_event_duration_secs_listener(listen)
    t = time.perf_counter()
    r = identify(x, fs, rpm, fault="outer")
    wall = time.perf_counter() - t
    programs: dict = {}
    for event, name, seconds in events:
        # Trace events name the function, the others jit(function).
        name = name[4:-1] if name.startswith("jit(") else name
        row = programs.setdefault(name, {"count": 0, "trace_s": 0.0, "lower_s": 0.0, "xla_s": 0.0})
        if event == "jaxpr_trace_duration":
            row["trace_s"] += seconds
        elif event == "jaxpr_to_mlir_module_duration":
            row["lower_s"] += seconds
        elif event == "backend_compile_duration":
            row["xla_s"] += seconds
            row["count"] += 1
    return {"fit_s": wall, "width_mm": r.width * 1e3, "depth_um": r.depth * 1e6,
            "programs": programs}  # fmt: skip


def compiles(duration: float) -> dict:
    """`compile_table` in a fresh process with the compilation cache off."""
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": ""}
    command = [sys.executable, __file__, "--compiles-here", repr(duration)]
    out = subprocess.run(command, env=env, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(out.stdout[-2000:] + out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def print_compiles(result: dict) -> None:
    programs = result["programs"]
    big = {
        k: v
        for k, v in programs.items()
        if v["xla_s"] >= SMALL_PROGRAM_S or v["trace_s"] >= SMALL_PROGRAM_S
    }
    small = [v for k, v in programs.items() if k not in big and v["count"]]
    rows = [[k, v["count"], f"{v['trace_s']:.2f}", f"{v['lower_s']:.2f}", f"{v['xla_s']:.2f}"]
            for k, v in sorted(big.items(), key=lambda kv: -kv[1]["xla_s"])]  # fmt: skip
    sums = [sum(v[key] for v in small) for key in ("trace_s", "lower_s", "xla_s")]
    count = sum(v["count"] for v in small)
    rows.append([f"{len(small)} smaller programs", count, *[f"{t:.2f}" for t in sums]])
    total = [sum(v[key] for v in programs.values()) for key in ("trace_s", "lower_s", "xla_s")]
    rows.append(["all", sum(v["count"] for v in programs.values()), *[f"{t:.2f}" for t in total]])
    print(_common.table(rows, ["program", "compiled", "trace s", "lowering s", "XLA s"]))
    print(f"  the fit: {result['fit_s']:.1f} s wall, width {result['width_mm']:.4f} mm")


def main() -> None:
    p = _common.parser(__doc__.split("\n\n")[0])
    parts = ("accuracy", "timing", "both", "compiles", "std", "grid")
    p.add_argument("--part", choices=parts, default="both")
    p.add_argument("--no-cwru", action="store_true", help="time the synthetic recording only")
    p.add_argument("--no-cold", action="store_true", help="time in-process calls only")
    p.add_argument("--cold", default=None, help=argparse_hidden())
    p.add_argument("--step", default="default", help=argparse_hidden())
    p.add_argument("--compiles-here", type=float, default=None, help=argparse_hidden())
    args = p.parse_args()
    if args.compiles_here is not None:
        print(json.dumps(compile_table(args.compiles_here)))
        return
    if args.cold is not None:
        x, fs, rpm, fault, model = load_recording_file(args.cold)
        step = None if args.step == "default" else float(args.step)
        print(json.dumps(fit_once(x, fs, rpm, fault, step, args.quick, model)))
        return
    info = _common.machine()
    _common.print_machine(info)
    results = {}
    if args.part in ("accuracy", "both"):
        print("accuracy against 0.01 deg (relative rms of each group / its Jacobian columns):")
        results["accuracy"] = accuracy(args.quick)
        print_accuracy(results["accuracy"])
    if args.part in ("timing", "both"):
        repeats = args.repeats or (1 if args.quick else 3)
        print(f"fit time, medians of {repeats} interleaved repeats:")
        results["timing"] = timing(
            args.quick, repeats, cwru=not args.no_cwru, cold_runs=not args.no_cold
        )
    if args.part == "grid":
        repeats = args.repeats or (1 if args.quick else 3)
        print(f"the width grid's losses, medians of {repeats} interleaved warm repeats:")
        results["grid"] = grid_cost(args.quick, repeats)
    if args.part == "std":
        repeats = args.repeats or (1 if args.quick else 3)
        print(f"fit time by std method, medians of {repeats} interleaved warm repeats:")
        results["std"] = std_cost(args.quick, repeats)
    if args.part == "compiles":
        duration = QUICK_DURATION_S if args.quick else TIMING_DURATION_S
        print(f"programs compiled by one cold identify ({duration:g} s synthetic recording):")
        results["compiles"] = compiles(duration)
        print_compiles(results["compiles"])
    _common.write_json(args.json, "fit_speed", info, results)


def argparse_hidden():
    import argparse

    return argparse.SUPPRESS


if __name__ == "__main__":
    main()
