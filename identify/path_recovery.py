"""Recovery through a transfer path the fit is not told: recordings seen through a housing
resonator inside the ODE (`bj.Resonator`, of a seeded random frequency and damping), fitted
with and without a one-mode transfer path (`IdentifyOptions(transfer_path=...)`).

For each case it reports the width's and d_r's error, and the width's Laplace std with the path
free (the marginal std from the full Jacobian: width, d_r and the path's frequency and damping)
against the path fixed at its fitted value (the conditional std from the defect's columns only):
their ratio says how much of the width's information the path's freedom takes away.

    .venv/bin/python identify/path_recovery.py --cases 4 --out /tmp/pr

Writes `path_recovery.json` and `path_recovery.md` under `--out`; progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import bearing_jax as bj
from bearing_jax.identify import Bounds, IdentifyOptions, identify
from bearing_jax.identify.parameters import to_unconstrained
from bearing_jax.identify.problem import Evaluator
from bearing_jax.identify.transfer_path import TransferPathFit, path_to_unconstrained
from bearing_jax.identify.uncertainty import laplace_std

jax.config.update("jax_enable_x64", True)

# The draw: widths 0.2-1.0 mm and d_r 2-6 um (log-uniform), resonators of 2-5 kHz (below the
# features' 0.45 fs at 12 kHz) and 3-8 % damping, on a 1 kg mass (Sawalhi & Randall 2008), so
# its reaction on the housing is in the recording and not in the fitted path.
WIDTH_MM = (0.2, 1.0)
DEPTH_UM = (2.0, 6.0)
RESONATOR_HZ = (2000.0, 5000.0)
RESONATOR_DAMPING = (0.03, 0.08)
FS, RPM = 12_000.0, 1750.0


def draw(n: int, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    faults = ("outer", "inner")
    return [
        {
            "fault": faults[k % 2],
            "width_mm": float(np.exp(rng.uniform(*np.log(WIDTH_MM)))),
            "depth_um": float(np.exp(rng.uniform(*np.log(DEPTH_UM)))),
            "resonator_hz": float(rng.uniform(*RESONATOR_HZ)),
            "resonator_damping": float(rng.uniform(*RESONATOR_DAMPING)),
        }
        for k in range(n)
    ]


def run_case(case: dict, duration: float, max_iterations: int) -> dict:
    kind = bj.OuterRaceDefect if case["fault"] == "outer" else bj.InnerRaceDefect
    defect = kind(width=case["width_mm"] * 1e-3, depth=case["depth_um"] * 1e-6)
    resonator = bj.Resonator(case["resonator_hz"], case["resonator_damping"])
    params = bj.ModelParameters(resonator=resonator)
    x = np.asarray(bj.simulate(defect, rpm=RPM, duration=duration, fs=FS, params=params).signal)
    out = dict(case)
    for label, path in (("plain", None), ("path", TransferPathFit(1))):
        options = IdentifyOptions(transfer_path=path, max_iterations=max_iterations)
        t0 = time.perf_counter()
        fit = identify(x, FS, RPM, fault=case["fault"], options=options)
        out[label] = {
            "width_error": fit.width / defect.width - 1.0,
            "depth_error": fit.depth / defect.depth - 1.0,
            "width_std_rel": fit.width_std / fit.width,
            "loss": fit.loss,
            "converged": fit.converged,
            "seconds": time.perf_counter() - t0,
        }
        if path is not None:
            out[label]["path_hz"] = float(fit.path.frequencies_hz[0])
            out[label]["path_damping"] = float(fit.path.damping_ratios[0])
            out[label]["width_std_fixed_rel"] = _fixed_path_std(x, fit, case["fault"], options)
        print(label, json.dumps(out[label]), file=sys.stderr, flush=True)
    return out


def _fixed_path_std(x, fit, fault: str, options: IdentifyOptions) -> float:
    """The width's Laplace std (relative) at the optimum with the path held: the defect's
    columns of the Jacobian only."""
    bounds = Bounds.for_bearing("6205", fault)
    ev = Evaluator.create(x, FS, RPM, fault, "6205", None, bounds, bj.identify.LossWeights(),
                          options, None)  # fmt: skip
    box = ev.problem.path_box
    u = jnp.concatenate(
        [to_unconstrained(fit.width, fit.depth, bounds), path_to_unconstrained(fit.path, box)]
    )
    _, evaluation, _ = ev.at_prediction(u)
    J, r = np.asarray(evaluation.jacobian), np.asarray(evaluation.residuals)
    width_std, _ = laplace_std(J[:, : bounds.n_params], r, np.asarray(u), bounds)
    return width_std / fit.width


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=4)
    p.add_argument("--duration", type=float, default=1.0)
    p.add_argument("--max-iterations", type=int, default=25)
    p.add_argument("--seed", type=int, default=2024)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = [run_case(c, args.duration, args.max_iterations) for c in draw(args.cases, args.seed)]
    (args.out / "path_recovery.json").write_text(json.dumps(rows, indent=1))
    lines = [
        "| fault | width mm | d_r um | resonator kHz | width err (no path) | width err (path) |"
        " d_r err (path) | fitted kHz | width std free / fixed | loss no path / path |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        a, b = r["plain"], r["path"]
        lines.append(
            f"| {r['fault']} | {r['width_mm']:.3f} | {r['depth_um']:.2f} |"
            f" {r['resonator_hz'] / 1e3:.2f} | {100 * a['width_error']:+.1f} % |"
            f" {100 * b['width_error']:+.1f} % | {100 * b['depth_error']:+.1f} % |"
            f" {b['path_hz'] / 1e3:.2f} | {100 * b['width_std_rel']:.2g} % /"
            f" {100 * b['width_std_fixed_rel']:.2g} % | {a['loss']:.3g} / {b['loss']:.3g} |"
        )
    (args.out / "path_recovery.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
