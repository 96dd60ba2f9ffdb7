"""Smoke tests of the benchmark scripts: each runs in --quick mode and writes its JSON.

No timing is asserted (timings depend on the machine and its load); the scripts themselves
assert that their peers agree with bearing_jax before timing them. That new widths, depths
and speeds do not compile again is tested in test_grad.py."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"
SCRIPTS = {
    "solver_speed": ["seconds_per_simulated_second", "compile_s", "recompiles_for_new_physics"],
    "sweep_throughput": ["seconds_per_config_second", "configs"],
    "gradient_cost": ["cost_vs_forward", "temp_bytes", "gradients"],
    "vs_scipy_diffrax": ["runs", "time_to_accuracy", "reference_lines"],
    "roofline": ["step_cost", "peak", "reached"],
    "fit_speed": ["accuracy", "timing"],
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_benchmark_quick_mode_runs(name, tmp_path):
    out = tmp_path / f"{name}.json"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.run(
        [sys.executable, str(BENCHMARKS / f"{name}.py"), "--quick", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "device:" in proc.stdout and "machine:" in proc.stdout
    payload = json.loads(out.read_text())
    assert payload["benchmark"] == name
    assert payload["machine"]["device"]
    for key in SCRIPTS[name]:
        assert key in payload["results"], key


def test_single_kernel_loop_is_compiled_and_changes_nothing():
    # The single-kernel CPU loop rests on an XLA:CPU attribute (see bearing_jax.solver): check
    # that it still reaches the compiled program, forward and reverse, and that the forward
    # results equal the per-op-kernel loop's to rounding.
    import jax
    import jax.numpy as jnp

    import bearing_jax as bj
    from bearing_jax.solver import integrate_rk4

    def energy(depth, single_kernel):
        model = bj.BearingModel.build(bj.OuterRaceDefect(0.356e-3, depth), 1750.0)
        ys = integrate_rk4(
            model, model.initial_state(0.0), 1e-6, 8, 20, single_kernel=single_kernel
        )
        return jnp.mean(ys[:, 7] ** 2)

    def sweeps(compiled_text):
        # The sub-step loops (while ops of the solver's `advance`), each with whether it
        # sits in a computation called as one kernel: a loop outside one runs each of its
        # fusions as a kernel of its own, several times slower. (XLA:CPU also makes single
        # kernels of small loops of its own, e.g. initial_state's Newton iteration.)
        kernel_call = r'to_apply=(%[\w.\-]+)[^\n]*xla_cpu_small_call="true"'
        tagged = set(re.findall(kernel_call, compiled_text))
        loops = []
        for computation in re.split(r"\n(?=%|ENTRY)", compiled_text):
            name = computation.split(" ", 1)[0]
            for line in computation.splitlines():
                if " while(" in line and "jit(advance)" in line:
                    loops.append((name in tagged, line.split("metadata=")[-1][:160]))
        return loops

    # One loop in a kernel for the forward sweep; reverse mode adds the backward sweep (the
    # sub-steps recomputed and transposed), which must be one kernel too. (That reverse mode's
    # values are right is tested against finite differences in test_grad.py; its per-op-kernel
    # program is not compiled here, the costliest compilation of this test.)
    compiled = {}
    for name, fn, n_sweeps in (("forward", energy, 1), ("reverse", jax.grad(energy), 2)):
        compiled[name] = jax.jit(fn, static_argnums=1).lower(3e-6, True).compile()
        loops = sweeps(compiled[name].as_text())
        assert len(loops) >= n_sweeps and all(in_kernel for in_kernel, _ in loops), loops
    on = float(compiled["forward"](3e-6))
    off = float(jax.jit(energy, static_argnums=1)(3e-6, False))
    assert abs(on - off) <= 1e-12 * abs(off)
