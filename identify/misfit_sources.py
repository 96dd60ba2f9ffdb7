"""Misfit sources: where the loss of a CWRU fit sits, and which effect a rig adds that the fitted
model lacks makes the same pattern on the model's own recordings.

Part `cwru`: the CWRU records 105, 209 (inner race) and 130, 234 (outer race), drive end at
12 kHz, speed from the diagnosis (`diagnose(...).rpm`), fitted with the CWRU model
(`FitModel.cwru()`: what `bearing-jax identify` fits a catalog record with; 5 starts, at most
25 iterations). At the fit's end the loss is split by feature group (`loss.group_split`: each
group's share, with the errors at the prediction as the fit takes them) and each entry's
recorded value is divided by the fitted model's prediction.

Part `synthetic`: the model's own recordings (the CWRU model's parameters: a 3.5 kHz housing
resonator in the ODE, the ball profile; 6205 at 1797 rpm, 12 kHz, 0.5 mm x 5 um on either race),
each carrying one complication that the fitted model does not represent (`COMPLICATIONS`):

- `none`, `white 10 dB`: the controls, the model's own recording noise-free and with white
  sensor noise;
- `3-mode path`: the simulated sensor channel through two more structural modes outside the ODE
  (`transfer_path.apply_path`; 2.2 kHz, 3 % and 4.8 kHz, 4 %, gains 1 and 1.5 relative to the
  direct path), so the rig has three modes against the fit's one;
- `pink 10 dB`: a 1 / f background (PSD falling 10 dB a decade) at 10 dB SNR;
- `resonant 10 dB`: white noise through the same 3.5 kHz, 5 % mode (a broadband background
  that excites the housing's resonance), at 10 dB;
- `shaft lines`: 30 harmonics of the shaft rate with amplitudes falling as 1 / k, random phases,
  their total power equal to the bearing signal's (imbalance, misalignment, the motor);
- `random impacts`: a second source of Poisson-timed impacts (200 a second, exponentially
  distributed sizes) through a 2.5 kHz, 3 % mode, at 10 dB: impulsive vibration not locked to
  the fault (looseness, rubbing, the other bearings);
- `amplitude scatter`: each impact's size scattered at random about its mean (log-normal, 0.8
  rms in log: the periodic mean's share of the impacts' mean-square power is exp(-0.64) =
  0.53), as the balls' loads, the lubricant film and debris vary from pass to pass: every
  fault period of the recording (cut midway between impacts) times its own factor;
- `slip 1 %`: the cage's random slip (`Slip.random(0.01, seed=1)`);
- `flat profile`: the paper's flat defect simulated (sharp steps at both edges), the ball
  profile fitted.

Each synthetic recording (2 s) is fitted with the same CWRU model from its truth (1 start, at
most `--max-iterations`, 10): the misfit near the truth and how far the width moves, at a
fraction of a full fit's cost.

    .venv/bin/python identify/misfit_sources.py --out /tmp/ms --readme
    .venv/bin/python identify/misfit_sources.py --part synthetic --fault outer --out /tmp/ms
    .venv/bin/python identify/misfit_sources.py --quick --out /tmp/ms       # smoke test

Writes `misfit_sources.md` and `misfit_sources.json` in `--out` (with `--readme` also the
section of that name in identify/README.md); progress on stderr. The CWRU part is skipped, with
a message, when the data folder is absent.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
from _study import log, machine, machine_line, parser, table, write  # sibling module

import bearing_jax as bj
from bearing_jax.data import CWRU_CATALOG, load_recording
from bearing_jax.diagnose import diagnose
from bearing_jax.identify import FitModel, IdentifyOptions, identify
from bearing_jax.identify.loss import GROUPS, group_split
from bearing_jax.identify.transfer_path import TransferPath, TransferPathFit, apply_path

ROOT = Path(__file__).resolve().parents[1]
CWRU_DIR = ROOT / ".." / "shared" / "data" / "cwru"
RECORDS = (105, 209, 130, 234)
INCH = 25.4e-3  # m
BEARING = "6205"
# The synthetic recordings: CWRU's 0 hp speed and drive-end rate, a 0.021"-sized defect.
RPM = 1797.0
FS = 12_000.0
DURATION = 2.0
WIDTH = 0.5e-3
DEPTH = 5e-6
SNR_DB = 10.0
# Two structural modes outside the ODE beside the direct path: (Hz, damping ratio, gain).
EXTRA_MODES = ((2200.0, 0.03, 1.0), (4800.0, 0.04, 1.5))
SHAFT_HARMONICS = 30
IMPACT_RATE_HZ = 200.0
IMPACT_MODE = (2500.0, 0.03)
SLIP_RMS = 0.01
SCATTER_LOG_RMS = 0.8
COMPLICATIONS = (
    "none",
    "white 10 dB",
    "3-mode path",
    "pink 10 dB",
    "resonant 10 dB",
    "shaft lines",
    "random impacts",
    "amplitude scatter",
    "slip 1 %",
    "flat profile",
)
QUICK_COMPLICATIONS = ("pink 10 dB",)


def _split_summary(split) -> dict:
    """The JSON and the table's numbers of a `GroupSplit`."""
    out = {"loss_by_group": split.losses, "share_by_group": split.shares}
    out["raw_coherence"] = split.raw_coherence
    out["ratios"] = {g: [float(v) for v in split.ratios[g]] for g in GROUPS}
    return out


