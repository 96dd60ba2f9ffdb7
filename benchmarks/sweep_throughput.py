"""Batched throughput: width/depth configurations at once, per configuration.

float64, 1750 rpm, 0.01 deg step, outer-race defects on a width x depth grid (64 by
default). Measured in the same run, interleaved: `simulate` of a batch (the batch-minor loop that
`sweep` uses: called directly, split over every host device, float64 and float32; under one
jit on one device, with and without 512-bit vectors), `simulate` vmapped (single-kernel CPU loop
on and off, and float32), one trajectory of `simulate`, and the numba RK4 loop (softplus and
hard max; one configuration per run, so its rate per configuration is its plain rate).
Run: `python benchmarks/sweep_throughput.py [--quick] [--configs N] [--json PATH]`.
"""

from __future__ import annotations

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

# What --quick leaves out: the runs that add a compilation but no check (the split runs use
# 512-bit vectors; float32 and the per-op kernels are compared in tests/test_batched.py and
# tests/test_speed.py).
QUICK_SKIPS = ("f32", "512-bit", "per-op")


def main(argv=None) -> dict:
    p = C.parser(__doc__.splitlines()[0])
    p.add_argument(
        "--configs", type=int, default=None, help="configurations in the batch (64; --quick 8)"
    )
    args = p.parse_args(argv)
    duration = C.QUICK_DURATION if args.quick else 0.1
    repeats = args.repeats or (1 if args.quick else 3)
    n_configs = args.configs or (C.QUICK_CONFIGS if args.quick else 64)
    info = C.machine()
    C.print_machine(info)

    side = int(np.ceil(np.sqrt(n_configs)))
    widths = np.linspace(0.1e-3, 0.6e-3, side)
    depths = np.linspace(1e-6, 8e-6, side)
    grid = np.array([(w, d) for w in widths for d in depths])[:n_configs]
    kw = dict(rpm=C.RPM, duration=duration, fs=C.FS, settle=0.0, step_rpm=C.RPM)

    def signal(width, depth, dtype, single_kernel=True):
        defect = bj.OuterRaceDefect(width, depth)
        solver = bj.RK4(single_kernel=single_kernel)
        return bj.simulate(defect, dtype=dtype, solver=solver, **kw).signal

    def batched(dtype, single_kernel=True):
        return jax.jit(jax.vmap(lambda w, d: signal(w, d, dtype, single_kernel)))

    w64, d64 = jnp.asarray(grid[:, 0]), jnp.asarray(grid[:, 1])
    w32, d32 = w64.astype(jnp.float32), d64.astype(jnp.float32)
    f64, f32 = batched(jnp.float64), batched(jnp.float32)

    def one(width, depth):
        # Called directly, as solver_speed.py times it (the same compiled program).
        return bj.simulate(bj.OuterRaceDefect(width, depth), dtype=jnp.float64, **kw).signal

    def batch_minor(vector_width=None):
        options = {} if vector_width is None else {"xla_cpu_prefer_vector_width": vector_width}

        def run(w, d):
            sim = bj.simulate(bj.OuterRaceDefect(w, d), dtype=jnp.float64, **kw)
            return sim.signal

        return jax.jit(run, compiler_options=options)

    minor, minor512 = batch_minor(), batch_minor(512)
    f64_per_op = batched(jnp.float64, single_kernel=False)
    # The batch computes what a loop of single runs computes.
    check = np.asarray(f64(w64[:2], d64[:2]))
    for i in range(2):
        ref = np.asarray(one(w64[i], d64[i]))
        err = np.linalg.norm(check[i] - ref) / np.linalg.norm(ref)
        assert err < 1e-10, f"vmapped and single runs differ: {err:.3g}"
    for f in (minor,) if args.quick else (minor, minor512):
        err = np.max(np.abs(np.asarray(f(w64, d64)) - np.asarray(f64(w64, d64))))
        assert err < 1e-10 * np.max(np.abs(check)), f"batch-minor and vmap differ: {err:.3g}"

    def every_core(dtype):
        # Called directly, a batched simulate splits its configurations over every device
        # (one per core: _common sets the host device count), with 512-bit vectors on CPU.
        def run():
            defect = bj.OuterRaceDefect(w64.astype(dtype), d64.astype(dtype))
            return C.block(bj.simulate(defect, dtype=dtype, checks=False, **kw).signal)

        return run

    n_dev = jax.device_count()
    err = np.max(np.abs(np.asarray(every_core(jnp.float64)()) - np.asarray(minor(w64, d64))))
    assert err < 1e-10 * np.max(np.abs(check)), f"split and one-device batch differ: {err:.3g}"
    fns = {
        f"batched simulate {n_configs} f64, {n_dev} devices": every_core(jnp.float64),
        f"batched simulate {n_configs} f32, {n_dev} devices": every_core(jnp.float32),
        f"batched simulate {n_configs} f64": lambda: C.block(minor(w64, d64)),
        f"batched simulate {n_configs} f64 512-bit": lambda: C.block(minor512(w64, d64)),
        f"vmap {n_configs} f64": lambda: C.block(f64(w64, d64)),
        f"vmap {n_configs} f64 per-op kernels": lambda: C.block(f64_per_op(w64, d64)),
        f"vmap {n_configs} f32": lambda: C.block(f32(w32, d32)),
        "single trajectory f64": lambda: C.block(one(w64[0], d64[0])),
    }
    if args.quick:
        fns = {k: v for k, v in fns.items() if not any(s in k for s in QUICK_SKIPS)}
    configs = {k: (n_configs if k.startswith(("vmap", "batched")) else 1) for k in fns}
    n_sub, dt = solver_step(C.RPM, C.FS, C.STEP_DEG, C.OVERSAMPLE)
    n_samples = int(round(duration * C.FS * C.OVERSAMPLE)) + 2 * 24 * C.OVERSAMPLE
    steps = n_samples * n_sub  # per configuration, as simulate runs them
    # --quick leaves out the numba peer: solver_speed.py's quick run checks it (its
    # compilation is the costliest part of a quick run).
    if _peers.numba_available() and not args.quick:
        errs = _peers.check_numba()
        print(f"numba peer agrees with bearing_jax: max rel diff {errs}")
        run = _peers.numba_rk4()
        model = bj.BearingModel.build(bj.OuterRaceDefect(C.WIDTH, C.DEPTH), C.RPM)
        y0, prm = np.asarray(model.initial_state(0.0)), _peers.pack(model)
        fns["numba softplus"] = lambda: run(y0, dt, n_samples, n_sub, prm, False)
        fns["numba hard max"] = lambda: run(y0, dt, n_samples, n_sub, prm, True)
        configs["numba softplus"] = configs["numba hard max"] = 1
    elif not args.quick:
        print("numba not installed (pip install -e '.[bench]'): numba peers skipped")

    timings = C.interleaved(fns, repeats)
    sps = C.steps_per_second()
    per_config = {k: t["median_s"] / configs[k] / steps * sps for k, t in timings.items()}
    ref = per_config.get("numba softplus")
    ref_hard = per_config.get("numba hard max")
    rows = [
        [
            k,
            str(configs[k]),
            f"{v:.4f}",
            f"{v / sps * 1e9:.1f}",
            f"{ref / v:.1f}x" if ref else "n/a",
            f"{ref_hard / v:.1f}x" if ref_hard else "n/a",
        ]
        for k, v in per_config.items()
    ]
    header = [
        "run",
        "configs",
        "s per config-second",
        "ns per step per config",
        "vs numba softplus",
        "vs numba hard max",
    ]
    print(f"\n{duration:g} s simulated per configuration, median of {repeats} (interleaved):")
    print(C.table(rows, header))
    best_f64 = min(
        v for k, v in per_config.items() if k.startswith(("vmap", "batched")) and "f64" in k
    )
    target = ref is not None and ref / best_f64 >= 30.0
    print(f"target (best batched f64 >= 30x the numba loop's rate per configuration): {target}")
    results = {
        "duration_s": duration,
        "configs": n_configs,
        "timings": timings,
        "seconds_per_config_second": per_config,
        "ratios_vs_numba_softplus": {k: ref / v for k, v in per_config.items()} if ref else None,
        "ratios_vs_numba_hard_max": (
            {k: ref_hard / v for k, v in per_config.items()} if ref_hard else None
        ),
        "target_met": bool(target),
    }
    C.write_json(args.json, "sweep_throughput", info, results)
    return results


if __name__ == "__main__":
    main()
