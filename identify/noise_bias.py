"""Noise bias: the fit's first-order error over many sensor-noise draws of each synthetic case.

One noise draw per case (`synthetic_recovery.py`) cannot tell a bias of the estimator from the
scatter the noise causes. This study takes the noisy cases of the same seeded draw of truths,
adds `--draws` independent noise draws to each simulated recording, and reads each with
`bearing_jax.identify.linearised_estimate` started at the truth: one Gauss-Newton step, the
fit's error to first order, at the cost of one evaluation instead of a fit. A mean over the
draws far from 0 (compared with rms / sqrt(draws)) is a bias of the features or the loss.

    .venv/bin/python identify/noise_bias.py --fault inner --out /tmp/nb --readme  # 12 x 6 draws
    .venv/bin/python identify/noise_bias.py --quick --out /tmp/nb                 # smoke test

Writes `noise_bias_<fault>.md` and `.json` into `--out` (with `--readme` also the section of
that name in identify/README.md); progress goes to stderr. Noise seeds 1000, 1001, ... (the
study's own draws, not the ones `synthetic_recovery.py` uses).
"""

from __future__ import annotations

import math
import sys
import time

import _study  # sibling module (identify/ is not a package)
import numpy as np
from synthetic_recovery import RATES_HZ, SNRS_DB, draw_cases, simulate_case

import bearing_jax as bj
from bearing_jax.identify import IdentifyOptions, linearised_estimate

FIRST_NOISE_SEED = 1000


def run_case(case: dict, fault: str, duration: float, draws: int) -> dict:
    """The case with the first-order d_r and width errors (%) of each noise draw."""
    options = IdentifyOptions()
    clean = simulate_case(case, fault, duration, options.profile)
    depth_err, width_err = [], []
    for k in range(draws):
        x = np.asarray(bj.add_sensor_noise(clean, snr_db=case["snr_db"], seed=FIRST_NOISE_SEED + k))
        est = linearised_estimate(
            x,
            case["fs"],
            case["rpm"],
            fault=fault,
            width=case["width"],
            depth=case["depth"],
            options=options,
        )
        depth_err.append(100.0 * (float(est.depth) / case["depth"] - 1.0))
        width_err.append(100.0 * (float(est.width) / case["width"] - 1.0))
        _study.log(
            f"    draw {k + 1}/{draws}: d_r {depth_err[-1]:+.1f} %, width {width_err[-1]:+.2f} %"
        )
    return {**case, "depth_err_pct": depth_err, "width_err_pct": width_err}


def _stats(errors) -> dict:
    e = np.asarray(errors, dtype=float)
    return {
        "mean": float(np.mean(e)),
        "rms": float(np.sqrt(np.mean(e**2))),
        "standard_error": float(np.std(e) / math.sqrt(max(e.size - 1, 1))),
        "within_10_pct": int(np.sum(np.abs(e) <= 10.0)),
        "n": int(e.size),
    }


def markdown(result: dict) -> str:
    s = result["settings"]
    lines = [
        f"# Noise bias, {s['fault']} race ({s['duration']:g} s recordings, {s['draws']} draws)",
        "",
        _study.machine_line(result["machine"]),
        "First-order errors (one Gauss-Newton step from the truth, `linearised_estimate`), % of"
        " the truth.",
        "",
    ]
    columns = ["#", "fs kHz", "SNR dB", "width mm", "d_r um", "d_r mean", "+- s.e.", "d_r rms"]
    rows = []
    for c in result["cases"]:
        d, w = _stats(c["depth_err_pct"]), _stats(c["width_err_pct"])
        case = [str(c["case"]), f"{c['fs'] / 1e3:g}", f"{c['snr_db']:g}", f"{c['width'] * 1e3:.3f}"]
        errors = [f"{d['mean']:+.1f}", f"{d['standard_error']:.1f}", f"{d['rms']:.1f}"]
        rows.append(
            [*case, f"{c['depth'] * 1e6:.2f}", *errors, f"{w['mean']:+.2f}", f"{w['rms']:.2f}"]
        )
    lines += _study.table([*columns, "width mean", "width rms"], rows)
    t = result["summary"]
    lines += [
        "",
        f"All {t['n']} draws: d_r mean {t['mean']:+.1f} %, rms {t['rms']:.1f} %, within 10 %:"
        f" {t['within_10_pct']} of {t['n']}. {result['seconds']:.0f} s in all.",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = _study.parser(__doc__, "1 short case, 12 kHz, 10 dB, 2 draws")
    _study.add_draw_options(p)
    p.add_argument("--draws", type=int, default=None, help="noise draws per case (default 6)")
    args = p.parse_args(argv)
    for name in ("duration", "cases", "draws"):
        value = getattr(args, name)
        if value is not None and not value > 0:
            p.error(f"--{name} must be positive, got {value}")

    quick = args.quick
    duration = args.duration if args.duration is not None else (1.0 if quick else 4.0)
    n = args.cases if args.cases is not None else (1 if quick else 16)
    draws = args.draws if args.draws is not None else (2 if quick else 6)
    rates = (12_000.0,) if quick else RATES_HZ
    snrs = (10.0,) if quick else SNRS_DB
    cases = [c for c in draw_cases(n, args.seed, rates, snrs) if c["snr_db"] is not None]

    t0 = time.perf_counter()
    results = []
    for i, case in enumerate(cases, 1):
        _study.log(
            f"case {case['case']} ({i}/{len(cases)}): {args.fault} race, width"
            f" {case['width'] * 1e3:.3f} mm, d_r {case['depth'] * 1e6:.2f} um, {case['rpm']:.1f}"
            f" rpm, {case['fs'] / 1e3:g} kHz, SNR {case['snr_db']:g} dB"
        )
        results.append(run_case(case, args.fault, duration, draws))
    result = {
        "settings": {
            "fault": args.fault,
            "duration": duration,
            "cases": n,
            "seed": args.seed,
            "draws": draws,
            "first_noise_seed": FIRST_NOISE_SEED,
            "quick": quick,
        },
        "machine": _study.machine(),
        "cases": results,
        "summary": _stats([e for c in results for e in c["depth_err_pct"]]),
        "seconds": time.perf_counter() - t0,
    }
    name = _study.output_name(f"noise_bias_{args.fault}", args)
    _study.write(args, name, markdown(result), result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
