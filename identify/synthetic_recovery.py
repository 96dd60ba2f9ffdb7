"""Synthetic recovery: does `bearing_jax.identify.identify` find the defect it simulated?

For a seeded random draw of true defects (width 0.1-0.6 mm, extra clearance d_r 1-6 um,
log-uniform, speed 1700-1800 rpm), stratified over the sample rates (12 and 48 kHz) and the
sensor-noise levels (none, 20, 10 and 3 dB SNR, `bj.add_sensor_noise`), simulate a recording of
`--duration` seconds, fit width and d_r from the default start, and compare. The truth is drawn
at random, not from a tidy grid, so the table does not reward values the project may have tuned
for.

Targets: width within 5 %, d_r within 10 %, a fit under 60 s.

`--sizes large` draws spalls of 1-4 mm instead (d_r 10-60 um), at 600, 1200 and 1800 rpm in
turn, on the outer and the inner race in turn, noise-free and at 20 dB SNR, at 12 kHz, from
recordings of 2 s, simulated and fitted with the ball profile (a ball cannot follow a flat
step of tens of micrometres: docs/identification.md). Its target is the width within 5 %; its
d_r is reported, not a target: once the ball is off the race (a few micrometres into the pit)
the recording depends on how much deeper the pit goes weakly or not at all.

    .venv/bin/python identify/synthetic_recovery.py --out /tmp/sr              # 16 cases
    .venv/bin/python identify/synthetic_recovery.py --sizes large --cases 8 --out /tmp/sr
    .venv/bin/python identify/synthetic_recovery.py --fault inner --out /tmp/sr --readme
    .venv/bin/python identify/synthetic_recovery.py --quick --out /tmp/sr      # smoke test

Writes `synthetic_recovery.md` (a markdown table and the summary) and `synthetic_recovery.json`
(`--fault inner` adds `_inner` to both names, `--sizes large` `_large`, a `--duration` or
`--seed` other than 4 s (large: 2 s) and 2024 `_16s` or `_seed7`), with `--readme` also the
section of that name in identify/README.md; progress goes to stderr. The recording and the fit
use the same model (flat profile, or `--profile`; `ModelParameters()`), so this measures the
optimiser and the features, not the model's fidelity to real bearings (`cwru_sizes.py` does that).
"""

from __future__ import annotations

import itertools
import math
import statistics
import sys
import time

import _study  # sibling module (identify/ is not a package)
import jax
import numpy as np

import bearing_jax as bj
from bearing_jax.identify import IdentifyOptions, identify

WIDTH_MM = (0.1, 0.6)
DEPTH_UM = (1.0, 6.0)
RPM = (1700.0, 1800.0)
RATES_HZ = (12_000.0, 48_000.0)
SNRS_DB = (None, 20.0, 10.0, 3.0)  # None: noise-free
TARGET_WIDTH_PCT = 5.0
TARGET_DEPTH_PCT = 10.0
TARGET_SECONDS = 60.0
# `--sizes large`: millimetre spalls, both races, three speeds, 12 kHz, none and 20 dB.
LARGE_WIDTH_MM = (1.0, 4.0)
LARGE_DEPTH_UM = (10.0, 60.0)
LARGE_RPMS = (600.0, 1200.0, 1800.0)
LARGE_FAULTS = ("outer", "inner")
LARGE_SNRS_DB = (None, 20.0)
LARGE_FS_HZ = 12_000.0
LARGE_DURATION = 2.0
LARGE_PROFILE = "ball"