def _fit(x, fs: float, rpm: float, fault: str, model: FitModel, options: IdentifyOptions):
    def progress(iteration: int, loss: float) -> None:
        log(f"    iteration {iteration}/{options.max_iterations}  loss {loss:.5g}")

    return identify(
        x,
        fs,
        rpm,
        fault=fault,
        bearing=BEARING,
        params=model.params,
        bounds=model.bounds(BEARING, fault),
        weights=model.weights(),
        options=options,
        progress=progress,
    )


def _result(fit, nominal: float, weights) -> dict:
    split = group_split(fit.recorded, fit.simulated, weights)
    return {
        "width_est": fit.width,
        "depth_est": fit.depth,
        "width_err_pct": 100.0 * (fit.width / nominal - 1.0),
        "loss": fit.loss,
        "converged": fit.converged,
        "iterations": fit.iterations,
        "seconds": fit.seconds,
        **_split_summary(split),
    }


def fit_model(args) -> FitModel:
    """The CWRU model, with the raw lines' coherence fitted where `--raw-coherence` and a
    transfer path of `--path-modes` modes fitted outside the ODE where positive (with a direct
    term where `--path-direct`)."""
    path = TransferPathFit(args.path_modes, direct=args.path_direct) if args.path_modes else None
    return dataclasses.replace(FitModel.cwru(), raw_coherence=args.raw_coherence, path=path)


def cwru_case(record: int, data_dir: Path, options: IdentifyOptions, model: FitModel) -> dict:
    """Fit one CWRU record with the CWRU model and split its final loss."""
    entry = CWRU_CATALOG[record]
    rec = load_recording(data_dir / f"{record}.mat", channel="DE")
    found = diagnose(rec.signal, rec.fs, rec.rpm, bearing=BEARING)
    log(f"record {record}: {entry.fault} race, {rec.fs / 1e3:g} kHz, {found.rpm:.1f} rpm")
    if rec.fs != FS:
        raise ValueError(f"record {record} is at {rec.fs:g} Hz, the study reads {FS:g} Hz")
    fit = _fit(rec.signal, rec.fs, found.rpm, entry.fault, model, model.options(**_budget(options)))
    out = {"case": str(record), "part": "cwru", "fault": entry.fault, "rpm": found.rpm}
    out.update(
        nominal_width=entry.diameter_in * INCH,
        **_result(fit, entry.diameter_in * INCH, model.weights()),
    )
    log(f"  -> loss {fit.loss:.4g}, shares {_shares(out)}")
    return out


def _budget(options: IdentifyOptions) -> dict:
    return {"n_starts": options.n_starts, "max_iterations": options.max_iterations}


