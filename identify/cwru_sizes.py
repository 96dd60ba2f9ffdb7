"""CWRU defect sizes: fit width and d_r to the real inner- and outer-race records, compare with
the nominal EDM fault diameters (0.007" = 0.178 mm, 0.021" = 0.533 mm).

For each record present in `../shared/data/cwru` (inner race 105-109 and 209, outer race 130-133,
135 and 234; drive-end channel, in g: the loss is free of the transfer path, so units do not
matter), the speed comes from the diagnosis (`diagnose(...).rpm`, the speed whose kinematic
frequencies fit the fault lines, as `bearing-jax identify` does), and width and d_r are fitted in
seven model variants (`bearing_jax.identify.FitModel`):

- `flat`: the paper's model, a flat extra clearance d_r over the width (`FitModel.simulator()`);
- `ball`: d_r capped at the depth a ball can reach into a pit of that width (w^2 / (8 r));
- `flat+res`, `ball+res`: the same with a housing resonator inside the ODE at 3.5 kHz (where
  analyses of the CWRU drive end put its fault resonance), the measured channel then being the
  resonator's acceleration;
- `ball+res+interval`: `ball+res` with the interval prior (`IdentifyOptions.interval_prior`):
  where the record resolves an entry-exit interval, the model-free width it implies enters the
  loss. This is `FitModel.cwru()`, what `bearing-jax identify` fits a CWRU record with;
- `ball+path+interval`: the ball profile, a one-mode transfer path fitted from the record
  itself (no rig's resonance built in) and the interval prior: `FitModel.rig()`;
- `ball+res+interval+jitter`: `FitModel.cwru()` with the impacts' timing jitter fitted too
  (`FitModel(jitter=True)`: the slip of a real bearing, docs/identification.md).

The model-free interval width of every record is tabulated too. `ball+res` is the variant chosen
beforehand as the principled one: the EDM pits are 0.28 mm deep, far deeper than a 7.94 mm ball
can sink into them, so only the ball profile describes their geometry, and the real
accelerometer sees the impacts through a structural resonance near 3-4 kHz
(docs/identification.md), which the band features (400 Hz - 0.45 fs) read.

    .venv/bin/python identify/cwru_sizes.py --out /tmp/cw --readme
    .venv/bin/python identify/cwru_sizes.py --config ball+res --records 130 234
    .venv/bin/python identify/cwru_sizes.py --quick --out /tmp/cw      # one record, smoke test

Writes `cwru_sizes.md` and `cwru_sizes.json` in `--out` (with `--readme` also the section of
that name in identify/README.md); progress on stderr. Exits 0 with a message, writing nothing,
when the data folder is absent.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np
from _study import log, machine, machine_line, parser, table, write  # sibling module

import bearing_jax as bj
from bearing_jax.data import CWRU_CATALOG, load_recording
from bearing_jax.diagnose import diagnose
from bearing_jax.identify import (
    Bounds,
    FitModel,
    IdentifyOptions,
    LossWeights,
    expected_features,
    identify,
    residuals,
)
from bearing_jax.identify.interval import entry_exit_interval

ROOT = Path(__file__).resolve().parents[1]
CWRU_DIR = ROOT / ".." / "shared" / "data" / "cwru"
RECORDS = {"inner": (105, 106, 107, 108, 109, 209), "outer": (130, 131, 132, 133, 135, 234)}
QUICK_RECORDS = (130,)  # the 0.007" outer race at 12 kHz: notebook 03 fits it alike
INCH = 25.4e-3  # m
# The CWRU drive end's fault resonance, 3-4 kHz in analyses of its records (docs/model.md),
# for the variants with a resonator inside the ODE: `FitModel.cwru()`'s.
CWRU_RESONATOR = FitModel.cwru().params
CONFIGS = {
    "flat": FitModel.simulator(),
    "ball": FitModel(profile="ball"),
    "flat+res": FitModel(params=CWRU_RESONATOR),
    "ball+res": FitModel(profile="ball", params=CWRU_RESONATOR),
    "ball+res+interval": FitModel.cwru(),
    "ball+path+interval": FitModel.rig(),
    "ball+res+interval+jitter": dataclasses.replace(FitModel.cwru(), jitter=True),
}
PRINCIPLED = "ball+res"
GROUPS = ("bands", "raw_lines", "envelope_lines")
ORDER_MARGIN = 0.02


def interval_row(record: int, rec) -> dict:
    """The model-free entry-exit interval width of one record (`identify.interval`)."""
    entry = CWRU_CATALOG[record]
    iv = entry_exit_interval(rec.signal, rec.fs, rec.rpm)
    nominal = entry.diameter_in * 25.4e-3
    return {
        "record": record,
        "fault": entry.fault,
        "nominal_mm": nominal * 1e3,
        "fs": rec.fs,
        **iv.as_dict(),
        "width_err_pct": 100.0 * (iv.width_m / nominal - 1.0) if iv.resolved else None,
    }


def interval_markdown(rows: list[dict]) -> str:
    lines = [
        "",
        "Model-free entry-exit interval (`bearing_jax.identify.interval`: whitened squared-envelope"
        " autocorrelation; width = rolling speed x interval; unresolved below 3 samples):",
        "",
    ]
    columns = ["record", "fault", "nominal mm", "fs kHz", "interval ms", "width mm", "err %"]
    cells = []
    for r in rows:
        head = [str(r["record"]), r["fault"], f"{r['nominal_mm']:.3f}", f"{r['fs'] / 1e3:g}"]
        read = ["unresolved", "-", "-"]
        if r["resolved"]:
            read = [f"{r['interval_ms']:.3f}", f"{r['width_mm']:.3f}", f"{r['width_err_pct']:+.0f}"]
        cells.append([*head, *read, f"{r['min_width_mm']:.3f}"])
    return "\n".join(lines + table([*columns, "resolves from mm"], cells)) + "\n"


def _resonator_hz(model: FitModel) -> float | None:
    return None if model.resonator is None else float(model.resonator.frequency_hz)


def fit_record(record: int, config: str, options: IdentifyOptions, data_dir: Path, cache: dict):
    """Diagnose (once per record) and fit one record in one model variant."""
    entry = CWRU_CATALOG[record]
    model = CONFIGS[config]
    if record not in cache:
        rec = load_recording(data_dir / f"{record}.mat", channel="DE")
        found = diagnose(rec.signal, rec.fs, rec.rpm, bearing="6205")
        cache[record] = (rec, found)
        log(
            f'record {record}: {entry.fault} race {entry.diameter_in}", {entry.load_hp} hp, '
            f"{rec.fs / 1e3:g} kHz, {rec.duration_s:.1f} s; diagnosis {found.fault} "
            f"(confidence {found.confidence:.2f}) at {found.rpm:.1f} rpm (file {rec.rpm:.0f})"
        )
    rec, found = cache[record]
    opts = model.options(n_starts=options.n_starts, max_iterations=options.max_iterations)
    nominal = entry.diameter_in * INCH
    out = {
        "record": record,
        "fault": entry.fault,
        "diameter_in": entry.diameter_in,
        "nominal_width": nominal,
        "load_hp": entry.load_hp,
        "fs": rec.fs,
        "rpm_file": rec.rpm,
        "rpm": found.rpm,
        "diagnosis": found.fault,
        "diagnosis_confidence": found.confidence,
        "config": config,
        "profile": model.profile,
        "resonator_hz": _resonator_hz(model),
    }

    def progress(iteration: int, loss: float) -> None:
        log(f"    iteration {iteration}/{opts.max_iterations}  loss {loss:.5g}")

    log(f"  fitting {record} with {config} ...")
    try:
        fit = identify(
            rec.signal,
            rec.fs,
            found.rpm,
            fault=entry.fault,
            bearing="6205",
            params=model.params,
            bounds=model.bounds("6205", entry.fault),
            options=opts,
            progress=progress,
        )
    except Exception as error:  # record the failure and go on with the others
        log(f"    FAILED: {type(error).__name__}: {error}")
        return {**out, "error": f"{type(error).__name__}: {error}"}
    drop = float(bj.max_drop(fit.width, bj.bearing("6205").ball_diameter))
    # Which feature group carries the misfit: the residuals are bands, raw lines, envelope lines.
    # With the errors at the fitted prediction, as the fit takes them.
    reference = expected_features(fit.recorded, fit.simulated, fit.gain, fit.noise)
    res = np.asarray(residuals(fit.recorded, fit.simulated, LossWeights(), reference).residuals)
    sizes = [len(g) for g in fit.recorded.fitted()]
    parts = np.split(res, np.cumsum(sizes)[:-1])
    split = {k: float(np.sum(v**2)) for k, v in zip(GROUPS, parts, strict=True)}
    out.update(
        width_est=fit.width,
        width_std=fit.width_std,
        depth_est=fit.depth,
        depth_std=fit.depth_std,
        # What the ball actually sees: d_r, or (ball profile) at most the reachable drop.
        effective_drop=min(fit.depth, drop) if model.profile == "ball" else fit.depth,
        width_err_pct=100.0 * (fit.width / nominal - 1.0),
        converged=fit.converged,
        iterations=fit.iterations,
        loss=fit.loss,
        seconds=fit.seconds,
        gain=fit.gain,
        loss_by_group=split,
        jitter_us=fit.jitter * 1e6,
        history=[float(v) for v in fit.history],
    )
    log(
        f"  -> width {fit.width * 1e3:.3f} mm (nominal {nominal * 1e3:.3f}, "
        f"{out['width_err_pct']:+.0f} %), d_r {fit.depth * 1e6:.2f} um, loss {fit.loss:.4g}, "
        f"{'converged' if fit.converged else 'NOT converged'}, {fit.seconds:.0f} s"
    )
    return out


def order_checks(results: list[dict]) -> list[dict]:
    """Per variant and fault: is every 0.007" width estimate below every 0.021" one, and is the
    same-load (0 hp, 12 kHz) pair in order? "In order" means smaller by more than
    `ORDER_MARGIN` (relative): two estimates stuck on the same bound are a tie, not an order."""
    checks = []
    for config in dict.fromkeys(r["config"] for r in results):
        for fault, pair in (("inner", (105, 209)), ("outer", (130, 234))):
            ok = [r for r in results if r["config"] == config and r["fault"] == fault]
            ok = [r for r in ok if "error" not in r]
            small = [r["width_est"] for r in ok if r["diameter_in"] == 0.007]
            large = [r["width_est"] for r in ok if r["diameter_in"] == 0.021]
            if not small or not large:
                continue
            by_record = {r["record"]: r["width_est"] for r in ok}
            same_load = (
                _below(by_record[pair[0]], by_record[pair[1]])
                if pair[0] in by_record and pair[1] in by_record
                else None
            )
            checks.append(
                {
                    "config": config,
                    "fault": fault,
                    "all_0.007_below_0.021": _below(max(small), min(large)),
                    "n_0.007_below_0.021": sum(_below(w, min(large)) for w in small),
                    "n_0.007": len(small),
                    "pair": list(pair),
                    "same_load_pair_in_order": same_load,
                }
            )
    return checks


def _below(a: float, b: float) -> bool:
    return a < b * (1.0 - ORDER_MARGIN)


def _at_bound(width: float, fault: str) -> bool:
    lo, hi = Bounds.for_bearing("6205", fault).width
    return width < lo * 1.01 or width > hi * 0.99


def _num(x: float | None, scale: float) -> str:
    """A standard deviation in display units; None (non-finite, from the JSON) reads inf."""
    if x is None or not math.isfinite(x):
        return "inf"
    x *= scale
    return f"{x:.2f}" if abs(x) < 100 else f"{x:.2g}"


def _groups(r: dict) -> str:
    split = r.get("loss_by_group")
    return "/".join(f"{split[g]:.3g}" for g in GROUPS) if split else "-"


def _yes(v) -> str:
    return "n/a" if v is None else ("yes" if v else "NO")


COLUMNS = ["record", "fault", "nominal mm", "load hp", "fs kHz", "rpm", "variant"]
COLUMNS += ["width mm +- std", "err %", "d_r um +- std", "drop um", "converged", "iters"]
COLUMNS += ["loss (bands/raw/env)", "s"]


def _row(r: dict) -> list[str]:
    """One fit's cells of the table (`COLUMNS`)."""
    head = [str(r["record"]), r["fault"], f"{r['nominal_width'] * 1e3:.3f}", str(r["load_hp"])]
    head += [f"{r['fs'] / 1e3:g}", f"{r['rpm']:.1f}", r["config"]]
    if "error" in r:
        return [*head, f"failed: {r['error'][:60]}"]
    bound = " (bound)" if _at_bound(r["width_est"], r["fault"]) else ""
    width = f"{r['width_est'] * 1e3:.3f}{bound} +- {_num(r['width_std'], 1e3)}"
    depth = f"{r['depth_est'] * 1e6:.2f} +- {_num(r['depth_std'], 1e6)}"
    fit = ["yes" if r["converged"] else "NO", str(r["iterations"])]
    return [*head, width, f"{r['width_err_pct']:+.0f}", depth, f"{r['effective_drop'] * 1e6:.2f}",
            *fit, f"{r['loss']:.3g} ({_groups(r)})", f"{r['seconds']:.0f}"]  # fmt: skip


