"""Severity sweeps (`bearing_jax.sweep`): equal to a loop of `simulate`, sharded equals unsharded,
a killed sweep resumes to the same store, the fault line grows with the defect depth, and the CLI.

One small grid (2 widths x 3 depths x 2 speeds, 0.1 s at 12 kHz, chunks of 4) is run once per
module and shared; the other runs reuse its compiled chunk (same static settings). The store
itself (format, lock, verification, resume): tests/test_sweep_store.py.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import bearing_jax as bj
from bearing_jax.cli import main
from bearing_jax.geometry import fault_frequencies
from bearing_jax.sweep import (
    FEATURES,
    SweepStoreError,
    configurations,
    features,
    load_sweep,
    sweep,
)
from bearing_jax.sweep._kernel import chunk_function

WIDTHS = [0.2e-3, 0.4e-3]  # m
DEPTHS = [1e-6, 3e-6, 6e-6]  # m
RPMS = [1730.0, 1797.0]
RUN = dict(duration=0.1, fs=12_000.0, chunk_size=4, signals=True)
N = len(WIDTHS) * len(DEPTHS) * len(RPMS)  # 12 configurations, 3 chunks of 4


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted, unsharded sweep, with its store."""
    store = tmp_path_factory.mktemp("sweep") / "store"
    result = sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **RUN)
    return result, store


def assert_results_equal(a, b, *, rtol=1e-12):
    for key in FEATURES:
        x, y = getattr(a, key), getattr(b, key)
        if x.dtype == bool:
            np.testing.assert_array_equal(x, y, err_msg=key)
        else:
            np.testing.assert_allclose(x, y, rtol=rtol, atol=0, err_msg=key)


# ---------------------------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------------------------


def test_result_layout(reference):
    result, store = reference
    assert result.shape == (2, 3, 2) and result.grid and result.n_configs == N
    assert result.fault == "outer" and result.step_rpm == max(RPMS)
    w, d, r = result.axes
    np.testing.assert_array_equal(w, WIDTHS)
    np.testing.assert_array_equal(d, DEPTHS)
    np.testing.assert_array_equal(r, RPMS)
    # C order over (width, depth, speed): the gridded configuration reads back its own axes.
    np.testing.assert_array_equal(result.gridded(result.depths)[1, 2, 0], DEPTHS[2])
    np.testing.assert_array_equal(result.gridded(result.rpms)[0, 0, 1], RPMS[1])
    assert result.line_amplitude.shape == (N, 3)
    assert result.signal.shape == (N, 1200) and result.signal.dtype == np.float32
    assert result.finite.all()
    # The store reassembles to the very same result.
    assert_results_equal(load_sweep(store), result, rtol=0)
    np.testing.assert_array_equal(load_sweep(store).signal, result.signal)


def test_sweep_equals_loop_of_simulate(reference):
    """Every configuration equals `simulate(..., step_rpm=max(rpms))` and its features."""
    result, _ = reference
    geometry = bj.bearing("6205")
    for i in range(N):
        width, depth, rpm = result.configs[i]
        sim = bj.simulate(
            bj.OuterRaceDefect(width, depth),
            rpm=rpm,
            step_rpm=max(RPMS),
            duration=RUN["duration"],
            fs=RUN["fs"],
        )
        np.testing.assert_allclose(
            result.signal[i], np.asarray(sim.signal, np.float32), rtol=1e-6, atol=1e-6
        )
        bpfo = fault_frequencies(geometry, rpm).bpfo
        expected = features(sim.signal, RUN["fs"], bpfo, 3)
        for key, value in expected.items():
            np.testing.assert_allclose(
                getattr(result, key)[i], np.asarray(value), rtol=1e-10, err_msg=f"{key} [{i}]"
            )


