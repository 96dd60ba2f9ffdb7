"""Roofline: the arithmetic of one RK4 step against this machine's peak.

Counts the floating-point operations and transcendental calls of one RK4 step of the default
model (6205, outer-race defect, no slip: the loop `simulate` runs), from XLA's cost analysis of
the compiled step: the difference between 2 and 1 fully unrolled steps, so that the set-up
outside the loop cancels. Then measures the machine's peak with an FMA-bound loop (each element
of an L1-resident array goes through a chain of independent-across-elements multiply-adds),
float64 and float32, on one device and split over every host device; and the rate `simulate`
reaches, one trajectory and a batch, as a fraction of that peak. Last, the batch's loop on one
device with the contact as it is and with its softplus replaced by the hard max (the same
model otherwise; a bound, not a model anyone fits): what the contact's exp and log1p cost, and
so the most any cheaper evaluation of them could give.
Run: `python benchmarks/roofline.py [--quick] [--json PATH]`.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common as C  # noqa: E402

import bearing_jax as bj  # noqa: E402
from bearing_jax._kernels import CPU_VECTOR_WIDTH  # noqa: E402
from bearing_jax.contact import three_halves_power  # noqa: E402
from bearing_jax.devices import shard_over_devices  # noqa: E402
from bearing_jax.simulate import _is_float, solver_step  # noqa: E402
from bearing_jax.solver import _rk4_constant_rates, integrate_rk4  # noqa: E402

FMA_CHAINS = 8  # independent multiply-add chains per element: enough to hide the FMA latency
FMA_CHAIN = 64  # multiply-adds per chain and pass: long enough that loads do not count
FMA_PASSES = 500
FMA_ELEMENTS = 2048  # per device: 16 KiB of float64, in L1


class _HardMaxContact(bj.BearingModel):
    """The model with the hard max in place of the contact's softplus: K max(delta, 0)^1.5."""

    def contact_forces(self, y, kinematics):
        _, cos, sin, gap = kinematics
        deflection = (y[0] - y[2]) * cos + (y[1] - y[3]) * sin - gap
        return self.hertz * three_halves_power(jnp.maximum(deflection, 0.0))


def _step_inputs(batch: int | None, dtype, model_class=bj.BearingModel):
    """The model (outer-race defect, one width per configuration), its state and the step."""
    width = 0.356e-3 if batch is None else jnp.full((batch,), 0.356e-3)
    model = model_class.build(bj.OuterRaceDefect(width, 3e-6), C.RPM)
    model = jax.tree.map(lambda x: jnp.asarray(x, dtype) if _is_float(x) else x, model)
    y0 = model.initial_state(0.0)
    if batch is not None:
        y0 = jnp.repeat(y0[:, None], batch, axis=1)
    _, dt = solver_step(C.RPM, C.FS, C.STEP_DEG, C.OVERSAMPLE)
    return model, y0.astype(dtype), dtype(dt)


def step_cost(batch: int | None, dtype) -> dict:
    """XLA's cost analysis of one RK4 step: flops, transcendentals, bytes (per configuration)."""
    model, y0, dt = _step_inputs(batch, dtype)
    n = model.n_dof

    def cost(n_steps):
        def run(z, angles):
            origin = jnp.zeros_like(z)
            return _rk4_constant_rates(model, z, angles, origin, dt, n_steps, True, False)

        compiled = jax.jit(run).lower(y0[: 2 * n], y0[2 * n :]).compile()
        analysis = compiled.cost_analysis()
        analysis = analysis[0] if isinstance(analysis, list) else analysis
        return {k: float(analysis.get(k, 0.0)) for k in ("flops", "transcendentals")}

    one, two = cost(1), cost(2)
    per = 1 if batch is None else batch
    return {k: (two[k] - one[k]) / per for k in one}


def _timed(fn, repeats: int) -> tuple[float, float]:
    """Best wall time and best process CPU time (s) of `fn()` over `repeats` calls after one
    warm-up: CPU time counts the cores the call used, whatever else runs on the machine."""
    fn()
    wall = cpu = np.inf
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall, cpu = min(wall, time.perf_counter() - t), min(cpu, time.process_time() - c)
    return wall, cpu


