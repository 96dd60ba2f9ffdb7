"""Gradient cost: d(loss)/d(width, depth) against the forward run, and reverse-mode memory.

The loss is the mean square of the simulated signal (float64, 1750 rpm, 0.01 deg step,
outer-race defect, 1 s simulated by default). Measured in the same run, interleaved: the
forward run, reverse mode (`jax.grad`, checkpointed per internal sample with the contact
stiffness stored, as `simulate` does by default for runs up to a few seconds), reverse mode
recomputing the contact (`bj.RK4(save_contact_stiffness=False)`, as longer runs do) and
forward mode (`jax.jacfwd`, two tangents); the memory XLA assigns to each compiled function
(its temporary buffers), and for reverse mode without checkpointing too.
`--parameters 2,10,50` also times both modes against the forward run for losses of that many
parameters (half of them setting the width, half the depth, each through a fixed random linear
combination: every parameter's tangent then travels through the whole loop, as a fit's would).
Run: `python benchmarks/gradient_cost.py [--quick] [--parameters N,...] [--json PATH]`.
"""

from __future__ import annotations

import resource
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _common as C  # noqa: E402

import bearing_jax as bj  # noqa: E402


def temp_bytes(compiled) -> int | None:
    try:
        return int(compiled.memory_analysis().temp_size_in_bytes)
    except Exception:  # memory_analysis is not offered by every backend
        return None