def _noise_at(x: np.ndarray, noise: np.ndarray, snr_db: float) -> np.ndarray:
    """`noise` scaled to `snr_db` below the power of `x`."""
    scale = np.sqrt(np.mean(x**2) / np.mean(noise**2) / 10.0 ** (snr_db / 10.0))
    return noise * scale


def _through_mode(x: np.ndarray, hz: float, zeta: float) -> np.ndarray:
    one = TransferPath(np.array([hz]), np.array([zeta]), np.array([1.0]))
    return np.asarray(apply_path(x, FS, one))


def scatter_impacts(x: np.ndarray, fault: str, rng: np.random.Generator) -> np.ndarray:
    """`x` with each fault period scaled by its own log-normal factor (`SCATTER_LOG_RMS`, unit
    mean square), the periods cut midway between the impacts (the squared signal's peak of
    its average over the period)."""
    period = 1.0 / float(bj.defect_type(fault).fault_frequency(bj.bearing(BEARING), RPM))
    t = np.arange(x.size) / FS
    phase = (t % period) / period
    bins = np.minimum((phase * 64).astype(int), 63)
    folded = np.bincount(bins, weights=x**2, minlength=64)
    start = ((np.argmax(folded) + 0.5) / 64 + 0.5) * period  # half a period after the peak
    index = np.floor((t - start) / period).astype(int)
    index -= index.min()
    factors = np.exp(SCATTER_LOG_RMS * rng.standard_normal(index.max() + 1) - SCATTER_LOG_RMS**2)
    return x * factors[index]


def complicate(name: str, fault: str, rng: np.random.Generator) -> np.ndarray:
    """The recording with complication `name` (`COMPLICATIONS`)."""
    params = FitModel.cwru().params
    profile = "flat" if name == "flat profile" else "ball"
    if name == "slip 1 %":
        params = dataclasses.replace(params, slip=bj.Slip.random(SLIP_RMS, seed=1))
    defect = bj.defect_type(fault)(WIDTH, DEPTH, profile=profile)
    x = np.asarray(
        bj.simulate(
            defect, rpm=RPM, duration=DURATION, fs=FS, bearing=BEARING, params=params
        ).signal
    )
    n = x.size
    if name == "white 10 dB":
        return x + _noise_at(x, rng.standard_normal(n), SNR_DB)
    if name == "3-mode path":
        hz, zeta, gain = (np.array(v) for v in zip(*EXTRA_MODES, strict=True))
        # The direct path (a mode far above the band: a flat response) and the two modes.
        path = TransferPath(
            np.concatenate([[0.49 * FS * 10.0], hz]),
            np.concatenate([[0.3], zeta]),
            np.concatenate([[1.0], gain]),
        )
        return np.asarray(apply_path(x, FS, path))
    if name == "pink 10 dB":
        spectrum = np.fft.rfft(rng.standard_normal(n))
        f = np.fft.rfftfreq(n, 1.0 / FS)
        spectrum /= np.sqrt(np.maximum(f, f[1]))  # PSD ~ 1 / f
        return x + _noise_at(x, np.fft.irfft(spectrum, n), SNR_DB)
    if name == "resonant 10 dB":
        hz = float(FitModel.cwru().resonator.frequency_hz)
        return x + _noise_at(x, _through_mode(rng.standard_normal(n), hz, 0.05), SNR_DB)
    if name == "shaft lines":
        t = np.arange(n) / FS
        fr = RPM / 60.0
        k = np.arange(1, SHAFT_HARMONICS + 1)
        phases = rng.uniform(0, 2 * np.pi, k.size)
        lines = np.sum(np.cos(2 * np.pi * fr * k[:, None] * t + phases[:, None]) / k[:, None], 0)
        return x + _noise_at(x, lines, 0.0)
    if name == "random impacts":
        pulses = np.zeros(n)
        count = rng.poisson(IMPACT_RATE_HZ * DURATION)
        pulses[rng.integers(0, n, count)] = rng.exponential(1.0, count)
        return x + _noise_at(x, _through_mode(pulses, *IMPACT_MODE), SNR_DB)
    if name == "amplitude scatter":
        return scatter_impacts(x, fault, rng)
    if name in ("none", "slip 1 %", "flat profile"):
        return x
    raise ValueError(f"unknown complication {name!r}")