def test_bpfo_line_grows_with_depth(reference):
    """The outer-race fault line sits at BPFO and grows with d_r at every width and speed."""
    result, _ = reference
    np.testing.assert_allclose(result.fault_hz, 3.5848 * result.rpms / 60, rtol=1e-3)
    # The line found is the BPFO line (within the 10 Hz resolution of a 0.1 s record).
    assert np.all(np.abs(result.line_hz[:, 0] - result.fault_hz) < 10.0)
    amp = result.gridded(result.line_amplitude[:, 0])  # [width][depth][rpm]
    assert np.all(np.diff(amp, axis=1) > 0), amp
    # Noise-free, the line stands far out of the envelope spectrum.
    assert np.all(result.line_prominence_db[:, 0] > 20.0)


def test_sharded_over_two_devices_equals_unsharded(reference, tmp_path):
    """A subprocess with two forced host devices gives the in-process (one device) numbers."""
    result, _ = reference
    rows = [0, 3, 7, 11]  # includes a 1797 rpm configuration, so step_rpm is the same
    np.save(tmp_path / "rows.npy", result.configs[rows])
    script = textwrap.dedent(
        f"""
        import jax, numpy as np
        import bearing_jax as bj
        assert jax.device_count() == 2, jax.devices()
        rows = np.load({str(tmp_path / "rows.npy")!r})
        r = bj.sweep("outer", *rows.T, grid=False, duration=0.1, fs=12000.0, chunk_size=4,
                     signals=True)
        np.savez({str(tmp_path / "sharded.npz")!r}, signal=r.signal,
                 **{{k: getattr(r, k) for k in {FEATURES!r}}})
        print(jax.device_count())
        """
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    proc = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.split()[-1] == "2"
    with np.load(tmp_path / "sharded.npz", allow_pickle=False) as z:
        for key in FEATURES:
            np.testing.assert_allclose(z[key], getattr(result, key)[rows], rtol=1e-12, err_msg=key)
        np.testing.assert_array_equal(z["signal"], result.signal[rows])


# ---------------------------------------------------------------------------------------------
# Store: mismatch
# ---------------------------------------------------------------------------------------------


def test_store_of_another_sweep_is_refused(reference):
    _, store = reference
    other = dict(RUN, duration=0.2)
    with pytest.raises(SweepStoreError, match="duration: store 0.1, now 0.2"):
        sweep("outer", WIDTHS, DEPTHS, RPMS, store=store, **other)
    with pytest.raises(SweepStoreError, match="configs_sha256"):
        sweep("outer", WIDTHS, DEPTHS[:2], RPMS, store=store, **RUN)


def test_not_a_store(tmp_path):
    with pytest.raises(SweepStoreError, match="not a sweep store"):
        load_sweep(tmp_path)
    (tmp_path / "zarr.json").write_text("{not json")
    with pytest.raises(SweepStoreError, match="not a readable Zarr group"):
        load_sweep(tmp_path)
    (tmp_path / "zarr.json").write_text('{"zarr_format": 3, "node_type": "group"}')
    with pytest.raises(SweepStoreError, match="a Zarr group but not a sweep store"):
        sweep("outer", WIDTHS, DEPTHS, RPMS, store=tmp_path, **RUN)


# ---------------------------------------------------------------------------------------------
# Bad grids
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "widths, depths, rpms, message",
    [
        ([], DEPTHS, RPMS, "widths is empty"),
        (WIDTHS, [], RPMS, "depths is empty"),
        (WIDTHS, DEPTHS, [], "rpms is empty"),
        (
            [-1e-4, 2e-4],
            DEPTHS,
            RPMS,
            r"widths must be finite and positive, got -0.0001 \(entry 0\)",
        ),
        ([0.0], DEPTHS, RPMS, "widths must be finite and positive"),
        (WIDTHS, [-1e-6], RPMS, "depths must be finite and zero or positive"),
        (WIDTHS, DEPTHS, [0.0], "rpms must be finite and positive"),
        (WIDTHS, DEPTHS, [float("nan")], "rpms must be finite and positive"),
        (["a", "b"], DEPTHS, RPMS, "widths must be numbers"),
        ([[1e-4, 2e-4]], DEPTHS, RPMS, "1-D sequence"),
        ([20e-3], DEPTHS, RPMS, "wider than the ball spacing"),
    ],
)
def test_bad_grids_are_refused(widths, depths, rpms, message):
    with pytest.raises(ValueError, match=message):
        sweep("outer", widths, depths, rpms, duration=0.1, fs=12_000.0)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="fault must be one of outer, inner, ball"):
        sweep("cage", WIDTHS, DEPTHS, RPMS, duration=0.1, fs=12_000.0)
    with pytest.raises(ValueError, match="chunk_size must be a positive int"):
        sweep("outer", WIDTHS, DEPTHS, RPMS, duration=0.1, fs=12_000.0, chunk_size=0)
    with pytest.raises(ValueError, match="duration must be a positive"):
        sweep("outer", WIDTHS, DEPTHS, RPMS, duration=0.0, fs=12_000.0)
    with pytest.raises(ValueError, match="equal-length"):
        configurations(WIDTHS, DEPTHS, RPMS, grid=False)


