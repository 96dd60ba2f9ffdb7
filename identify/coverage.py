"""Coverage of the reported std: how often |estimate - truth| <= 2 std over seeded synthetic fits.

Each case is a recording simulated with a known defect and fitted back with `identify`; the
fit reports both the Laplace std (`Identification.laplace_std`) and the parametric bootstrap's
(the study fits with `IdentifyOptions(std=BootstrapStd())`, whose std
is never below the Laplace one), so one fit measures both. The draw (case k depends only on the
seed and k) cycles through

- the race (outer, inner) and the sample rate (12, 48 kHz),
- the sensor noise (none, 20, 10, 3 dB SNR, `bj.add_sensor_noise`),
- the size: small (0.1-0.6 mm, d_r 1-6 um, the flat profile) or large (1-3 mm spalls, d_r
  10-60 um, the ball profile, as `synthetic_recovery.py --sizes large`),
- the transfer path: none, or a housing resonator inside the ODE that the fit is not told
  (2-5 kHz, 3-8 % damping, 1 kg, as `path_recovery.py`), fitted with a one-mode path,

with the width, d_r and speed (1700-1800 rpm) drawn at random. An infinite std counts as
covered and is reported apart ("undetermined"): it says the recording does not determine the
parameter.

    .venv/bin/python identify/coverage.py --cases 32 --warm --out /tmp/cov --readme
    .venv/bin/python identify/coverage.py --quick --out /tmp/cov          # smoke test

Writes `coverage.md` and `coverage.json` into `--out` (rewritten after every case, so a run
cut short leaves the cases it finished), with `--readme` also the section `coverage` of
identify/README.md; progress goes to stderr.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import _study  # sibling module (identify/ is not a package)
import jax
import numpy as np
from path_recovery import RESONATOR_DAMPING, RESONATOR_HZ  # the resonator the fit is not told
from synthetic_recovery import DEPTH_UM, RATES_HZ, RPM, SNRS_DB, WIDTH_MM

import bearing_jax as bj
from bearing_jax.identify import IdentifyOptions, identify
from bearing_jax.identify.transfer_path import TransferPathFit
from bearing_jax.identify.uncertainty import BootstrapStd

FAULTS = ("outer", "inner")
SIZES = ("small", "large")
PATHS = (False, True)
# Sizes: the small ones as synthetic_recovery.py draws them, the large ones spalls of 1-3 mm.
SMALL = {"width_mm": WIDTH_MM, "depth_um": DEPTH_UM, "profile": "flat"}
LARGE = {"width_mm": (1.0, 3.0), "depth_um": (10.0, 60.0), "profile": "ball"}
# |error| <= COVER_SIGMAS std counts as covered; the target fraction.
COVER_SIGMAS = 2.0
TARGET_COVERAGE = 0.9
# The fits' settings, kept affordable: a short recording and window, few starts and steps, a
# short interval scan (4 starts per peak across 0.95-1.35 times its width).
DURATION_S = 0.5
OUTER_WINDOW_S = 0.1
INNER_WINDOW_TURNS = 5  # the 6205's sidebands need 5 turns (`features.sideband_resolving_turns`)
N_STARTS = 2
MAX_ITERATIONS = 8
INTERVAL_SCAN = 4


def draw_cases(n: int, seed: int) -> list[dict]:
    """`n` cases: race, rate, noise, size and path cycle (a seeded shuffle of their
    combinations per round); width, d_r, speed and resonator drawn at random."""
    combos = [
        (f, fs, snr, size, path)
        for size in SIZES
        for path in PATHS
        for f in FAULTS
        for fs in RATES_HZ
        for snr in SNRS_DB
    ]
    cases = []
    for i in range(n):
        order = np.random.default_rng([seed, i // len(combos)]).permutation(len(combos))
        fault, fs, snr, size, path = combos[order[i % len(combos)]]
        rng = np.random.default_rng([seed, 3000 + i])
        box = SMALL if size == "small" else LARGE
        cases.append(
            {
                "case": i + 1,
                "fault": fault,
                "fs": fs,
                "snr_db": snr,
                "size": size,
                "path": path,
                "profile": box["profile"],
                "width": float(rng.uniform(*box["width_mm"])) * 1e-3,
                "depth": float(math.exp(rng.uniform(*np.log(box["depth_um"])))) * 1e-6,
                "rpm": float(rng.uniform(*RPM)),
                "resonator_hz": float(rng.uniform(*RESONATOR_HZ)),
                "resonator_damping": float(rng.uniform(*RESONATOR_DAMPING)),
                "noise_seed": int(rng.integers(2**31)),
            }
        )
    return cases


def recording(case: dict, duration: float) -> np.ndarray:
    """The case's recording: the defect simulated (through its resonator where it has one),
    with its sensor noise."""
    defect = bj.defect_type(case["fault"])(case["width"], case["depth"], profile=case["profile"])
    params = None
    if case["path"]:
        resonator = bj.Resonator(case["resonator_hz"], case["resonator_damping"])
        params = bj.ModelParameters(resonator=resonator)
    x = bj.simulate(defect, rpm=case["rpm"], duration=duration, fs=case["fs"], params=params)
    x = x.signal
    if case["snr_db"] is not None:
        x = bj.add_sensor_noise(x, snr_db=case["snr_db"], seed=case["noise_seed"])
    return np.asarray(x)


def options_for(case: dict, quick: bool, draws: int) -> IdentifyOptions:
    window = OUTER_WINDOW_S if case["fault"] == "outer" else INNER_WINDOW_TURNS * 60.0 / case["rpm"]
    return IdentifyOptions(
        n_starts=1 if quick else N_STARTS,
        max_iterations=3 if quick else MAX_ITERATIONS,
        sim_duration=window,
        profile=case["profile"],
        interval_scan=INTERVAL_SCAN,
        transfer_path=TransferPathFit(1) if case["path"] else None,
        std=BootstrapStd(draws=draws),
    )


def covered(error: float, std: float) -> bool:
    return bool((not math.isfinite(std)) or abs(error) <= COVER_SIGMAS * std)


def run_case(case: dict, duration: float, quick: bool, draws: int) -> dict:
    x = recording(case, duration)
    options = options_for(case, quick, draws)
    try:
        fit = identify(x, case["fs"], case["rpm"], fault=case["fault"], options=options)
    except Exception as error:  # a failed fit is a result too: record it and go on
        _study.log(f"    FAILED: {type(error).__name__}: {error}")
        return {**case, "error": f"{type(error).__name__}: {error}"}
    out = {**case, "loss": fit.loss, "converged": fit.converged, "seconds": fit.seconds}
    out["warnings"] = fit.warnings()
    for name, est, truth, std, lap in (
        ("width", fit.width, case["width"], fit.width_std, fit.laplace_std[0]),
        ("depth", fit.depth, case["depth"], fit.depth_std, fit.laplace_std[1]),
    ):
        err = est - truth
        out[f"{name}_est"] = est
        out[f"{name}_err_pct"] = 100.0 * err / truth
        out[f"{name}_std_laplace"] = float(lap)
        out[f"{name}_std_bootstrap"] = float(std)
        out[f"{name}_covered_laplace"] = covered(err, lap)
        out[f"{name}_covered_bootstrap"] = covered(err, std)
        out[f"{name}_undetermined"] = bool(not math.isfinite(std))
    return out


GROUPS = (
    ("SNR", lambda r: "none" if r["snr_db"] is None else f"{r['snr_db']:g} dB"),
    ("size", lambda r: r["size"]),
    ("path", lambda r: "resonator" if r["path"] else "none"),
    ("race", lambda r: r["fault"]),
    ("fs", lambda r: f"{r['fs'] / 1e3:g} kHz"),
)


def flagged(r: dict, name: str) -> bool:
    """Whether the fit's warnings tell a user not to trust parameter `name` ("width" or
    "depth"): not converged, a misfit, the estimate on the box's edge or not determined, and
    for d_r also loosely determined (`Identification.warnings`)."""
    label = "width" if name == "width" else "d_r"
    marks = ("did not converge", "does not reproduce", f"the {label} estimate sits on")
    marks += (f"the {label} is not determined",) + (
        ("d_r is determined to",) if label == "d_r" else ()
    )
    return any(m in w for w in r["warnings"] for m in marks)


def coverage(rows: list[dict]) -> dict:
    """Per parameter and method: the covered fraction, how many stds are inf, and how many
    fits miss the truth by more than 2 std with no warning about that parameter (a confident
    wrong number)."""
    out = {"fits": len(rows)}
    for name in ("width", "depth"):
        for method in ("laplace", "bootstrap"):
            hits = [r[f"{name}_covered_{method}"] for r in rows]
            out[f"{name}_{method}"] = sum(hits) / len(hits) if hits else math.nan
            misses = [not h and not flagged(r, name) for h, r in zip(hits, rows, strict=True)]
            out[f"{name}_{method}_unflagged_misses"] = sum(misses)
        out[f"{name}_undetermined"] = sum(r[f"{name}_undetermined"] for r in rows)
        out[f"{name}_flagged"] = sum(flagged(r, name) for r in rows)
    return out


def summarise(results: list[dict]) -> dict:
    fitted = [r for r in results if "error" not in r]
    out = {"all": coverage(fitted), "failed": len(results) - len(fitted)}
    for label, key in GROUPS:
        values = sorted({key(r) for r in fitted})
        out[label] = {v: coverage([r for r in fitted if key(r) == v]) for v in values}
    return out


def _pct(v: float) -> str:
    return "" if math.isnan(v) else f"{100 * v:.0f} %"


def markdown(results: list[dict], summary: dict, settings: dict, info: dict) -> str:
    columns = ["group", "fits"]
    for name in ("width", "d_r"):
        columns += [f"{name}: Laplace", "bootstrap", "inf", "warned", "unwarned misses"]

    def row(label: str, c: dict) -> list[str]:
        cells = [label, str(c["fits"])]
        for name in ("width", "depth"):
            cells += [_pct(c[f"{name}_laplace"]), _pct(c[f"{name}_bootstrap"])]
            cells += [str(c[f"{name}_undetermined"]), str(c[f"{name}_flagged"])]
            misses = c[f"{name}_laplace_unflagged_misses"], c[f"{name}_bootstrap_unflagged_misses"]
            cells.append(f"{misses[0]} / {misses[1]}")
        return cells

    rows = [row("all", summary["all"])]
    for label, _ in GROUPS:
        rows += [row(f"{label} {v}", c) for v, c in summary[label].items()]
    cases = []
    for r in results:
        head = [str(r["case"]), r["fault"], f"{r['fs'] / 1e3:g}", _snr(r["snr_db"]), r["size"]]
        head += ["yes" if r["path"] else "no", f"{r['width'] * 1e3:.3f}", f"{r['depth'] * 1e6:.2f}"]
        if "error" in r:
            cases.append([*head, f"failed: {r['error'][:60]}"])
            continue
        cells = []
        for name, scale in (("width", 1e3), ("depth", 1e6)):
            lap, boot = r[f"{name}_std_laplace"] * scale, r[f"{name}_std_bootstrap"] * scale
            cells += [f"{r[f'{name}_err_pct']:+.1f}", f"{lap:.3g} / {boot:.3g}"]
        cases.append([*head, *cells, f"{r['loss']:.3g}", "yes" if r["converged"] else "NO"])
    case_columns = ["#", "race", "fs kHz", "SNR dB", "size", "resonator", "width mm", "d_r um"]
    case_columns += ["width err %", "std mm: Laplace / bootstrap", "d_r err %"]
    case_columns += ["std um: Laplace / bootstrap", "loss", "converged"]
    s = settings
    lines = [
        "# Coverage of the reported std",
        "",
        _study.machine_line(info),
        f"`coverage.py`: {s['cases']} cases drawn with seed {s['seed']}, recordings of "
        f"{s['duration']:g} s, windows of {OUTER_WINDOW_S:g} s (outer) and "
        f"{INNER_WINDOW_TURNS} shaft turns (inner), {s['n_starts']} starts, at most "
        f"{s['max_iterations']} iterations, {s['draws']} bootstrap draws. A fit covers the "
        f"truth when |estimate - truth| <= {COVER_SIGMAS:g} std; an infinite std counts as "
        "covered and is counted in the `inf` columns (the recording does not determine the "
        "parameter). Laplace: `Identification.laplace_std`; bootstrap: the reported std "
        "(`IdentifyOptions.std = BootstrapStd()`, never below the Laplace one). `warned`: fits "
        "whose warnings concern that parameter (not converged, a misfit, on the box's edge, not "
        "determined; for d_r also loosely determined); `unwarned misses` (Laplace / bootstrap): "
        "fits that miss the truth by more than 2 std with no such warning.",
        "",
        *_study.table(columns, rows),
        "",
        *_study.table(case_columns, cases),
        "",
        f"Target: {100 * TARGET_COVERAGE:.0f} % for width and for d_r. "
        f"{summary['failed']} fits failed.",
        "",
    ]
    return "\n".join(lines)


def _snr(s) -> str:
    return "none" if s is None else f"{s:g}"


def tabulate(args) -> int:
    """Write the tables of the cases in `args.tabulate`'s JSON files (the first's settings)."""
    payloads = [json.loads(f.read_text()) for f in args.tabulate]
    by_case = {r["case"]: r for pl in payloads for r in pl["cases"]}
    results = [by_case[k] for k in sorted(by_case)]
    for r in results:  # the JSON writes an infinite std as null
        for key in [k for k in r if "_std_" in k and r[k] is None]:
            r[key] = math.inf
    first = payloads[0]
    settings = {**first["settings"], "cases": len(results)}
    summary = summarise(results)
    text = markdown(results, summary, settings, first["machine"])
    payload = {**first, "settings": settings, "summary": summary, "cases": results}
    _study.write(args, "coverage", text, payload)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = _study.parser(__doc__, "2 short cases (0.3 s, 12 kHz), 1 start, 3 iterations, 4 draws")
    p.add_argument("--cases", type=int, default=None, help="number of cases (default 32)")
    p.add_argument("--duration", type=float, default=None, help="recording length (s), default 1")
    p.add_argument("--seed", type=int, default=_study.DEFAULT_SEED)
    p.add_argument("--draws", type=int, default=None, help="bootstrap draws (default 16)")
    p.add_argument(
        "--warm",
        action="store_true",
        help="reuse compiled code between cases (default: clear JAX's caches before each fit)",
    )
    p.add_argument(
        "--tabulate",
        type=Path,
        nargs="+",
        default=None,
        help="fit nothing: tabulate the cases of these coverage.json files (a case of two "
        "files: the later one's)",
    )
    args = p.parse_args(argv)
    if args.tabulate:
        return tabulate(args)
    quick = args.quick
    n = args.cases if args.cases is not None else (2 if quick else 32)
    duration = args.duration if args.duration is not None else (0.3 if quick else DURATION_S)
    draws = args.draws if args.draws is not None else (4 if quick else BootstrapStd().draws)
    if n < 1 or duration <= 0 or draws < 2:
        p.error("--cases must be >= 1, --duration > 0 and --draws >= 2")
    cases = draw_cases(n, args.seed)
    if quick:
        # Two cheap cases: small defects, 12 kHz, no resonator, noise-free and 10 dB.
        for case, snr in zip(cases, (None, 10.0), strict=False):
            case.update(fault="outer", fs=12_000.0, snr_db=snr, size="small", path=False)
            case.update(profile="flat", width=0.3e-3, depth=3e-6)
    info = _study.machine()
    _study.log(_study.machine_line(info))
    settings = {
        "cases": n,
        "seed": args.seed,
        "duration": duration,
        "draws": draws,
        "n_starts": 1 if quick else N_STARTS,
        "max_iterations": 3 if quick else MAX_ITERATIONS,
        "cold": not args.warm,
        "quick": quick,
    }
    results = []
    t0 = time.perf_counter()
    for case in cases:
        _study.log(
            f"case {case['case']}/{n}: {case['fault']} race, {case['size']}, width "
            f"{case['width'] * 1e3:.3f} mm, d_r {case['depth'] * 1e6:.2f} um, "
            f"{case['fs'] / 1e3:g} kHz, SNR {_snr(case['snr_db'])} dB, "
            f"resonator {'yes' if case['path'] else 'no'}"
        )
        if not args.warm:
            jax.clear_caches()
        r = run_case(case, duration, quick, draws)
        results.append(r)
        if "error" not in r:
            _study.log(
                f"  -> width {r['width_err_pct']:+.1f} % (std {r['width_std_laplace'] * 1e3:.3g}"
                f" / {r['width_std_bootstrap'] * 1e3:.3g} mm), d_r {r['depth_err_pct']:+.1f} % "
                f"(std {r['depth_std_laplace'] * 1e6:.3g} / {r['depth_std_bootstrap'] * 1e6:.3g}"
                f" um), loss {r['loss']:.3g}, {r['seconds']:.0f} s"
            )
        summary = summarise(results)
        payload = {
            "machine": info,
            "settings": {**settings, "done": len(results)},
            "summary": summary,
            "cases": results,
            "seconds": time.perf_counter() - t0,
        }
        readme, args.readme = args.readme, None
        _study.write(args, "coverage", markdown(results, summary, settings, info), payload)
        args.readme = readme
    if args.readme is not None:
        _study.update_readme(args.readme, "coverage", markdown(results, summary, settings, info))
    return 0


if __name__ == "__main__":
    sys.exit(main())