def synthetic_case(name: str, fault: str, max_iterations: int, seed: int, model: FitModel) -> dict:
    """Simulate one complicated recording, fit it from its truth, split the final loss."""
    log(f"{fault} race, {name}:")
    x = complicate(name, fault, np.random.default_rng([seed, COMPLICATIONS.index(name)]))
    opts = model.options(start=(WIDTH, DEPTH), n_starts=1, max_iterations=max_iterations)
    fit = _fit(x, FS, RPM, fault, model, opts)
    out = {"case": name, "part": "synthetic", "fault": fault, "rpm": RPM, "nominal_width": WIDTH}
    out.update(_result(fit, WIDTH, model.weights()))
    log(f"  -> loss {fit.loss:.4g}, width {fit.width * 1e3:.3f} mm, shares {_shares(out)}")
    return out


def _shares(r: dict) -> str:
    return " / ".join(f"{100 * r['share_by_group'][g]:.0f}" for g in GROUPS)


def _ratio_range(values: list[float]) -> str:
    v = np.asarray([x for x in values if np.isfinite(x) and x > 0])
    if v.size == 0:
        return "-"
    lo, med, hi = np.min(v), np.median(v), np.max(v)
    return f"{lo:.2g} / {med:.2g} / {hi:.2g}"


COLUMNS = ["case", "fault", "fitted", "width mm (err %)", "loss", "share % bands / raw / env"]
COLUMNS += ["bands ratio min / med / max", "raw lines ratio", "envelope lines ratio"]


def _row(r: dict) -> list[str]:
    if "error" in r:
        return [r["case"], r["fault"], r["fitted"], f"failed: {r['error'][:60]}"]
    width = f"{r['width_est'] * 1e3:.3f} ({r['width_err_pct']:+.0f})"
    if r.get("raw_coherence", 1.0) < 1.0:
        width += f", c {r['raw_coherence']:.2g}"
    loss = f"{r['loss']:.3g}" + ("" if r["converged"] else ", not converged")
    ratios = [_ratio_range(r["ratios"][g]) for g in GROUPS]
    return [r["case"], r["fault"], r["fitted"], width, loss, _shares(r), *ratios]


def fitted_label(settings: dict) -> str:
    """The model a run fitted, in a few words: "cwru", with "+ 2-mode path", "+ coherence"."""
    parts = ["cwru"]
    if settings.get("path_modes"):
        direct = "direct + " if settings.get("path_direct") else ""
        parts.append(f"{direct}{settings['path_modes']}-mode path")
    if settings.get("raw_coherence"):
        parts.append("coherence")
    return " + ".join(parts)


