"""Defect-size ladders on a rig of its own: spalls of 2, 5 and 8 degrees of the race, each race,
three speeds, fitted one at a time with the rig model, and whether the three widths come out in
order.

The recordings are the simulator's, built to stand in for a rig the tool was not tuned on: a
6205 at 600, 900 and 1200 rpm sampled at 51.2 kHz, spalls of the ball profile spanning 2, 5 and
8 degrees of the race they sit on (0.82 / 2.05 / 3.28 mm on the outer race, 0.54 / 1.36 /
2.17 mm on the inner), d_r 40 um (deeper than a ball reaches into all but the widest), a
housing resonator inside the ODE that the fit is not told (4.5 kHz, 4 % damping, 1 kg) and
white sensor noise at 20 dB SNR. Each recording is fitted alone with `FitModel.rig()` (the
ball profile, a one-mode transfer path fitted from the recording, the interval prior; what
`bearing-jax identify --model rig` fits) and the default search box, starts and budget.

A ladder (one race at one speed) is in order when each width is larger than the one below it
by more than `ORDER_MARGIN`; its spread is the largest width over the smallest (the truth's:
4.0). Both are what a user with recordings of three fault sizes reads first.

    .venv/bin/python identify/ladder.py --out /tmp/ladder --readme
    .venv/bin/python identify/ladder.py --quick --out /tmp/ladder    # smoke test

Writes `ladder.md` and `ladder.json` into `--out` (with `--readme` also the section `ladder` of
identify/README.md); progress goes to stderr.
"""

from __future__ import annotations

import itertools
import math
import statistics

import numpy as np
from _study import fit_row, log, machine, machine_line, parser, table, write  # sibling module

import bearing_jax as bj
from bearing_jax.defects import defect_type
from bearing_jax.identify import FitModel, IdentifyOptions, identify

BEARING = "6205"
FS = 51_200.0
RPMS = (600.0, 900.0, 1200.0)
DEGREES = (2.0, 5.0, 8.0)
RACES = ("outer", "inner")
DEPTH = 40e-6  # m
PROFILE = FitModel.rig().profile
RESONATOR = bj.Resonator(frequency_hz=4500.0, damping_ratio=0.04)
SNR_DB = 20.0
DURATION_S = 2.0
# The fits' budget: the CLI's defaults; --quick cuts it.
N_STARTS, MAX_ITERATIONS = 5, 25
QUICK = {"races": ("outer",), "rpms": (1200.0,), "degrees": (2.0, 8.0), "duration": 0.5}
QUICK_STARTS, QUICK_ITERATIONS = 1, 3
# "Larger" means larger by more than 2 %: two widths stuck at one value are a tie, not an order.
ORDER_MARGIN = 0.02
# The spread a user can read three sizes from: the largest width between 2 and 8 times the
# smallest (the truth: 8 / 2 = 4).
SPREAD_RANGE = (2.0, 8.0)


def width_of(degrees: float, race: str) -> float:
    """The width (m) of a spall spanning `degrees` of the race at its contact radius."""
    radius = float(defect_type(race)(1e-3, 0.0).race_radius(bj.bearing(BEARING)))
    return math.radians(degrees) * radius


def recording(race: str, rpm: float, degrees: float, duration: float, seed: int) -> np.ndarray:
    """The spall simulated through the resonator, with its sensor noise."""
    defect = defect_type(race)(width_of(degrees, race), DEPTH, profile=PROFILE)
    params = bj.ModelParameters(resonator=RESONATOR)
    sim = bj.simulate(defect, rpm=rpm, duration=duration, fs=FS, params=params, bearing=BEARING)
    return np.asarray(bj.add_sensor_noise(sim.signal, snr_db=SNR_DB, seed=seed))


def run(races, rpms, degrees, duration: float, n_starts: int, max_iterations: int) -> list[dict]:
    model = FitModel.rig()
    options = IdentifyOptions(n_starts=n_starts, max_iterations=max_iterations)
    rows = []
    for race in races:
        for rpm in rpms:
            for deg in degrees:
                seed = len(rows)
                x = recording(race, rpm, deg, duration, seed)
                truth = width_of(deg, race)
                log(f"{race} race, {rpm:g} rpm, {deg:g} deg ({truth * 1e3:.2f} mm): fitting ...")
                settings = dict(bearing=BEARING, model=model, options=options)
                fit = identify(x, FS, rpm, fault=race, **settings)
                rows.append({"race": race, "rpm": rpm, "degrees": deg, **fit_row(fit, truth)})
                err = rows[-1]["width_err_pct"]
                log(f"  -> {fit.width * 1e3:.3f} mm ({err:+.1f} %), loss {fit.loss:.3g}")
    return rows


