"""The command line (`bearing_jax.cli`), the simulation figure and sensor noise.

Most tests call `main([...])` in-process (fast, output via capsys); one runs the installed
console script to prove the entry point. Simulations are 0.1-0.2 s long to keep this file fast.
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bearing_jax.cli import SUBCOMMANDS, main
from bearing_jax.cli._common import ProgressBar
from bearing_jax.noise import add_sensor_noise
from bearing_jax.plot import fault_lines, plot_simulation

FREQ_KEYS = {"fr", "ftf", "bpfo", "bpfi", "bsf"}
NPZ_SCALARS = {
    "fs", "rpm", "duration", "fault", "width_m", "depth_m", "bearing", "step_deg",
    "noise_snr_db", "noise_rms", "seed", "version",
}  # fmt: skip


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# ---------------------------------------------------------------------------------------------
# frequencies
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "rpm, bpfo, bpfi", [(1750, 104.3, 158.2), (1772, 105.6, 160.2)]
)  # the seed paper's values for its Table 1 bearing
def test_frequencies_json_matches_paper(capsys, rpm, bpfo, bpfi):
    code, out, err = run_cli(
        capsys, "frequencies", "--bearing", "paper", "--rpm", str(rpm), "--json"
    )
    assert code == 0
    freqs = json.loads(out)
    assert set(freqs) == FREQ_KEYS
    assert round(freqs["bpfo"], 1) == bpfo
    assert round(freqs["bpfi"], 1) == bpfi
    assert freqs["fr"] == pytest.approx(rpm / 60)
    assert freqs["bpfo"] + freqs["bpfi"] == pytest.approx(9 * rpm / 60)  # Z fr


def test_frequencies_table(capsys):
    code, out, _ = run_cli(capsys, "frequencies", "--bearing", "6205", "--rpm", "1797")
    assert code == 0
    # CWRU's published orders for the 6205: BPFO 3.5848, BPFI 5.4152 x fr.
    assert "BPFO" in out and "3.5848 x fr" in out and "5.4152 x fr" in out


def test_every_subcommand_is_listed_and_has_help(capsys):
    code, listing, _ = run_cli(capsys, "--help")
    assert code == 0
    for module in SUBCOMMANDS:
        name = module.__name__.rsplit(".", 1)[-1]
        assert name in listing
        code, out, _ = run_cli(capsys, name, "--help")
        assert code == 0 and f"usage: bearing-jax {name}" in out


# ---------------------------------------------------------------------------------------------
# simulate and demo
# ---------------------------------------------------------------------------------------------


def test_simulate_writes_npz_plot_and_json(capsys, tmp_path):
    out, png = tmp_path / "sim.npz", tmp_path / "sim.png"
    code, stdout, err = run_cli(
        capsys, "simulate", "--fault", "outer", "--rpm", "1750", "--duration", "0.1",
        "--noise-snr-db", "10", "--seed", "3", "--out", str(out), "--plot", str(png), "--json",
    )  # fmt: skip
    assert code == 0, err
    summary = json.loads(stdout)  # stdout is exactly one JSON value
    assert summary["out"] == str(out) and summary["seconds"] > 0 and summary["rms"] > 0
    assert "100%" in err and "elapsed" in err  # the progress bar went to stderr

    with np.load(out, allow_pickle=False) as data:
        assert NPZ_SCALARS | {"signal", "accel_x", "accel_y"} <= set(data.files)
        for key in ("signal", "accel_x", "accel_y"):
            assert data[key].shape == (1200,) and data[key].dtype == np.float64
        for key in NPZ_SCALARS:
            assert data[key].shape == ()
        assert str(data["fault"]) == "outer" and str(data["bearing"]) == "6205"
        assert float(data["width_m"]) == pytest.approx(0.356e-3)
        assert float(data["depth_m"]) == pytest.approx(3e-6)
        assert float(data["fs"]) == 12000 and float(data["rpm"]) == 1750
        assert float(data["noise_snr_db"]) == 10 and math.isnan(float(data["noise_rms"]))
        assert int(data["seed"]) == 3
        clean, noisy = data["accel_y"], data["signal"]
    snr = 10 * np.log10(np.mean(clean**2) / np.mean((noisy - clean) ** 2))
    assert abs(snr - 10.0) < 0.5
    assert summary["rms_clean"] == pytest.approx(np.sqrt(np.mean(clean**2)))
    assert png.stat().st_size > 20_000  # a real figure, not an empty canvas
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulate_text_summary_and_absolute_noise(capsys, tmp_path):
    out = tmp_path / "healthy.npz"
    code, stdout, err = run_cli(
        capsys, "simulate", "--fault", "none", "--rpm", "1750", "--duration", "0.1",
        "--noise-rms", "0.5", "--out", str(out), "--quiet",
    )  # fmt: skip
    assert code == 0, err
    assert err == ""  # --quiet: no progress
    assert f"wrote {out}" in stdout and "m/s^2" in stdout
    with np.load(out, allow_pickle=False) as data:
        noise = data["signal"] - data["accel_y"]
        assert float(data["width_m"]) == 0.0 and float(data["noise_rms"]) == 0.5
    assert np.sqrt(np.mean(noise**2)) == pytest.approx(0.5, rel=0.1)


def test_demo_writes_its_four_files(capsys, tmp_path):
    folder = tmp_path / "demo"  # created by the command
    code, stdout, err = run_cli(capsys, "demo", "--out", str(folder), "--duration", "0.2")
    assert code == 0, err
    names = ("outer_race.npz", "outer_race.png", "inner_race.npz", "inner_race.png")
    for name in names:
        assert (folder / name).stat().st_size > 10_000
        assert str(folder / name) in stdout
    assert "expected BPFO" in stdout and "expected BPFI" in stdout
    assert "strongest envelope line" in stdout
    with np.load(folder / "inner_race.npz", allow_pickle=False) as data:
        assert str(data["fault"]) == "inner" and data["signal"].shape == (2400,)


# ---------------------------------------------------------------------------------------------
# Errors: exit 2, a message naming the parameter, never a traceback
# ---------------------------------------------------------------------------------------------

SIM = ("simulate", "--rpm", "1750", "--duration", "0.1")


@pytest.mark.parametrize(
    "argv, names",
    [
        (("simulate", "--fault", "outer", "--rpm", "1750", "--width-mm", "-1"), "--width-mm"),
        (("simulate", "--fault", "outer", "--rpm", "0"), "--rpm"),
        (("simulate", "--fault", "inner", "--rpm", "1750", "--depth-um", "-3"), "--depth-um"),
        (("simulate", "--fault", "outer", "--rpm", "1750", "--duration", "0"), "--duration"),
        (
            (
                "simulate",
                "--fault",
                "outer",
                "--rpm",
                "1750",
                "--noise-snr-db",
                "10",
                "--noise-rms",
                "1",
            ),
            "--noise",
        ),  # fmt: skip
        (("simulate", "--fault", "cage", "--rpm", "1750"), "--fault"),
        (("simulate", "--fault", "outer", "--rpm", "1750", "--bearing", "6206"), "--bearing"),
        (("simulate", "--fault", "outer", "--rpm", "1750", "--fs", "1e7"), "fs"),
        (("simulate", "--fault", "outer", "--rpm", "1750", "--width-mm", "30"), "width"),
        (("simulate", "--fault", "outer", "--rpm", "fast"), "--rpm"),
        (("frequencies", "--bearing", "paper", "--rpm", "-1750"), "--rpm"),
        (("frequencies", "--bearing", "6206", "--rpm", "1750"), "--bearing"),
        (("demo", "--duration", "-1"), "--duration"),
    ],
)
def test_bad_input_exits_2_naming_the_parameter(capsys, tmp_path, argv, names):
    argv = argv + (("--out", str(tmp_path / "x.npz")) if argv[0] == "simulate" else ())
    if argv[0] == "demo":
        argv = argv + ("--out", str(tmp_path / "demo"))
    code, out, err = run_cli(capsys, *argv)
    assert code == 2
    assert "error:" in err and names in err
    assert "Traceback" not in err + out
    assert not (tmp_path / "x.npz").exists() and not (tmp_path / "demo").exists()


def test_missing_output_directory(capsys, tmp_path):
    missing = tmp_path / "no" / "such" / "dir"
    code, _, err = run_cli(capsys, *SIM, "--fault", "outer", "--out", str(missing / "x.npz"))
    assert code == 2 and "--out" in err and "does not exist" in err
    code, _, err = run_cli(
        capsys, *SIM, "--fault", "outer", "--out", str(tmp_path / "x.npz"),
        "--plot", str(missing / "x.png"),
    )  # fmt: skip
    assert code == 2 and "--plot" in err and not (tmp_path / "x.npz").exists()


def test_help_exits_0(capsys):
    code, out, _ = run_cli(capsys, "simulate", "--help")
    assert code == 0 and "--noise-snr-db" in out and "--width-mm" in out


def test_console_script_entry_point():
    script = shutil.which("bearing-jax", path=os.path.dirname(sys.executable))
    cmd = [script] if script else [sys.executable, "-m", "bearing_jax.cli"]
    cmd += ["frequencies", "--bearing", "paper", "--rpm", "1750", "--json"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    freqs = json.loads(done.stdout)
    assert round(freqs["bpfo"], 1) == 104.3 and round(freqs["bpfi"], 1) == 158.2


# ---------------------------------------------------------------------------------------------
# Progress bar, figure, noise
# ---------------------------------------------------------------------------------------------


def test_progress_bar_without_tty_prints_every_ten_percent():
    stream = io.StringIO()
    bar = ProgressBar("work", stream=stream)
    for k in range(101):
        bar(k / 100)
    bar(0.5)  # out of order: ignored
    bar.finish()
    lines = stream.getvalue().splitlines()
    assert 10 <= len(lines) <= 13
    assert lines[0].startswith("work [") and "0%" in lines[0]
    assert "100%" in lines[-1] and "elapsed" in lines[-1] and "remaining" in lines[-1]
    percents = [int(line.split("]")[1].split("%")[0]) for line in lines]
    assert percents == sorted(percents)


def test_plot_simulation_builds_a_labelled_figure(tmp_path):
    import matplotlib.pyplot as plt

    fs, rpm = 12_000.0, 1750.0
    t = np.arange(6000) / fs
    x = (1 + np.cos(2 * np.pi * 158.0 * t)) * np.sin(2 * np.pi * 3000 * t)
    before = plt.get_fignums()
    fig = plot_simulation(x, fs, rpm, "6205", "inner", tmp_path / "f.png")
    assert plt.get_fignums() == before  # no pyplot state
    ax_t, ax_e = fig.axes[:2]
    assert "m/s²" in ax_t.get_ylabel() and "(s)" in ax_t.get_xlabel()
    assert "m/s²" in ax_e.get_ylabel() and "Hz" in ax_e.get_xlabel()
    texts = {t.get_text() for t in ax_e.texts}
    assert {"BPFI", "2BPFI", "fr", "2fr"} <= texts
    assert (tmp_path / "f.png").stat().st_size > 20_000
    kinds = {line.kind for line in fault_lines("inner", {"fr": 29, "ftf": 11, "bpfo": 104,
                                                         "bpfi": 158, "bsf": 68})}  # fmt: skip
    assert kinds == {"harmonic", "sideband", "shaft"}
    assert [m.label for m in fault_lines("ball", {"fr": 1, "ftf": 1, "bpfo": 1, "bpfi": 1,
                                                   "bsf": 60})][:2] == ["2BSF", "4BSF"]  # fmt: skip


def test_add_sensor_noise_levels_and_errors():
    x = jnp.sin(jnp.linspace(0.0, 200.0, 20_000)) * 3.0
    noisy = add_sensor_noise(x, snr_db=20.0, seed=1)
    snr = 10 * jnp.log10(jnp.mean(x**2) / jnp.mean((noisy - x) ** 2))
    assert abs(float(snr) - 20.0) < 0.1
    n = add_sensor_noise(x, rms=0.2, seed=1) - x
    assert float(jnp.sqrt(jnp.mean(n**2))) == pytest.approx(0.2, rel=0.03)
    # Seeded, and jit-safe with traced level and seed.
    assert jnp.array_equal(
        add_sensor_noise(x, rms=0.2, seed=1), add_sensor_noise(x, rms=0.2, seed=1)
    )
    assert not jnp.array_equal(n, add_sensor_noise(x, rms=0.2, seed=2) - x)
    jitted = jax.jit(lambda x, s, k: add_sensor_noise(x, snr_db=s, seed=k))(x, 20.0, 1)
    assert jnp.allclose(jitted, noisy)
    with pytest.raises(ValueError, match="exactly one"):
        add_sensor_noise(x)
    with pytest.raises(ValueError, match="exactly one"):
        add_sensor_noise(x, snr_db=10.0, rms=1.0)
    with pytest.raises(ValueError, match="rms"):
        add_sensor_noise(x, rms=-1.0)