def _order_row(c: dict) -> list[str]:
    every = f"{_yes(c['all_0.007_below_0.021'])} ({c['n_0.007_below_0.021']} of {c['n_0.007']})"
    pair = f"{c['pair'][0]} < {c['pair'][1]}: {_yes(c['same_load_pair_in_order'])}"
    return [c["config"], c["fault"], every, pair]


def markdown(results: list[dict], checks: list[dict], settings: dict, info: dict) -> str:
    lines = [
        "# CWRU defect sizes",
        "",
        machine_line(info),
        f"Settings: {settings['n_starts']} starts, at most {settings['max_iterations']} "
        f"iterations; variants {', '.join(settings['configs'])} (principled: {PRINCIPLED}); "
        "drive-end channel; speed from the diagnosis.",
        "Width error is against the nominal fault diameter; (bound): the estimate sits on the "
        "search box's edge; `drop` is the effective drop min(d_r, w^2/(8r)) for the ball "
        "profile, d_r for the flat one; the loss is split into its feature groups.",
        "",
        *table(COLUMNS, [_row(r) for r in results]),
    ]
    if checks:
        lines += ["", 'Order 0.007" < 0.021" of the width estimates:', ""]
        columns = ["variant", "fault", 'every 0.007" below the 0.021"', "same-load pair (0 hp)"]
        lines += table(columns, [_order_row(c) for c in checks])
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__, "records 130, 209; ball+res; 3 iterations")
    p.add_argument("--records", type=int, nargs="+", help="record numbers (default: all present)")
    p.add_argument(
        "--config",
        choices=sorted(CONFIGS),
        action="append",
        help="model variant(s); repeat for several (default: all; quick: ball+res)",
    )
    p.add_argument("--max-iterations", type=int, default=None, help="default 25 (quick: 3)")
    p.add_argument("--starts", type=int, default=None, help="initial guesses (default 5; quick 1)")
    p.add_argument("--data", type=Path, default=CWRU_DIR, help="folder of the CWRU .mat files")
    args = p.parse_args(argv)
    if not args.data.is_dir():
        log(f"skipped: the CWRU records are not at {args.data.resolve()} (../shared/data/cwru)")
        return 0
    quick = args.quick
    wanted = args.records or (QUICK_RECORDS if quick else RECORDS["inner"] + RECORDS["outer"])
    records = [r for r in wanted if (args.data / f"{r}.mat").is_file()]
    for r in wanted:
        if r not in records:
            log(f"record {r}: {args.data / f'{r}.mat'} is absent, skipped")
        elif r not in CWRU_CATALOG or CWRU_CATALOG[r].fault not in ("inner", "outer"):
            p.error(f"record {r} is not an inner- or outer-race record")
    if not records:
        log("skipped: none of the records asked for is present")
        return 0
    configs = args.config or ([PRINCIPLED] if quick else list(CONFIGS))
    options = IdentifyOptions(
        n_starts=args.starts if args.starts is not None else (1 if quick else 5),
        max_iterations=args.max_iterations or (3 if quick else 25),
    )

    info = machine()
    log(machine_line(info))
    start = time.perf_counter()
    cache: dict = {}
    results = [fit_record(r, c, options, args.data, cache) for r in records for c in configs]
    checks = order_checks(results)
    intervals = [interval_row(r, cache[r][0]) for r in records]
    settings = {
        "records": records,
        "configs": configs,
        "n_starts": options.n_starts,
        "max_iterations": options.max_iterations,
        "resonator_hz": _resonator_hz(CONFIGS["ball+res"]),
        "principled": PRINCIPLED,
        "quick": quick,
        "total_seconds": time.perf_counter() - start,
    }
    md = markdown(results, checks, settings, info) + interval_markdown(intervals)
    payload = {"machine": info, "settings": settings, "order_checks": checks}
    write(args, "cwru_sizes", md, {**payload, "results": results, "intervals": intervals})
    return 0


if __name__ == "__main__":
    sys.exit(main())
