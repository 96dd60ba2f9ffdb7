"""Every core by default: the command line gives JAX one CPU device per core unless the user's
XLA_FLAGS name a count, and a batched `simulate`, identify's multi-start losses and a joint fit's
evaluation split over two forced host devices equal the one-device run (the sweep's two-device
run is tests/test_sweep.py's)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import bearing_jax as bj
from bearing_jax.devices import DEVICE_COUNT_FLAG, host_core_count, xla_flags_with_device_count

REPO = Path(__file__).resolve().parents[1]
WIDTHS = [0.2e-3, 0.3e-3, 0.4e-3]  # m; three configurations: two devices need one row of padding
RPMS = [1730.0, 1750.0, 1797.0]
RUN = dict(duration=0.005, fs=12_000.0, settle=0.002)
# identify's start losses of a tiny outer-race problem, at three starts (two devices: one row of
# padding), and a joint evaluation of two recordings; the same code runs in this process and in
# the two-device one.
START_LOSSES = """
import numpy as np
import bearing_jax as bj
from bearing_jax.identify import IdentifyOptions, LossWeights
from bearing_jax.identify.parameters import Bounds
from bearing_jax.identify.problem import Evaluator, start_losses
x = np.asarray(bj.simulate(bj.OuterRaceDefect(0.4e-3, 3e-6), rpm=1750.0, duration=0.3,
                           fs=12_000.0).signal)
options = IdentifyOptions(sim_duration=0.05, settle=0.02, step_deg=0.02)
evaluator = Evaluator.create(x, 12_000.0, 1750.0, "outer", "6205", None, Bounds(), LossWeights(),
                             options, None)
starts = np.array([[0.0, 0.0], [0.5, -0.5], [-0.3, 0.2]])
losses = evaluator.start_losses(starts)
split = start_losses(starts, evaluator.problem, evaluator.recorded).sharding.device_set
# Two recordings fitted together (identify_many's evaluation): one solver run per device.
from bearing_jax.identify.many import _JointEvaluator
joint = _JointEvaluator((evaluator, evaluator), 2, 0)
sims, joint_ev, _ = joint.evaluate(np.array([0.1, -0.2, 0.3, 0.1]), (evaluator.recorded,) * 2)
joint_devices = {d for sim in sims for d in sim.features.bands.devices()}
"""


def _python(script: str, xla_flags: str | None) -> list[str]:
    """Run `script` in a fresh interpreter (JAX reads XLA_FLAGS once, when it starts) with the
    worktree first on the path; its stdout's lines."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    if xla_flags is not None:
        env["XLA_FLAGS"] = xla_flags
    proc = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(script)],
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
        cwd=REPO,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    return proc.stdout.splitlines()


def test_device_count_is_added_unless_the_flags_name_one():
    assert xla_flags_with_device_count(None, 4) == f"{DEVICE_COUNT_FLAG}=4"
    assert xla_flags_with_device_count(" --xla_foo=1 ", 4) == f"--xla_foo=1 {DEVICE_COUNT_FLAG}=4"
    mine = f"--xla_foo=1 {DEVICE_COUNT_FLAG}=1"
    assert xla_flags_with_device_count(mine, 16) == mine


@pytest.mark.skipif(host_core_count() < 2, reason="one core: nothing to spread over")
def test_command_line_starts_jax_with_a_device_per_core():
    # The command (main() reading sys.argv) sets the flag before JAX starts; main() called with
    # arguments from Python leaves the process alone.
    script = """
        import os, sys
        import bearing_jax.cli as cli
        assert cli.main(["--version"]) == 0
        assert "XLA_FLAGS" not in os.environ
        sys.argv = ["bearing-jax", "frequencies", "--rpm", "1750"]
        assert cli.main() == 0
        import jax
        print(jax.device_count(), os.environ["XLA_FLAGS"])
        """
    count, flags = _python(script, None)[-1].split()
    assert int(count) == host_core_count()
    assert flags == f"{DEVICE_COUNT_FLAG}={host_core_count()}"


def test_user_device_count_is_kept_and_two_devices_equal_one(tmp_path):
    # With the user's own count (2), the command line keeps it, and a batched simulate,
    # identify's start losses and a joint fit's two solver runs use both devices with the
    # one-device numbers, the odd batch padded and the padding dropped.
    one = bj.simulate(bj.OuterRaceDefect(np.asarray(WIDTHS), 3e-6), rpm=np.asarray(RPMS), **RUN)
    assert len(one.signal.sharding.device_set) == 1
    out = tmp_path / "two.npz"
    script = f"""
        import os, sys
        import numpy as np
        import jax
        import bearing_jax as bj
        from bearing_jax.devices import use_every_core
        flags = os.environ["XLA_FLAGS"]
        assert not use_every_core() and os.environ["XLA_FLAGS"] == flags
        assert jax.device_count() == 2, jax.devices()
        sim = bj.simulate(bj.OuterRaceDefect(np.asarray({WIDTHS}), 3e-6),
                          rpm=np.asarray({RPMS}), **{RUN!r})
        jax.config.update("jax_enable_x64", True)
        namespace = {{}}
        exec({START_LOSSES!r}, namespace)
        np.savez({str(out)!r}, signal=sim.signal, outer=sim.outer_displacement, rpm=sim.rpm,
                 losses=namespace["losses"], joint_r=namespace["joint_ev"].residuals,
                 joint_j=namespace["joint_ev"].jacobian)
        print(len(namespace["split"]), len(sim.signal.sharding.device_set),
              len(namespace["joint_devices"]))
        """
    lines = _python(script, f"{DEVICE_COUNT_FLAG}=2")
    assert lines[-1] == "2 2 2"  # the results were computed over both devices
    namespace = {}
    exec(START_LOSSES, namespace)
    with np.load(out) as two:
        np.testing.assert_allclose(two["signal"], one.signal, rtol=1e-12, atol=0)
        np.testing.assert_allclose(two["outer"], one.outer_displacement, rtol=1e-12, atol=0)
        np.testing.assert_array_equal(two["rpm"], one.rpm)
        np.testing.assert_allclose(two["losses"], namespace["losses"], rtol=1e-12, atol=0)
        joint = namespace["joint_ev"]
        np.testing.assert_allclose(two["joint_r"], joint.residuals, rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(two["joint_j"], joint.jacobian, rtol=1e-10, atol=1e-300)