def fma_peak(dtype, devices, repeats: int) -> dict:
    """Floating-point operations (2 per multiply-add) per second of wall time and per second of
    one core (CPU time) of an FMA-bound loop split over `devices`, compiled as `sweep` is."""
    n = FMA_ELEMENTS * len(devices)
    a, b = dtype(0.999999), dtype(1e-7)

    def one_pass(_, x):
        chains = [x + dtype(1e-3 * i) for i in range(FMA_CHAINS)]
        for _ in range(FMA_CHAIN):
            chains = [c * a + b for c in chains]
        return sum(chains[1:], chains[0]) * dtype(1.0 / FMA_CHAINS)

    def run(x):
        return shard_over_devices(
            lambda x, _: jax.lax.fori_loop(0, FMA_PASSES, one_pass, x), x, None, devices=devices
        )

    options = {"xla_cpu_prefer_vector_width": CPU_VECTOR_WIDTH}
    run = jax.jit(run, compiler_options=options)
    x = jnp.linspace(0.5, 1.0, n, dtype=dtype)
    wall, cpu = _timed(lambda: C.block(run(x)), repeats)
    flops = 2.0 * FMA_CHAINS * FMA_CHAIN * FMA_PASSES * n
    return {"flops_per_s": flops / wall, "flops_per_core_s": flops / cpu}


def simulate_rate(batch: int, repeats: int, duration: float) -> dict:
    """RK4 steps per second of wall time and of one core (CPU time), per configuration: one
    trajectory under jit (no per-call overhead), a batch called directly (so that it is split
    over every device)."""
    kw = dict(rpm=C.RPM, duration=duration, fs=C.FS, settle=0.0, checks=False)
    if batch == 1:
        one = jax.jit(lambda w: bj.simulate(bj.OuterRaceDefect(w, C.DEPTH), **kw).signal)
        width = jnp.asarray(C.WIDTH)
        wall, cpu = _timed(lambda: C.block(one(width)), repeats)
    else:
        defect = bj.OuterRaceDefect(np.linspace(0.1e-3, 0.6e-3, batch), np.full(batch, C.DEPTH))
        wall, cpu = _timed(lambda: C.block(bj.simulate(defect, **kw).signal), repeats)
    n_sub, _ = solver_step(C.RPM, C.FS, C.STEP_DEG, C.OVERSAMPLE)
    n_internal = int(round(duration * C.FS * C.OVERSAMPLE)) + 2 * 24 * C.OVERSAMPLE
    steps = n_internal * n_sub * batch
    return {"steps_per_s": steps / wall, "steps_per_core_s": steps / cpu}


def contact_share(batch: int, repeats: int, n_samples: int) -> dict:
    """Core-ns per RK4 step and configuration of the batch's loop on one device
    (`integrate_rk4` over `n_samples` internal samples, the single-kernel loop `simulate`
    runs, compiled as `sweep` compiles a batch), softplus contact against the hard max,
    interleaved (best of `repeats` each)."""
    options = {"xla_cpu_prefer_vector_width": CPU_VECTOR_WIDTH}
    n_sub, _ = solver_step(C.RPM, C.FS, C.STEP_DEG, C.OVERSAMPLE)
    fns = {}
    for name, model_class in (("softplus", bj.BearingModel), ("hard max", _HardMaxContact)):
        model, y0, dt = _step_inputs(batch, jnp.float64, model_class)

        def run(y0, model=model, dt=dt):
            return integrate_rk4(model, y0, dt, n_samples, n_sub)

        compiled = jax.jit(run, compiler_options=options)
        fns[name] = lambda compiled=compiled, y0=y0: C.block(compiled(y0))
    best = {k: np.inf for k in fns}
    for f in fns.values():
        f()
    for _ in range(repeats):
        for k, f in fns.items():
            c = time.process_time()
            f()
            best[k] = min(best[k], time.process_time() - c)
    return {k: v / (n_samples * n_sub * batch) * 1e9 for k, v in best.items()}