def markdown(results: list[dict], settings: dict, info: dict) -> str:
    lines = [
        "# Misfit sources",
        "",
        machine_line(info),
        "The loss at the fit's end split by feature group (share of the three groups' loss, the "
        "errors at the prediction) and each entry's recorded value over the fitted model's "
        "prediction (min / median / max over the group). Fitted: `FitModel.cwru()`, with a "
        "transfer path of that many modes fitted outside the ODE (`TransferPathFit`) or the raw "
        "lines' coherence c fitted (`FitModel(raw_coherence=True)`) where the column says so. "
        "CWRU records: "
        f"speed from the diagnosis, {settings['n_starts']} starts, at most "
        f"{settings['max_iterations']} iterations. Synthetic: the CWRU model's own recordings "
        f"(6205, {RPM:g} rpm, {FS / 1e3:g} kHz, {DURATION:g} s, {WIDTH * 1e3:g} mm x "
        f"{DEPTH * 1e6:g} um, ball profile) with one complication each, fitted with the same "
        f"model from the truth (1 start, at most {settings['synthetic_iterations']} "
        "iterations).",
        "",
        *table(COLUMNS, [_row(r) for r in results]),
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__, "record 130 with 1 start and 2 iterations; outer race, pink 10 dB")
    p.add_argument("--part", choices=("cwru", "synthetic", "both"), default="both")
    p.add_argument("--fault", choices=("outer", "inner", "both"), default="both")
    p.add_argument("--records", type=int, nargs="+", default=None, help="CWRU records")
    p.add_argument("--complications", nargs="+", choices=COMPLICATIONS, default=None)
    p.add_argument("--starts", type=int, default=None, help="CWRU fits (default 5; quick 1)")
    p.add_argument("--max-iterations", type=int, default=None, help="CWRU (25; quick 2)")
    p.add_argument("--synthetic-iterations", type=int, default=None, help="10; quick 2")
    p.add_argument("--seed", type=int, default=7, help="seed of the complications' noise")
    p.add_argument(
        "--raw-coherence",
        action="store_true",
        help="fit the raw lines' coherence too (FitModel(raw_coherence=True))",
    )
    p.add_argument(
        "--path-modes",
        type=int,
        default=0,
        help="fit a transfer path of this many modes outside the ODE too (default 0: none)",
    )
    p.add_argument(
        "--path-direct",
        action="store_true",
        help="give the --path-modes path a direct term (TransferPathFit(direct=True))",
    )
    p.add_argument(
        "--tabulate",
        type=Path,
        nargs="+",
        default=None,
        help="rewrite the table from earlier runs' JSON files (in this order), fitting nothing",
    )
    p.add_argument("--data", type=Path, default=CWRU_DIR, help="folder of the CWRU .mat files")
    args = p.parse_args(argv)
    if args.tabulate:
        runs = [json.loads(path.read_text()) for path in args.tabulate]
        results = [
            {**r, "fitted": r.get("fitted", fitted_label(run["settings"]))}
            for run in runs
            for r in run["results"]
        ]
        settings, info = runs[0]["settings"], runs[0]["machine"]
        md = markdown(results, settings, info)
        payload = {"machine": info, "settings": [run["settings"] for run in runs]}
        write(args, "misfit_sources", md, {**payload, "results": results})
        return 0
    model = fit_model(args)
    quick = args.quick
    options = IdentifyOptions(
        n_starts=args.starts or (1 if quick else 5),
        max_iterations=args.max_iterations or (2 if quick else 25),
    )
    synthetic_iterations = args.synthetic_iterations or (2 if quick else 10)
    faults = (
        ("outer",) if quick else (("inner", "outer") if args.fault == "both" else (args.fault,))
    )
    info = machine()
    log(machine_line(info))
    start = time.perf_counter()
    results = []
    if args.part in ("cwru", "both"):
        records = args.records or ((130,) if quick else RECORDS)
        if not args.data.is_dir():
            log(f"CWRU part skipped: the records are not at {args.data.resolve()}")
            records = ()
        for record in records:
            if CWRU_CATALOG[record].fault not in faults:
                continue
            if not (args.data / f"{record}.mat").is_file():
                log(f"record {record}: absent, skipped")
                continue
            results.append(cwru_case(record, args.data, options, model))
    if args.part in ("synthetic", "both"):
        names = args.complications or (QUICK_COMPLICATIONS if quick else COMPLICATIONS)
        for fault in faults:
            for name in names:
                case = synthetic_case(name, fault, synthetic_iterations, args.seed, model)
                results.append(case)
    settings = {
        "n_starts": options.n_starts,
        "max_iterations": options.max_iterations,
        "synthetic_iterations": synthetic_iterations,
        "seed": args.seed,
        "raw_coherence": args.raw_coherence,
        "path_modes": args.path_modes,
        "path_direct": args.path_direct,
        "quick": quick,
        "total_seconds": time.perf_counter() - start,
    }
    results = [{**r, "fitted": fitted_label(settings)} for r in results]
    md = markdown(results, settings, info)
    write(args, "misfit_sources", md, {"machine": info, "settings": settings, "results": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
