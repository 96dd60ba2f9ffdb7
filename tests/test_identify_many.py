"""Several recordings of one rig fitted together: one transfer path shared, one defect each
(`bearing_jax.identify.identify_many`, `bearing-jax identify A B ... --same-rig`)."""

import json

import numpy as np
import pytest

import bearing_jax as bj
from bearing_jax.cli import main
from bearing_jax.identify import IdentifyOptions, TransferPathFit, identify_many

FS, RPM = 12_000.0, 1750.0
# Tiny recordings and budgets: the test checks the joint fit's plumbing, not its accuracy.
SETTINGS = dict(n_starts=2, max_iterations=4, interval_scan=0, sim_duration=0.1)


def _recording(width_mm: float, resonator_hz: float) -> np.ndarray:
    """0.25 s of an outer-race defect seen through a light resonator (the path exactly a mode)."""
    resonator = bj.Resonator(frequency_hz=resonator_hz, damping_ratio=0.04, mass=0.01)
    defect = bj.OuterRaceDefect(width=width_mm * 1e-3, depth=4e-6)
    params = bj.ModelParameters(resonator=resonator)
    return np.asarray(bj.simulate(defect, rpm=RPM, duration=0.25, fs=FS, params=params).signal)


@pytest.fixture(scope="module")
def rig_recordings():
    # Two recordings of one rig (4.2 kHz) and one of another (2.2 kHz).
    return [_recording(0.4, 4200.0), _recording(0.8, 4200.0), _recording(0.6, 2200.0)]


def test_one_path_shared_and_a_recording_of_another_rig_stands_out(rig_recordings):
    options = IdentifyOptions(transfer_path=TransferPathFit(1), **SETTINGS)
    joint = identify_many(rig_recordings, FS, RPM, fault="outer", options=options)
    assert len(joint.results) == 3
    # One path: the rig the most recordings share.
    assert float(joint.path.frequencies_hz[0]) == pytest.approx(4200.0, rel=0.05)
    for result in joint.results:
        assert result.path is joint.path
        assert np.isfinite(result.width) and result.width_std > 0
    same, other = [r.loss for r in joint.results[:2]], joint.results[2].loss
    # The recording of another rig is the one the shared path follows worst (its own loss).
    assert other > max(same)
    assert joint.loss == pytest.approx(sum(r.loss for r in joint.results), rel=1e-6)


def test_cli_same_rig_fits_files_together(tmp_path, capsys, rig_recordings):
    paths = []
    for k, x in enumerate(rig_recordings[:2]):
        paths.append(tmp_path / f"r{k}.npz")
        np.savez(paths[-1], signal=x, fs=FS, rpm=RPM)
    files = [str(p) for p in paths]
    argv = ["identify", *files, "--fault", "outer", "--force", "--starts", "2"]
    # Several files without --same-rig: refused with a message.
    assert main(argv) == 2
    assert "--same-rig" in capsys.readouterr().err
    code = main([*argv, "--same-rig", "--max-iterations", "2", "--json", "-q"])
    out = json.loads(capsys.readouterr().out)
    assert code in (0, 1)
    assert [r["file"] for r in out["recordings"]] == files
    assert all("transfer_path" in r for r in out["recordings"])
