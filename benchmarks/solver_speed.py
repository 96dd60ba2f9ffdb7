"""One trajectory: wall time per simulated second, bearing_jax against its peers.

float64, 1750 rpm, the paper's 0.01 deg step (1.05 M RK4 steps per simulated second), the
6205 with a 0.356 mm x 3 um outer-race defect. Measured in the same run, interleaved:

- `simulate` end to end (solver, anti-aliasing, decimation), float64 and float32;
- the RK4 loop alone (`integrate_rk4`), with and without the single-kernel CPU loop;
- the hand-written numba RK4 loop of the same equations (softplus contact, and hard max);

plus the compile time of `simulate` and a check that new widths, depths and speeds do not
compile again. Run: `python benchmarks/solver_speed.py [--quick] [--json PATH]`.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common as C  # noqa: E402
import _peers  # noqa: E402

import bearing_jax as bj  # noqa: E402
from bearing_jax.simulate import solver_step  # noqa: E402
from bearing_jax.solver import integrate_rk4  # noqa: E402


class CompileCounter:
    """Counts XLA compilations (jax.monitoring's backend-compile events)."""

    def __init__(self):
        self.count = 0
        self.seconds = 0.0
        jax.monitoring.register_event_duration_secs_listener(self._listen)

    def _listen(self, event, duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            self.count += 1
            self.seconds += duration


def main(argv=None) -> dict:
    args = C.parser(__doc__.splitlines()[0]).parse_args(argv)
    duration = C.QUICK_DURATION if args.quick else 1.0
    repeats = args.repeats or (1 if args.quick else 5)
    info = C.machine()
    C.print_machine(info)
    counter = CompileCounter()

    defect = bj.OuterRaceDefect(C.WIDTH, C.DEPTH)
    kw = dict(rpm=C.RPM, duration=duration, fs=C.FS, settle=0.0)
    n_sub, dt = solver_step(C.RPM, C.FS, C.STEP_DEG, C.OVERSAMPLE)
    n_samples = int(round(duration * C.FS * C.OVERSAMPLE))
    steps = n_samples * n_sub  # RK4 steps of the solver-only runs
    # simulate also runs the filter's guard samples (antialias.HALF_LENGTH on each side).
    sim_steps = (n_samples + 2 * C.OVERSAMPLE * 24 - C.OVERSAMPLE + 2) * n_sub

    def run_simulate(dtype, width=C.WIDTH, depth=C.DEPTH, rpm=C.RPM, **extra):
        d = bj.OuterRaceDefect(width, depth)
        return C.block(bj.simulate(d, dtype=dtype, **{**kw, "rpm": rpm, **extra}).signal)

    # Compile time: the first call of simulate (float64; the program the timings below run),
    # then new widths, depths and speeds (at the same step count) must not compile again.
    before = counter.count, counter.seconds
    t = C.time_call(lambda: run_simulate(jnp.float64), repeats=1, warmup=0)
    compile_s = counter.seconds - before[1]
    first_call_s = t["median_s"]
    before = counter.count
    for w, d, r in [(0.2e-3, 1e-6, 1700.0), (0.5e-3, 5e-6, 1720.0)]:
        run_simulate(jnp.float64, w, d, r, step_rpm=C.RPM)
    recompiles = counter.count - before
    print(
        f"compile: simulate's first call {first_call_s:.2f} s, of which XLA compilation "
        f"{compile_s:.2f} s; new width/depth/speed compiled {recompiles} more time(s)"
    )

    model = bj.BearingModel.build(defect, C.RPM)
    model = jax.tree.map(lambda x: jnp.asarray(x) if isinstance(x, float) else x, model)
    y0 = model.initial_state(0.0)
    # --quick leaves out the per-op-kernel loop: a compilation of its own, and no check
    # (tests/test_speed.py compares the two loops).
    loops = {
        on: jax.jit(lambda m, y, on=on: integrate_rk4(m, y, dt, n_samples, n_sub, single_kernel=on))
        for on in ((True,) if args.quick else (True, False))
    }
    fns = {
        "simulate f64": lambda: run_simulate(jnp.float64),
        "simulate f32": lambda: run_simulate(jnp.float32),
        "integrate_rk4 single kernel": lambda: C.block(loops[True](model, y0)),
    }
    if False in loops:
        fns["integrate_rk4 per-op kernels"] = lambda: C.block(loops[False](model, y0))
    have_numba = _peers.numba_available()
    if have_numba:
        errs = _peers.check_numba()
        print(f"numba peer agrees with bearing_jax: max rel diff {errs}")
        run = _peers.numba_rk4()
        y0n, prm = np.asarray(y0), _peers.pack(model)
        fns["numba softplus"] = lambda: run(y0n, dt, n_samples, n_sub, prm, False)
        fns["numba hard max"] = lambda: run(y0n, dt, n_samples, n_sub, prm, True)
    else:
        print("numba not installed (pip install -e '.[bench]'): numba peers skipped")

    timings = C.interleaved(fns, repeats)
    # Wall time per simulated second as run (simulate's includes its filter's guard samples).
    per_second = {name: tm["median_s"] / duration for name, tm in timings.items()}
    ref = per_second.get("numba hard max")
    rows = []
    for name, s in per_second.items():
        n = sim_steps if name.startswith("simulate") else steps
        us = timings[name]["median_s"] / n * 1e6
        ratio = f"{ref / s:.2f}x" if ref else "n/a"
        rows.append([name, f"{s:.3f}", f"{us:.3f}", ratio])
    header = ["run", "s per simulated s", "us per RK4 step", "speed vs numba hard max"]
    print(f"\none trajectory, {duration:g} s simulated, median of {repeats} (interleaved):")
    print(C.table(rows, header))
    target = per_second["simulate f64"] <= 1.0 and (ref is None or per_second["simulate f64"] < ref)
    print(f"target (<= 1 s per simulated second, faster than numba hard max): {target}")

    results = {
        "duration_s": duration,
        "steps_per_simulated_second": C.steps_per_second(),
        "compile_s": compile_s,
        "first_call_s": first_call_s,
        "recompiles_for_new_physics": recompiles,
        "timings": timings,
        "seconds_per_simulated_second": per_second,
        "ratios_vs_numba_hard_max": {k: ref / v for k, v in per_second.items()} if ref else None,
        "ratios_vs_numba_softplus": (
            {k: per_second["numba softplus"] / v for k, v in per_second.items()}
            if have_numba
            else None
        ),
        "target_met": bool(target),
    }
    # float32: its accuracy loss against float64 on the same run.
    s64 = np.asarray(run_simulate(jnp.float64), dtype=np.float64)
    s32 = np.asarray(run_simulate(jnp.float32), dtype=np.float64)
    bpfo = float(bj.fault_frequencies(model.geometry, C.RPM).bpfo)
    l64, l32 = C.envelope_lines(s64, C.FS, bpfo), C.envelope_lines(s32, C.FS, bpfo)
    f32 = {
        "signal_rel_l2": float(np.linalg.norm(s32 - s64) / np.linalg.norm(s64)),
        "line_rel_errors": (np.abs(l32 - l64) / l64).tolist(),
    }
    print(
        f"float32 against float64: signal rel. L2 error {f32['signal_rel_l2']:.2e}, envelope "
        f"lines at 1-3 x BPFO rel. errors {', '.join(f'{e:.1e}' for e in f32['line_rel_errors'])}"
    )
    results["float32_accuracy"] = f32
    assert math.isfinite(per_second["simulate f64"])
    C.write_json(args.json, "solver_speed", info, results)
    return results


if __name__ == "__main__":
    main()