def test_explicit_list_of_configurations():
    rows, shape = configurations([1e-4, 2e-4], [1e-6, 0.0], [1797.0, 1730.0], grid=False)
    assert shape == (2,)
    np.testing.assert_array_equal(rows, [[1e-4, 1e-6, 1797.0], [2e-4, 0.0, 1730.0]])
    rows, shape = configurations([1e-4, 2e-4], [1e-6], [1797.0, 1730.0, 1750.0])
    assert shape == (2, 1, 3) and rows.shape == (6, 3)
    np.testing.assert_array_equal(rows[4], [2e-4, 1e-6, 1730.0])


# ---------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------


def test_cli_json(reference, tmp_path, capsys):
    result, _ = reference
    compiled = chunk_function.cache_info().misses
    out = tmp_path / "run"
    # A sub-grid of the reference: same static settings, so the same compiled chunk.
    argv = [
        "sweep", "--fault", "outer", "--widths-mm", "0.2,0.4", "--depths-um", "1,3",
        "--rpms", "1730,1797", "--duration", "0.1", "--fs", "12000", "--chunk-size", "4",
        "--signals", "--out", str(out), "--json",
    ]  # fmt: skip
    code = main(argv)
    stdout, stderr = capsys.readouterr()
    assert code == 0, stderr
    value = json.loads(stdout)
    assert set(value) == {"devices", "shape", "line_amplitude", "seconds", "geometry"}
    assert value["geometry"]["name"] == "6205"
    assert value["devices"] == 1 and value["shape"] == [2, 2, 2] and value["seconds"] > 0
    amp = np.asarray(value["line_amplitude"])  # [width][depth][rpm]
    np.testing.assert_allclose(
        amp, result.gridded(result.line_amplitude[:, 0])[:, :2, :], rtol=1e-12
    )
    assert chunk_function.cache_info().misses == compiled  # no new compilation
    assert "configs" in stderr and "/s" in stderr and "remaining" in stderr
    assert (out / "line_amplitude.png").stat().st_size > 10_000
    assert load_sweep(out).signal.shape == (8, 1200)


@pytest.mark.parametrize(
    "option, value, message",
    [
        ("--widths-mm", "", "--widths-mm is empty"),
        ("--widths-mm", "0.2,abc", "--widths-mm: 'abc' is not a number"),
        ("--widths-mm", "-0.2", "--widths-mm values must be positive, got -0.2"),
        ("--widths-mm", "0", "--widths-mm values must be positive, got 0"),
        ("--depths-um", "1,,3", "--depths-um: empty entry"),
        ("--depths-um", "-1", "--depths-um values must be zero or positive"),
        ("--rpms", "0", "--rpms values must be positive, got 0"),
        ("--rpms", "nan", "--rpms values must be positive"),
    ],
)
def test_cli_bad_grids_exit_2(tmp_path, capsys, option, value, message):
    args = {"--widths-mm": "0.2", "--depths-um": "1", "--rpms": "1797"}
    args[option] = value
    argv = ["sweep", "--fault", "outer", "--duration", "0.1", "--out", str(tmp_path / "o")]
    for k, v in args.items():
        argv.append(f"{k}={v}")
    code = main(argv)
    _, stderr = capsys.readouterr()
    assert code == 2
    assert message in stderr and "Traceback" not in stderr
    assert not (tmp_path / "o").exists()