def main(argv=None) -> dict:
    p = C.parser(__doc__.splitlines()[0])
    args = p.parse_args(argv)
    repeats = args.repeats or (1 if args.quick else 5)
    info = C.machine()
    C.print_machine(info)
    devices = jax.devices()

    batch = C.QUICK_CONFIGS if args.quick else 64
    counts = {"one trajectory f64": step_cost(None, jnp.float64)}
    # --quick counts one step of one trajectory only (the others are the same code at other
    # shapes and dtypes, each a compilation of its own): the batch's rate is then read with
    # the one trajectory's count.
    batch_key = f"batch of {batch} f64, per configuration"
    if not args.quick:
        counts[batch_key] = step_cost(batch, jnp.float64)
        counts["one trajectory f32"] = step_cost(None, jnp.float32)
    print("\nOne RK4 step (XLA cost analysis, 2 unrolled steps minus 1):")
    n_balls = 9
    rows = [
        [k, f"{v['flops']:.0f}", f"{v['flops'] / n_balls:.0f}", f"{v['transcendentals']:.0f}"]
        for k, v in counts.items()
    ]
    print(C.table(rows, ["run", "flops per step", "per ball", "transcendentals"]))

    peaks = {}
    for name, dtype in (("f64", np.float64),) + (() if args.quick else (("f32", np.float32),)):
        peaks[f"{name}, 1 device"] = fma_peak(dtype, devices[:1], repeats)
        if len(devices) > 1:
            peaks[f"{name}, {len(devices)} devices"] = fma_peak(dtype, devices, repeats)
    print("\nPeak of an FMA-bound loop (best of repeats; per core: per second of CPU time):")
    rows = [
        [k, f"{v['flops_per_s'] / 1e9:.1f}", f"{v['flops_per_core_s'] / 1e9:.1f}"]
        for k, v in peaks.items()
    ]
    print(C.table(rows, ["loop", "GFLOP/s", "GFLOP per core-s"]))

    duration = C.QUICK_DURATION if args.quick else 0.05
    runs = {
        "one trajectory f64": (simulate_rate(1, repeats, duration), counts["one trajectory f64"]),
        f"batch of {batch} f64": (
            simulate_rate(batch, repeats, duration),
            counts.get(batch_key, counts["one trajectory f64"]),
        ),
    }
    peak = peaks["f64, 1 device"]["flops_per_core_s"]
    reached = {}
    rows = []
    for k, (rate, cost) in runs.items():
        per_core = rate["steps_per_core_s"] * cost["flops"]
        reached[k] = {**rate, "flops_per_core_s": per_core, "fraction_of_peak": per_core / peak}
        rows.append(
            [
                k,
                f"{1e9 / rate['steps_per_s']:.1f}",
                f"{1e9 / rate['steps_per_core_s']:.1f}",
                f"{per_core / 1e9:.2f}",
                f"{per_core / peak:.2f}",
            ]
        )
    print(f"\nsimulate, {duration:g} s simulated, f64, against the f64 peak of one core:")
    header = ["run", "ns per step (wall)", "core-ns per step", "GFLOP per core-s", "of peak"]
    print(C.table(rows, header))
    n_samples = 50 if args.quick else int(round(duration * C.FS * C.OVERSAMPLE))
    # One device's share of the batch, as a batch split over every device runs it.
    per_device = max(batch // len(devices), 1)
    share = contact_share(per_device, repeats, n_samples)
    print(
        f"\nThe batch's loop on one device ({per_device} configurations, {n_samples} internal "
        "samples), core-ns per step and configuration:"
    )
    rows = [[k, f"{v:.1f}", f"{v / share['softplus']:.2f}"] for k, v in share.items()]
    print(C.table(rows, ["contact", "core-ns per step", "of the softplus contact's"]))
    results = {
        "step_cost": counts,
        "peak": peaks,
        "reached": reached,
        "contact_share": share,
        "devices": len(devices),
    }
    C.write_json(args.json, "roofline", info, results)
    return results


if __name__ == "__main__":
    main()