def ladders(rows: list[dict]) -> list[dict]:
    """Per race and speed: the widths by size, whether they are in order, and their spread."""
    out = []
    for race in dict.fromkeys(r["race"] for r in rows):
        for rpm in dict.fromkeys(r["rpm"] for r in rows if r["race"] == race):
            mine = sorted((r for r in rows if (r["race"], r["rpm"]) == (race, rpm)),
                          key=lambda r: r["degrees"])  # fmt: skip
            widths = [r["width_mm"] for r in mine]
            ordered = all(b > a * (1.0 + ORDER_MARGIN) for a, b in itertools.pairwise(widths))
            spread = widths[-1] / widths[0]
            out.append(
                {
                    "race": race,
                    "rpm": rpm,
                    "widths_mm": widths,
                    "in_order": ordered,
                    "spread": spread,
                    "spread_ok": SPREAD_RANGE[0] <= spread <= SPREAD_RANGE[1],
                }
            )
    return out


def markdown(rows: list[dict], summary: list[dict], settings: dict, info: dict) -> str:
    lines = ["# Size ladders on a rig of its own", "", machine_line(info)]
    lines += [
        f"`ladder.py`: a {BEARING} at {', '.join(f'{r:g}' for r in settings['rpms'])} rpm,"
        f" {FS / 1e3:g} kHz, {settings['duration']:g} s recordings, ball-profile spalls of"
        f" {', '.join(f'{d:g}' for d in settings['degrees'])} degrees of the race, d_r"
        f" {DEPTH * 1e6:g} um, through a {RESONATOR.frequency_hz / 1e3:g} kHz resonator the fit"
        f" is not told, {SNR_DB:g} dB SNR; each fitted alone with the rig model"
        f" (`FitModel.rig()`), {settings['n_starts']} starts, at most"
        f" {settings['max_iterations']} iterations. `s`: the fit's wall time (the first fit of"
        " each race and speed compiles).",
        "",
    ]
    columns = ["race", "rpm", "deg", "width mm", "estimate +- std", "err %", "d_r um", "loss"]
    columns += ["converged", "refined", "s"]
    cells = [
        [
            r["race"],
            f"{r['rpm']:g}",
            f"{r['degrees']:g}",
            f"{r['nominal_mm']:.3f}",
            f"{r['width_mm']:.3f} +- {r['width_std_mm']:.3f}",
            f"{r['width_err_pct']:+.1f}",
            f"{r['depth_um']:.1f}",
            f"{r['loss']:.3g}",
            "yes" if r["converged"] else "NO",
            str(r["refined_starts"]),
            f"{r['seconds']:.0f}",
        ]
        for r in rows
    ]
    lines += table(columns, cells)
    lines += ["", "The ladders (the truth's spread: 4.0):", ""]
    cells = [
        [
            s["race"],
            f"{s['rpm']:g}",
            ", ".join(f"{w:.3f}" for w in s["widths_mm"]),
            "yes" if s["in_order"] else "no",
            f"{s['spread']:.2f}",
            "yes" if s["spread_ok"] else "no",
        ]
        for s in summary
    ]
    columns = ["race", "rpm", "widths mm (small to large)", "in order", "spread", "spread 2-8"]
    lines += table(columns, cells)
    errors = [abs(r["width_err_pct"]) for r in rows]
    in_order = sum(s["in_order"] for s in summary)
    spread_ok = sum(s["in_order"] and s["spread_ok"] for s in summary)
    lines += [
        "",
        f"In order: {in_order} of {len(summary)} ladders; in order with a spread of 2-8:"
        f" {spread_ok} of {len(summary)}. Width within 10 %:"
        f" {sum(e <= 10.0 for e in errors)} of {len(rows)}; median |error|"
        f" {statistics.median(errors):.1f} %.",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    p = parser(__doc__, quick="one race, one speed, two sizes, 1 start, 3 iterations, 0.5 s")
    p.add_argument("--duration", type=float, default=None, help=f"default {DURATION_S:g} s")
    args = p.parse_args()
    if args.quick:
        races, rpms, degrees = QUICK["races"], QUICK["rpms"], QUICK["degrees"]
        n_starts, max_iterations, duration = QUICK_STARTS, QUICK_ITERATIONS, QUICK["duration"]
    else:
        races, rpms, degrees = RACES, RPMS, DEGREES
        n_starts, max_iterations, duration = N_STARTS, MAX_ITERATIONS, DURATION_S
    duration = args.duration or duration
    settings = {"rpms": list(rpms), "degrees": list(degrees), "duration": duration,
                "n_starts": n_starts, "max_iterations": max_iterations}  # fmt: skip
    info = machine()
    rows = run(races, rpms, degrees, duration, n_starts, max_iterations)
    summary = ladders(rows)
    payload = {"machine": info, "settings": settings, "rows": rows, "ladders": summary}
    write(args, "ladder", markdown(rows, summary, settings, info), payload)


if __name__ == "__main__":
    main()
