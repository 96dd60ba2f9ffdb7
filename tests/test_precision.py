"""Importing bearing_jax changes no global JAX setting, and float64 stays the default.

Run in fresh interpreters with x64 off (the rest of the suite turns it on in conftest.py).
"""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import bearing_jax as bj

RUN = dict(rpm=1750.0, duration=0.01, fs=12_000.0, settle=0.002)


def _fresh(code: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_import_leaves_x64_off_and_simulate_still_runs_float64():
    out = _fresh(
        f"""
        import json, jax, jax.numpy as jnp
        before = bool(jax.config.jax_enable_x64)
        import bearing_jax as bj
        after_import = bool(jax.config.jax_enable_x64)
        sim = bj.simulate(bj.OuterRaceDefect(0.356e-3, 3e-6), **{RUN!r})
        after_call = bool(jax.config.jax_enable_x64)
        try:
            jax.jit(lambda w: bj.simulate(bj.OuterRaceDefect(w, 3e-6), **{RUN!r}).signal)(3e-4)
            traced_error = ""
        except ValueError as e:
            traced_error = str(e)
        f32 = jax.jit(
            lambda w: bj.simulate(
                bj.OuterRaceDefect(w, 3e-6), dtype=jnp.float32, **{RUN!r}
            ).signal
        )(3e-4)
        print(json.dumps(dict(
            before=before, after_import=after_import, after_call=after_call,
            dtype=str(sim.signal.dtype), signal=[float(x) for x in sim.signal],
            traced_error=traced_error, f32=str(f32.dtype),
        )))
        """
    )
    assert out["before"] is False and out["after_import"] is False and out["after_call"] is False
    assert out["dtype"] == "float64" and out["f32"] == "float32"
    assert "jax_enable_x64" in out["traced_error"] and "float32" in out["traced_error"]
    # The scoped float64 run is the x64 run, bit for bit.
    here = bj.simulate(bj.OuterRaceDefect(0.356e-3, 3e-6), **RUN).signal
    np.testing.assert_array_equal(np.asarray(out["signal"]), np.asarray(here))