def draw_cases(n: int, seed: int, rates=RATES_HZ, snrs=SNRS_DB) -> list[dict]:
    """`n` true defects: width, d_r and speed drawn at random; sample rate and noise level cycle
    through every combination (each round in a shuffled order), so each is represented.

    Case k depends only on (seed, k), so a shorter run is the prefix of a longer one.
    """
    combos = list(itertools.product(rates, snrs))
    cases = []
    for i in range(n):
        order = np.random.default_rng([seed, i // len(combos)]).permutation(len(combos))
        fs, snr = combos[order[i % len(combos)]]
        rng = np.random.default_rng([seed, 1000 + i])
        cases.append(
            {
                "case": i + 1,
                "fs": fs,
                "snr_db": snr,
                "width": float(rng.uniform(*WIDTH_MM)) * 1e-3,
                "depth": float(math.exp(rng.uniform(*np.log(DEPTH_UM)))) * 1e-6,
                "rpm": float(rng.uniform(*RPM)),
                "noise_seed": int(rng.integers(2**31)),
            }
        )
    return cases


def draw_large_cases(n: int, seed: int) -> list[dict]:
    """`n` millimetre spalls: width and d_r drawn at random (log-uniform d_r), the speed, the
    race and the noise level in turn (case k: `LARGE_RPMS[k % 3]`, `LARGE_FAULTS[k % 2]`,
    `LARGE_SNRS_DB[k // 2 % 2]`), so 6 cases cover every speed and race."""
    cases = []
    for i in range(n):
        rng = np.random.default_rng([seed, 2000 + i])
        cases.append(
            {
                "case": i + 1,
                "fault": LARGE_FAULTS[i % len(LARGE_FAULTS)],
                "fs": LARGE_FS_HZ,
                "snr_db": LARGE_SNRS_DB[i // 2 % len(LARGE_SNRS_DB)],
                "width": float(rng.uniform(*LARGE_WIDTH_MM)) * 1e-3,
                "depth": float(math.exp(rng.uniform(*np.log(LARGE_DEPTH_UM)))) * 1e-6,
                "rpm": LARGE_RPMS[i % len(LARGE_RPMS)],
                "noise_seed": int(rng.integers(2**31)),
            }
        )
    return cases


def simulate_case(case: dict, fault: str, duration: float, profile: str):
    """The noise-free recording of `case` (`duration` s, the `fault`'s defect type)."""
    defect = bj.defect_type(fault)(case["width"], case["depth"], profile=profile)
    return bj.simulate(defect, rpm=case["rpm"], duration=duration, fs=case["fs"]).signal


def run_case(
    case: dict, fault: str, duration: float, options: IdentifyOptions, width_only: bool = False
) -> dict:
    """Simulate one recording, fit it, and return the case with the estimate and its errors
    (`width_only`: the width is the only target)."""
    t0 = time.perf_counter()
    x = simulate_case(case, fault, duration, options.profile)
    if case["snr_db"] is not None:
        x = bj.add_sensor_noise(x, snr_db=case["snr_db"], seed=case["noise_seed"])
    x = np.asarray(x)
    sim_seconds = time.perf_counter() - t0

    def progress(iteration: int, loss: float) -> None:
        _study.log(f"    iteration {iteration}/{options.max_iterations}  loss {loss:.5g}")

    try:
        fit = identify(x, case["fs"], case["rpm"], fault=fault, options=options, progress=progress)
    except Exception as error:  # a failed fit is a result too: record it and go on
        _study.log(f"    FAILED: {type(error).__name__}: {error}")
        return {**case, "error": f"{type(error).__name__}: {error}", "sim_seconds": sim_seconds}
    out = {
        **case,
        "sim_seconds": sim_seconds,
        "width_est": fit.width,
        "width_std": fit.width_std,
        "depth_est": fit.depth,
        "depth_std": fit.depth_std,
        "width_err_pct": 100.0 * (fit.width / case["width"] - 1.0),
        "depth_err_pct": 100.0 * (fit.depth / case["depth"] - 1.0),
        "window_s": options.window_seconds(fault, case["rpm"]),
        "converged": fit.converged,
        "iterations": fit.iterations,
        "loss": fit.loss,
        "seconds": fit.seconds,
        "history": [float(v) for v in fit.history],
    }
    width_ok = abs(out["width_err_pct"]) <= TARGET_WIDTH_PCT
    out["within_targets"] = bool(
        width_ok
        if width_only
        else width_ok
        and abs(out["depth_err_pct"]) <= TARGET_DEPTH_PCT
        and out["seconds"] <= TARGET_SECONDS
    )
    return out


def summarise(results: list[dict]) -> dict:
    fitted = [r for r in results if "error" not in r]
    n = len(results)

    def stats(key):
        v = [abs(r[key]) for r in fitted]
        return (statistics.median(v), max(v)) if v else (math.nan, math.nan)

    w_med, w_max = stats("width_err_pct")
    d_med, d_max = stats("depth_err_pct")
    frac = lambda ok: sum(map(ok, fitted)) / n if n else math.nan  # noqa: E731
    return {
        "cases": n,
        "failed": n - len(fitted),
        "width_abs_err_pct_median": w_med,
        "width_abs_err_pct_max": w_max,
        "depth_abs_err_pct_median": d_med,
        "depth_abs_err_pct_max": d_max,
        "fraction_width_within_5pct": frac(lambda r: abs(r["width_err_pct"]) <= TARGET_WIDTH_PCT),
        "fraction_depth_within_10pct": frac(lambda r: abs(r["depth_err_pct"]) <= TARGET_DEPTH_PCT),
        "fraction_under_60s": frac(lambda r: r["seconds"] <= TARGET_SECONDS),
        "fraction_all_targets": frac(lambda r: r["within_targets"]),
        "fraction_converged": frac(lambda r: r["converged"]),
        "seconds_median": statistics.median([r["seconds"] for r in fitted]) if fitted else math.nan,
    }


def _snr(s) -> str:
    return "none" if s is None else f"{s:g}"


def _window(sim_duration) -> str:
    if sim_duration is None:
        return "the default window (0.2 s outer; inner: the whole shaft turns closest to 0.5 s)"
    return f"{sim_duration:g} s"


COLUMNS = ["#", "fs kHz", "SNR dB", "rpm", "width mm: true", "estimate +- std", "err %"]
COLUMNS += ["d_r um: true", "estimate +- std", "err %", "converged", "iters", "loss", "s"]


def _row(r: dict) -> list[str]:
    """One case's cells of the table (`COLUMNS`)."""
    truth = [str(r["case"]), f"{r['fs'] / 1e3:g}", _snr(r["snr_db"]), f"{r['rpm']:.1f}"]
    width, depth = f"{r['width'] * 1e3:.3f}", f"{r['depth'] * 1e6:.2f}"
    if "error" in r:
        return [*truth, width, f"failed: {r['error'][:60]}", "", depth]
    width_fit = [f"{r['width_est'] * 1e3:.3f} +- {r['width_std'] * 1e3:.3f}"]
    depth_fit = [f"{r['depth_est'] * 1e6:.2f} +- {r['depth_std'] * 1e6:.2f}"]
    fit = ["yes" if r["converged"] else "NO", str(r["iterations"]), f"{r['loss']:.3g}"]
    return [*truth, width, *width_fit, f"{r['width_err_pct']:+.1f}", depth, *depth_fit,
            f"{r['depth_err_pct']:+.1f}", *fit, f"{r['seconds']:.0f}"]  # fmt: skip


def markdown(results: list[dict], summary: dict, settings: dict, info: dict) -> str:
    if settings.get("sizes") == "large":
        return markdown_large(results, summary, settings, info)
    lines = [
        f"# Synthetic recovery ({settings['fault']} race)",
        "",
        _study.machine_line(info),
        f"Settings: {settings['cases']} cases drawn with seed {settings['seed']}, recordings "
        f"of {settings['duration']:g} s, profile {settings['profile']}, "
        f"{settings['n_starts']} starts, "
        f"at most {settings['max_iterations']} iterations, {_window(settings['sim_duration'])} "
        "simulated per evaluation; default start "
        f"{settings['start'][0] * 1e3:g} mm, {settings['start'][1] * 1e6:g} um.",
        "Errors are signed (estimate / truth - 1); `s` is the wall time of `identify`, "
        + (
            "compilation included (JAX's caches cleared before every fit, as in a fresh process)."
            if settings["cold"]
            else "with compiled code reused from earlier cases of the same shape (`--warm`)."
        ),
        "",
        *_study.table(COLUMNS, [_row(r) for r in results]),
    ]
    s = summary
    lines += [
        "",
        f"Summary over {s['cases']} cases ({s['failed']} failed): |width error| median "
        f"{s['width_abs_err_pct_median']:.1f} %, max {s['width_abs_err_pct_max']:.1f} %; "
        f"|d_r error| median {s['depth_abs_err_pct_median']:.1f} %, max "
        f"{s['depth_abs_err_pct_max']:.1f} %.",
        f"Within targets: width <= 5 % {s['fraction_width_within_5pct']:.0%}, "
        f"d_r <= 10 % {s['fraction_depth_within_10pct']:.0%}, fit <= 60 s "
        f"{s['fraction_under_60s']:.0%}, all three {s['fraction_all_targets']:.0%}; converged "
        f"{s['fraction_converged']:.0%}; median fit {s['seconds_median']:.0f} s.",
        "",
    ]
    return "\n".join(lines)


def markdown_large(results: list[dict], summary: dict, settings: dict, info: dict) -> str:
    """The `--sizes large` table: a race column, the width as the target."""
    rows = [(lambda cells: [cells[0], r["fault"], *cells[1:]])(_row(r)) for r in results]
    s = summary
    within = sum(abs(r.get("width_err_pct", math.inf)) <= TARGET_WIDTH_PCT for r in results)
    return "\n".join(
        [
            "# Synthetic recovery of millimetre spalls (outer and inner race)",
            "",
            _study.machine_line(info),
            f"Settings: {settings['cases']} cases drawn with seed {settings['seed']} (width "
            f"{LARGE_WIDTH_MM[0]:g}-{LARGE_WIDTH_MM[1]:g} mm, d_r {LARGE_DEPTH_UM[0]:g}-"
            f"{LARGE_DEPTH_UM[1]:g} um; speed, race and noise in turn), recordings of "
            f"{settings['duration']:g} s at {LARGE_FS_HZ / 1e3:g} kHz, profile "
            f"{settings['profile']} simulated and fitted, the default search box and starts, "
            f"at most {settings['max_iterations']} iterations. Target: width within "
            f"{TARGET_WIDTH_PCT:g} %; d_r is reported, not a target (past the few micrometres "
            "where the ball leaves the race, the recording depends on it weakly or not at all: "
            "its std is often inf). `s` is the wall time of `identify`"
            + (
                ", compilation included."
                if settings["cold"]
                else ", with compiled code reused from earlier cases of the same shape (the "
                "first case of each speed and race compiles)."
            ),
            "",
            *_study.table(["#", "race", *COLUMNS[1:]], rows),
            "",
            f"Width within {TARGET_WIDTH_PCT:g} %: {within} of {s['cases']} ({s['failed']} "
            f"failed); |width error| median {s['width_abs_err_pct_median']:.1f} %, max "
            f"{s['width_abs_err_pct_max']:.1f} %; converged {s['fraction_converged']:.0%}; "
            f"median fit {s['seconds_median']:.0f} s.",
            "",
        ]
    )


def main(argv: list[str] | None = None) -> int:
    p = _study.parser(__doc__, "1 short case, 12 kHz, 10 dB, 3 iterations")
    _study.add_draw_options(p)
    p.add_argument(
        "--sizes",
        choices=("small", "large"),
        default="small",
        help="small: 0.1-0.6 mm (the default); large: 1-4 mm spalls, both races, 600-1800 rpm",
    )
    p.add_argument(
        "--profile", choices=("flat", "ball"), default=None, help="default flat (large: ball)"
    )
    p.add_argument("--max-iterations", type=int, default=None, help="default 25 (quick: 3)")
    p.add_argument("--starts", type=int, default=None, help="initial guesses (default 5; quick 1)")
    p.add_argument(
        "--sim-duration",
        type=float,
        default=None,
        help="seconds the fit simulates per evaluation (IdentifyOptions.sim_duration;"
        " default 0.2 s outer, the whole shaft turns closest to 0.5 s inner)",
    )
    p.add_argument(
        "--warm",
        action="store_true",
        help="reuse compiled code between cases (default: clear JAX's caches before each fit,"
        " so every time includes compilation, like a fresh `bearing-jax identify`)",
    )
    args = p.parse_args(argv)

    quick, large = args.quick, args.sizes == "large"
    n = args.cases if args.cases is not None else (1 if quick else 16)
    default_duration = 1.0 if quick else (LARGE_DURATION if large else _study.DEFAULT_DURATION)
    duration = args.duration if args.duration is not None else default_duration
    profile = args.profile or (LARGE_PROFILE if large else "flat")
    options = IdentifyOptions(
        n_starts=args.starts if args.starts is not None else (1 if quick else 5),
        max_iterations=args.max_iterations or (3 if quick else 25),
        profile=profile,
        **({} if args.sim_duration is None else {"sim_duration": args.sim_duration}),
    )
    if n < 1 or duration <= 0:
        p.error("--cases must be >= 1 and --duration > 0")
    rates = (12_000.0,) if quick else RATES_HZ
    snrs = (10.0,) if quick else SNRS_DB
    cases = draw_large_cases(n, args.seed) if large else draw_cases(n, args.seed, rates, snrs)

    info = _study.machine()
    _study.log(_study.machine_line(info))
    results = []
    for case in cases:
        fault = case.get("fault", args.fault)
        _study.log(
            f"case {case['case']}/{n}: {fault} race, width {case['width'] * 1e3:.3f} mm, "
            f"d_r {case['depth'] * 1e6:.2f} um, {case['rpm']:.1f} rpm, {case['fs'] / 1e3:g} kHz, "
            f"SNR {_snr(case['snr_db'])} dB"
        )
        if not args.warm:
            jax.clear_caches()
        r = run_case(case, fault, duration, options, width_only=large)
        results.append(r)
        if "error" not in r:
            _study.log(
                f"  -> width {r['width_est'] * 1e3:.3f} mm ({r['width_err_pct']:+.1f} %), "
                f"d_r {r['depth_est'] * 1e6:.2f} um ({r['depth_err_pct']:+.1f} %), "
                f"{'converged' if r['converged'] else 'NOT converged'}, {r['seconds']:.0f} s"
            )

    summary = summarise(results)
    settings = {
        "fault": "outer and inner" if large else args.fault,
        "cases": n,
        "seed": args.seed,
        "duration": duration,
        "profile": profile,
        "sizes": args.sizes,
        "n_starts": options.n_starts,
        "max_iterations": options.max_iterations,
        "start": list(options.start),
        "sim_duration": options.sim_duration,
        "cold": not args.warm,
        "quick": quick,
    }
    payload = {"machine": info, "settings": settings, "summary": summary, "cases": results}
    if large:
        suffix = "" if duration == LARGE_DURATION else f"_{duration:g}s"
        suffix += "" if args.seed == _study.DEFAULT_SEED else f"_seed{args.seed}"
        name = "synthetic_recovery_large" + suffix
    else:
        name = "synthetic_recovery" + ("" if args.fault == "outer" else "_inner")
        name = _study.output_name(name, args)
    _study.write(args, name, markdown(results, summary, settings, info), payload)
    return 0


if __name__ == "__main__":
    sys.exit(main())