def by_parameter_count(counts: list[int], kw: dict, repeats: int) -> dict:
    """Reverse and forward mode against the forward run, per number of parameters (process CPU
    time, medians of interleaved repeats)."""
    out = {}
    for n in counts:
        rng = np.random.default_rng(0)
        a = jnp.asarray(0.1 * rng.normal(size=n // 2))
        b = jnp.asarray(0.1 * rng.normal(size=n - n // 2))

        def loss(p, a=a, b=b, n=n):
            width = C.WIDTH * (1.0 + a @ p[: n // 2])
            depth = C.DEPTH * (1.0 + b @ p[n // 2 :])
            sim = bj.simulate(bj.OuterRaceDefect(width, depth), checks=False, **kw)
            return jnp.mean(sim.signal**2)

        p = jnp.zeros(n)
        fns = {
            "forward": jax.jit(loss),
            "reverse": jax.jit(jax.grad(loss)),
            "forward mode": jax.jit(jax.jacfwd(loss)),
        }
        for f in fns.values():
            C.block(f(p))
        g_rev, g_fwd = np.asarray(fns["reverse"](p)), np.asarray(fns["forward mode"](p))
        assert np.max(np.abs(g_rev - g_fwd)) <= 1e-6 * np.max(np.abs(g_fwd))
        times = {k: [] for k in fns}
        for _ in range(repeats):
            for k, f in fns.items():
                t = time.process_time()
                C.block(f(p))
                times[k].append(time.process_time() - t)
        med = {k: float(np.median(v)) for k, v in times.items()}
        out[n] = {k: v / med["forward"] for k, v in med.items() if k != "forward"}
    rows = [[str(n), f"{r['forward mode']:.2f}x", f"{r['reverse']:.2f}x"] for n, r in out.items()]
    print("\nCost vs the forward run by number of parameters (CPU time):")
    print(C.table(rows, ["parameters", "forward mode (jax.jacfwd)", "reverse (jax.grad)"]))
    return out


def main(argv=None) -> dict:
    p = C.parser(__doc__.splitlines()[0])
    p.add_argument(
        "--parameters", default="", help="comma-separated parameter counts (e.g. 2,10,50)"
    )
    args = p.parse_args(argv)
    duration = 0.01 if args.quick else 1.0
    repeats = args.repeats or (1 if args.quick else 3)
    info = C.machine()
    C.print_machine(info)
    kw = dict(rpm=C.RPM, duration=duration, fs=C.FS, settle=0.0, step_rpm=C.RPM)

    def loss(width, depth, checkpoint=True, save_contact_stiffness=None):
        solver = bj.RK4(checkpoint=checkpoint, save_contact_stiffness=save_contact_stiffness)
        sim = bj.simulate(bj.OuterRaceDefect(width, depth), solver=solver, **kw)
        return jnp.mean(sim.signal**2)

    x = (jnp.asarray(C.WIDTH), jnp.asarray(C.DEPTH))
    xv = jnp.stack(x)
    compile_s = {}

    def compiled(name, fn, *a):
        t = time.perf_counter()
        out = jax.jit(fn).lower(*a).compile()
        compile_s[name] = time.perf_counter() - t
        return out

    forward = compiled("forward", loss, *x)
    reverse = compiled("reverse (jax.grad)", jax.grad(loss, argnums=(0, 1)), *x)
    fwd_mode = compiled("forward mode (jax.jacfwd)", jax.jacfwd(lambda v: loss(v[0], v[1])), xv)
    memory = {
        "forward": temp_bytes(forward),
        "reverse (checkpointed)": temp_bytes(reverse),
        "forward mode (jacfwd)": temp_bytes(fwd_mode),
    }
    g_rev = [float(g) for g in reverse(*x)]
    g_fwd = [float(g) for g in fwd_mode(xv)]
    fns = {
        "forward": lambda: C.block(forward(*x)),
        "reverse (jax.grad)": lambda: C.block(reverse(*x)),
        "forward mode (jax.jacfwd)": lambda: C.block(fwd_mode(xv)),
    }
    reverse_runs = [g_rev]
    # --quick leaves out the two reverse-mode variants, each a long compilation (the
    # recomputed contact's gradients are tested against the stored one's in
    # tests/test_grad.py; no-checkpointing is compiled for its memory figure alone).
    if not args.quick:
        lean = compiled(
            "reverse, contact recomputed",
            jax.grad(lambda w, d: loss(w, d, save_contact_stiffness=False), argnums=(0, 1)),
            *x,
        )
        plain = jax.jit(jax.grad(lambda w, d: loss(w, d, False), argnums=(0, 1)))
        memory["reverse, contact recomputed"] = temp_bytes(lean)
        memory["reverse without checkpointing"] = temp_bytes(plain.lower(*x).compile())
        reverse_runs.append([float(g) for g in lean(*x)])
        fns["reverse, contact recomputed"] = lambda: C.block(lean(*x))
    print("compile (trace + XLA): " + ", ".join(f"{k} {v:.1f} s" for k, v in compile_s.items()))
    agree = max(abs(a - b) / abs(b) for g in reverse_runs for a, b in zip(g, g_fwd, strict=True))
    print(f"d loss / d (width, depth): reverse {g_rev}, forward {g_fwd} (rel diff {agree:.2g})")
    assert agree < 1e-6, "reverse and forward mode disagree"

    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    timings = C.interleaved(fns, repeats)
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    base = timings["forward"]["median_s"]
    rows = [[k, f"{t['median_s']:.3f}", f"{t['median_s'] / base:.2f}x"] for k, t in timings.items()]
    print(f"\n{duration:g} s simulated, median of {repeats} (interleaved):")
    print(C.table(rows, ["run", "s", "cost vs forward"]))
    mib = {k: (None if v is None else v / 2**20) for k, v in memory.items()}
    print(
        C.table(
            [[k, "n/a" if v is None else f"{v:.1f}"] for k, v in mib.items()],
            ["compiled function", "XLA temporary buffers (MiB)"],
        )
    )
    print(f"peak RSS of this process: {rss1 / 1024:.0f} MiB (before timing {rss0 / 1024:.0f} MiB)")
    ratios = {k: t["median_s"] / base for k, t in timings.items()}
    best = min(ratios["reverse (jax.grad)"], ratios["forward mode (jax.jacfwd)"])
    rev_mem = memory["reverse (checkpointed)"]
    target_cost = best <= 3.0
    # Memory is judged on the full run (1 s); a quick run's buffers are mostly fixed costs.
    target_mem = (rev_mem is not None and rev_mem < 1e9) if duration >= 1.0 else None
    print(f"target (gradient <= 3x forward): {target_cost} (best of the two modes {best:.2f}x)")
    print(f"target (reverse-mode memory < 1 GB per simulated second): {target_mem}")
    results = {
        "duration_s": duration,
        "timings": timings,
        "cost_vs_forward": ratios,
        "temp_bytes": memory,
        "compile_s": compile_s,
        "peak_rss_mib": rss1 / 1024,
        "gradients": {"reverse": g_rev, "forward": g_fwd},
        "target_cost_met": bool(target_cost),
        "target_memory_met": bool(target_mem),
    }
    if args.parameters:
        counts = [int(c) for c in args.parameters.split(",")]
        results["cost_by_parameter_count"] = by_parameter_count(counts, kw, repeats)
    assert np.isfinite(base)
    C.write_json(args.json, "gradient_cost", info, results)
    return results


if __name__ == "__main__":
    main()
