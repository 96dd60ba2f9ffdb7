"""Time to accuracy: bearing_jax's RK4 against scipy's and diffrax's solvers.

Every method integrates the same model (float64, 1750 rpm, 6205 with a 0.356 mm x 3 um
outer-race defect, from the loaded static equilibrium) and reports its states on the same
48 kHz grid; the housing's vertical acceleration there gives an envelope spectrum, and the
error of a run is the largest relative error of its lines at 1, 2 and 3 x BPFO against a
diffrax Dopri8 reference (rtol 1e-12). Each method runs a ladder of settings (tolerances,
or steps for the fixed-step methods); its time to accuracy is the fastest setting whose
error is within 1e-3. Peers:

- scipy.integrate.solve_ivp, RK45 and LSODA, with a numpy right-hand side (`_peers`);
- diffrax Tsit5 and Dopri5 (adaptive, PID controller) on `bearing_jax.vector_field`;
- diffrax with the classical RK4 tableau at bearing_jax's steps (`_peers.RK4`).

JAX runs are timed after compilation (reported apart), median of the repeats; scipy runs once
per setting. Run: `python benchmarks/vs_scipy_diffrax.py [--quick] [--json PATH]`.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common as C  # noqa: E402
import _peers  # noqa: E402

import bearing_jax as bj  # noqa: E402
from bearing_jax.solver import integrate_diffrax, integrate_rk4, wrap_angles  # noqa: E402

INTERNAL_FS = C.FS * C.OVERSAMPLE  # Hz: the grid every method reports on
TOLERANCE = 1e-3  # relative error of the envelope lines


def line_amplitudes(accel_y: np.ndarray, bpfo: float) -> np.ndarray:
    """Envelope-spectrum amplitudes at 1, 2 and 3 x BPFO of the internal-grid signal."""
    return C.envelope_lines(accel_y, INTERNAL_FS, bpfo)


def main(argv=None) -> dict:
    args = C.parser(__doc__.splitlines()[0]).parse_args(argv)
    duration = C.QUICK_DURATION if args.quick else 0.2
    repeats = args.repeats or (1 if args.quick else 3)
    info = C.machine()
    C.print_machine(info)

    model = bj.BearingModel.build(bj.OuterRaceDefect(C.WIDTH, C.DEPTH), C.RPM)
    model = jax.tree.map(lambda x: jnp.asarray(x) if isinstance(x, float) else x, model)
    y0 = model.initial_state(0.0)
    n = int(round(duration * INTERNAL_FS))
    sample_dt = 1.0 / INTERNAL_FS
    ts = sample_dt * np.arange(1, n + 1)
    bpfo = float(bj.fault_frequencies(model.geometry, C.RPM).bpfo)
    accelerations = jax.jit(jax.vmap(lambda y: model.accelerations(0.0, y)))
    prm = _peers.pack(model)
    print(f"numpy RHS agrees with bearing_jax.vector_field: {_peers.check_numpy_rhs():.2g}")

    def lines(ys) -> np.ndarray:
        return line_amplitudes(np.asarray(accelerations(jnp.asarray(ys)))[:, 3], bpfo)

    # Reference: diffrax Dopri8 at rtol 1e-12 (as the solver tests use).
    ref_fn = jax.jit(
        lambda m, y: integrate_diffrax(m, y, sample_dt, n, diffrax.Dopri8(), rtol=1e-12, atol=1e-16)
    )
    t = time.perf_counter()
    ref_states = np.asarray(C.block(ref_fn(model, y0)))
    print(f"reference (diffrax Dopri8, rtol 1e-12): {time.perf_counter() - t:.1f} s incl. compile")
    ref = lines(ref_states)
    print(f"reference lines at 1-3 x BPFO ({bpfo:.2f} Hz): {ref}")

    def error(ys) -> float:
        return float(np.max(np.abs(lines(ys) - ref) / ref))

    # Steps (deg of shaft rotation) up to one internal sample (0.22 deg at 1750 rpm).
    # --quick: one setting per method, and Tsit5 alone of the adaptive diffrax solvers (Dopri5
    # is the same code path, a compilation of its own).
    adaptive_solvers = {"diffrax Tsit5": diffrax.Tsit5(), "diffrax Dopri5": diffrax.Dopri5()}
    if args.quick:
        steps_deg = [C.STEP_DEG]  # solver_speed.py's loop: the same compiled program
        rtols = [1e-6]
        del adaptive_solvers["diffrax Dopri5"]
    else:
        steps_deg = [0.01, 0.02, 0.04, 0.08, 0.16, 0.22]
        rtols = [1e-4, 1e-5, 1e-6, 1e-7, 1e-8]
    rows: list[dict] = []

    def record(method, setting, seconds, ys, compile_s=None, n_steps=None):
        err = error(ys)
        rows.append(
            {
                "method": method,
                "setting": setting,
                "seconds": seconds,
                "compile_s": compile_s,
                "error": err,
                "steps": n_steps,
            }
        )
        print(f"  {method:<28} {setting:<14} {seconds:8.3f} s  error {err:.2e}")

    def jax_timed(fn, *a):
        t = time.perf_counter()
        out = C.block(fn(*a))
        first = time.perf_counter() - t
        tm = C.time_call(lambda: C.block(fn(*a)), repeats=repeats, warmup=0)
        return out, tm["median_s"], first - tm["median_s"]

    # bearing_jax RK4 (single-kernel loop), and diffrax with the same tableau and steps.
    rk4_dfx = _peers.RK4()
    for step in steps_deg:
        requested = step / 360.0 / (C.RPM / 60.0)
        n_sub = max(1, int(np.ceil(sample_dt / requested - 1e-9)))
        dt = sample_dt / n_sub
        fn = jax.jit(lambda m, y, n_sub=n_sub, dt=dt: integrate_rk4(m, y, dt, n, n_sub))
        ys, sec, comp = jax_timed(fn, model, y0)
        record("bearing_jax RK4", f"{step:g} deg", sec, ys, comp, n * n_sub)

        def dfx(m, y, dt=dt, n_sub=n_sub):
            sol = diffrax.diffeqsolve(
                diffrax.ODETerm(bj.vector_field),
                rk4_dfx,
                t0=0.0,
                t1=ts[-1],
                dt0=dt,
                y0=y,
                args=m,
                saveat=diffrax.SaveAt(ts=jnp.asarray(ts)),
                stepsize_controller=diffrax.ConstantStepSize(),
                max_steps=n * n_sub + 16,
            )
            return jax.vmap(lambda y: wrap_angles(y, m.n_dof))(sol.ys)

        ys, sec, comp = jax_timed(jax.jit(dfx), model, y0)
        record("diffrax RK4 tableau", f"{step:g} deg", sec, ys, comp, n * n_sub)

    # diffrax adaptive: rtol/atol traced, so one compilation serves the ladder.
    for name, solver in adaptive_solvers.items():

        def adaptive(m, y, rtol, atol, solver=solver):
            sol = diffrax.diffeqsolve(
                diffrax.ODETerm(bj.vector_field),
                solver,
                t0=0.0,
                t1=ts[-1],
                dt0=sample_dt / 16,
                y0=y,
                args=m,
                saveat=diffrax.SaveAt(ts=jnp.asarray(ts)),
                stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
                max_steps=20 * n * 22,
            )
            return jax.vmap(lambda y: wrap_angles(y, m.n_dof))(sol.ys), sol.stats["num_steps"]

        fn = jax.jit(adaptive)
        for rtol in rtols:
            tol = (jnp.asarray(rtol), jnp.asarray(rtol * 1e-5))
            (ys, steps), sec, comp = jax_timed(fn, model, y0, *tol)
            record(name, f"rtol {rtol:g}", sec, ys, comp, int(steps))

    # scipy solve_ivp with the numpy right-hand side.
    for method in ("RK45", "LSODA"):
        for rtol in rtols:
            t = time.perf_counter()
            sol = solve_ivp(
                _peers.numpy_rhs,
                (0.0, ts[-1]),
                np.asarray(y0),
                method=method,
                t_eval=ts,
                rtol=rtol,
                atol=rtol * 1e-5,
                args=(prm,),
            )
            sec = time.perf_counter() - t
            ys = sol.y.T.copy()
            ys[:, 8:] = np.mod(ys[:, 8:], 2.0 * np.pi)
            record(f"scipy {method}", f"rtol {rtol:g}", sec, ys, None, int(sol.nfev))

    # Time to accuracy: the fastest setting of each method within TOLERANCE.
    best: dict[str, dict] = {}
    for r in rows:
        if r["error"] <= TOLERANCE and (
            r["method"] not in best or r["seconds"] < best[r["method"]]["seconds"]
        ):
            best[r["method"]] = r
    ours = best.get("bearing_jax RK4")
    table_rows = []
    for method in dict.fromkeys(r["method"] for r in rows):
        b = best.get(method)
        if b is None:
            table_rows.append([method, "none within 1e-3", "n/a", "n/a", "n/a"])
            continue
        ratio = f"{b['seconds'] / ours['seconds']:.1f}x" if ours else "n/a"
        per_s = b["seconds"] / duration
        table_rows.append([method, b["setting"], f"{per_s:.2f}", f"{b['error']:.1e}", ratio])
    print(f"\ntime to accuracy (lines within {TOLERANCE:g} of Dopri8), {duration:g} s simulated:")
    print(
        C.table(
            table_rows,
            ["method", "cheapest setting", "s per simulated s", "error", "time vs bearing_jax"],
        )
    )
    targets = {}
    if ours:
        scipy_best = min(
            (b["seconds"] for m, b in best.items() if m.startswith("scipy")), default=None
        )
        dfx_best = min(
            (b["seconds"] for m, b in best.items() if m.startswith("diffrax")), default=None
        )
        targets["scipy_20x"] = bool(scipy_best is None or scipy_best / ours["seconds"] >= 20.0)
        targets["no_slower_than_diffrax"] = bool(dfx_best is None or dfx_best >= ours["seconds"])
        print(
            f"targets: >= 20x faster than scipy: {targets['scipy_20x']}; "
            f"no slower than diffrax: {targets['no_slower_than_diffrax']}"
        )
    results = {
        "duration_s": duration,
        "tolerance": TOLERANCE,
        "reference_lines": ref.tolist(),
        "runs": rows,
        "time_to_accuracy": best,
        "targets": targets,
    }
    C.write_json(args.json, "vs_scipy_diffrax", info, results)
    return results


if __name__ == "__main__":
    main()
