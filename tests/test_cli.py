"""The command line (`bearing_jax.cli`), the simulation figure and sensor noise.

Most tests call `main([...])` in-process (fast, output via capsys); one runs the installed
console script to prove the entry point. Simulations are 0.1-0.2 s long to keep this file fast.
"""

from __future__ import annotations

import importlib
import io
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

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
    assert set(freqs) == FREQ_KEYS | {"geometry"} and freqs["geometry"]["name"] == "paper"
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


# ---------------------------------------------------------------------------------------------
# Outputs: new files of the expected kind, checked before the run, written atomically
# ---------------------------------------------------------------------------------------------

SIM_OUTER = ("simulate", "--fault", "outer", "--rpm", "1750", "--duration", "0.1", "-q")


def test_out_refuses_another_extension_and_keeps_the_file(capsys, tmp_path):
    victim = tmp_path / "97.mat"
    victim.write_bytes(b"a CWRU recording")
    code, out, err = run_cli(capsys, *SIM_OUTER, "--out", str(victim), "--overwrite")
    assert code == 2 and "--out" in err and ".npz" in err
    assert victim.read_bytes() == b"a CWRU recording"
    code, _, err = run_cli(
        capsys, *SIM_OUTER, "--out", str(tmp_path / "x.npz"), "--plot", str(victim)
    )
    assert code == 2 and "--plot" in err and ".png" in err
    assert victim.read_bytes() == b"a CWRU recording" and not (tmp_path / "x.npz").exists()


def test_existing_output_needs_overwrite_and_a_failed_write_keeps_it(capsys, tmp_path, monkeypatch):
    import bearing_jax.cli.simulate as cli_simulate

    old = tmp_path / "old.npz"
    old.write_bytes(b"the user's results")
    code, _, err = run_cli(capsys, *SIM_OUTER, "--out", str(old))
    assert code == 2 and "exists" in err and "--overwrite" in err and "Traceback" not in err
    assert old.read_bytes() == b"the user's results"

    def fails_halfway(path, record):
        Path(path).write_bytes(b"half a fi")
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(cli_simulate, "save_record", fails_halfway)
    code, _, err = run_cli(capsys, *SIM_OUTER, "--out", str(old), "--overwrite")
    assert code == 2 and "No space left" in err
    assert old.read_bytes() == b"the user's results"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.npz"]  # no temporary left
    monkeypatch.undo()
    code, _, err = run_cli(capsys, *SIM_OUTER, "--out", str(old), "--overwrite")
    assert code == 0, err
    with np.load(old, allow_pickle=False) as data:
        assert data["signal"].shape == (1200,)


@pytest.mark.parametrize("subcommand", ["simulate", "sweep", "demo"])
def test_unwritable_output_is_refused_before_any_simulation(capsys, tmp_path, subcommand):
    a_file = tmp_path / "a_file"
    a_file.write_text("not a directory")
    argv = {
        "simulate": (*SIM_OUTER, "--out", str(a_file / "x.npz")),
        "sweep": ("sweep", "--fault", "outer", "--widths-mm", "0.2", "--depths-um", "1",
                  "--rpms", "1750", "--duration", "0.1", "--out", str(a_file / "store")),
        "demo": ("demo", "--duration", "0.1", "--out", str(a_file)),
    }[subcommand]  # fmt: skip
    code, out, err = run_cli(capsys, *argv)
    assert code == 2 and "--out" in err and "not a directory" in err
    assert "%" not in err  # no progress bar: nothing ran
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def test_demo_refuses_to_replace_its_files_without_overwrite(capsys, tmp_path):
    (tmp_path / "inner_race.png").write_bytes(b"a figure of the user's")
    code, _, err = run_cli(capsys, "demo", "--duration", "0.1", "--out", str(tmp_path))
    assert code == 2 and "inner_race.png" in err and "--overwrite" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["inner_race.png"]


# ---------------------------------------------------------------------------------------------
# Sizes: seed range, step-count limit (--force), memory
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", ["99999999999999999999999", "-1"])
def test_seed_out_of_range_is_refused_before_running(capsys, tmp_path, seed):
    code, _, err = run_cli(capsys, *SIM_OUTER, "--seed", seed, "--out", str(tmp_path / "x.npz"))
    assert code == 2 and "--seed" in err and str(2**63 - 1) in err.replace("_", "")
    assert not (tmp_path / "x.npz").exists()


def test_step_limit_names_the_count_and_force_lifts_it(capsys, tmp_path, monkeypatch):
    import bearing_jax.cli.simulate as cli_simulate

    code, _, err = run_cli(
        capsys, *SIM_OUTER, "--step-deg", "1e-6", "--out", str(tmp_path / "x.npz")
    )
    assert code == 2 and "1.18e+09 solver steps" in err and "--step-deg" in err
    code, _, err = run_cli(
        capsys, *SIM_OUTER, "--duration", "200", "--out", str(tmp_path / "x.npz")
    )
    assert code == 2 and "2.11e+08 solver steps" in err and "--force" in err
    assert not (tmp_path / "x.npz").exists()
    monkeypatch.setattr(cli_simulate, "MAX_STEPS", 10_000)  # below the 0.1 s run's 1.2e5
    code, _, err = run_cli(capsys, *SIM_OUTER, "--out", str(tmp_path / "x.npz"))
    assert code == 2 and "MAX_STEPS" in err and "--force" in err
    code, _, err = run_cli(capsys, *SIM_OUTER, "--out", str(tmp_path / "x.npz"), "--force")
    assert code == 0, err
    assert (tmp_path / "x.npz").exists()


def test_runs_beyond_memory_are_refused_before_anything_is_written(capsys, tmp_path, monkeypatch):
    simulate_module = importlib.import_module(
        "bearing_jax.simulate"
    )  # the module, not the function
    monkeypatch.setattr(simulate_module, "_physical_memory", lambda: 2**20)  # a 1 MiB machine
    store = tmp_path / "store"
    code, _, err = run_cli(
        capsys, "sweep", "--fault", "outer", "--widths-mm", "0.2", "--depths-um", "1",
        "--rpms", "1750", "--duration", "0.1", "--out", str(store), "--chunk-size", "4",
    )  # fmt: skip
    assert code == 2 and "GiB" in err and "--chunk-size" in err and "--duration" in err
    assert not store.exists()
    code, _, err = run_cli(capsys, *SIM_OUTER, "--out", str(tmp_path / "x.npz"))
    assert code == 2 and "GiB" in err and "--duration" in err and "--fs" in err
    assert sorted(tmp_path.iterdir()) == []


def test_coarse_step_warning_names_the_option(capsys):
    import argparse

    from bearing_jax.cli.simulate import check_run_options

    args = argparse.Namespace(duration=0.1, fs=1000.0, step_deg=0.3, force=False)
    check_run_options(args, 1750.0)
    assert "warning: --step-deg 0.3 is coarser" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# Messages name the option as typed
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, option",
    [
        (("sweep", "--fault", "outer", "--widths-mm", "0.2", "--depths-um", "-1,2",
          "--rpms", "1750"), "--depths-um"),
        (("sweep", "--fault", "outer", "--widths-mm", "0.2", "--depths-um", "1",
          "--rpms", "-1e3,1750"), "--rpms"),
        (("frequencies", "--rpm", "-1e3"), "--rpm"),
        (("frequencies", "--rpm", "-inf"), "--rpm"),
        (("simulate", "--fault", "outer", "--rpm", "1750", "--width-mm", "-.5"), "--width-mm"),
        (("simulate", "--fault", "outer", "--rpm", "1750", "--fs", "1e7"), "--fs"),
        (("simulate", "--fault", "outer", "--rpm", "1750", "--duration", "0.001"), "--duration"),
        (("simulate", "--fault", "outer", "--rpm", "1750", "--depth-um", "5000"), "--depth-um"),
        (("identify", "x.npz", "--fault", "outer", "--starts", "0"), "--starts"),
    ],
)  # fmt: skip
def test_negative_values_and_library_limits_name_the_option(capsys, tmp_path, argv, option):
    if argv[0] in ("sweep", "simulate"):
        argv = argv + ("--out", str(tmp_path / ("x.npz" if argv[0] == "simulate" else "s")))
    code, out, err = run_cli(capsys, *argv)
    assert code == 2 and "Traceback" not in err + out
    last = err.strip().splitlines()[-1]
    assert last.startswith("bearing-jax: error:") and option in last
    assert "expected one argument" not in err
    assert sorted(tmp_path.iterdir()) == []


def test_library_messages_are_translated_to_options(capsys, tmp_path):
    from bearing_jax.cli._common import as_options

    names = {"fs": "--fs", "step_deg": "--step-deg", "rpm_tolerance": "--rpm-tolerance"}
    message = "fs = 1e+07 Hz is above the solver rate (at step_deg = 0.01 and 1750 rpm): lower fs"
    assert as_options(message, names) == (
        "--fs = 1e+07 Hz is above the solver rate (at --step-deg = 0.01 and 1750 rpm): lower --fs"
    )
    assert as_options("'/data/fs/x.csv': bad --fs", names) == "'/data/fs/x.csv': bad --fs"
    t = np.arange(12_000) / 12_000.0
    np.savez(tmp_path / "rec.npz", signal=np.sin(2 * np.pi * 3000 * t), fs=12_000.0, rpm=1750.0)
    code, _, err = run_cli(capsys, "diagnose", str(tmp_path / "rec.npz"), "--rpm-tolerance", "0.5")
    assert code == 2 and "--rpm-tolerance must be" in err and "rpm_tolerance" not in err


def test_argparse_errors_end_in_the_common_prefix(capsys):
    code, _, err = run_cli(
        capsys, "simulate", "--fault", "outer", "--rpm", "fast", "--out", "x.npz"
    )
    assert code == 2
    assert err.strip().splitlines()[-1].startswith("bearing-jax: error: argument --rpm")


@pytest.mark.parametrize("command, how", [("identify", "--overwrite"), ("diagnose", "--overwrite")])
def test_existing_plot_is_refused_before_the_recording_is_read(capsys, tmp_path, command, how):
    figure = tmp_path / "fit.png"
    figure.write_bytes(b"the user's figure")
    argv = [command, str(tmp_path / "missing.npz"), "--plot", str(figure)]
    code, _, err = run_cli(capsys, *argv, *(["--fault", "outer"] if command == "identify" else []))
    last = err.strip().splitlines()[-1]
    assert code == 2 and "--plot" in last and "exists" in last and how in last
    assert figure.read_bytes() == b"the user's figure"


def test_identify_jitter_flag_fits_the_impacts_timing_jitter(tmp_path, monkeypatch, capsys):
    # --jitter hands identify the jitter's search box and the per-window raw lines its closed
    # form describes; without it the fit is the model's own. The result prints the jitter.
    import bearing_jax.identify as identify_package
    from bearing_jax.cli.identify import _print_result
    from bearing_jax.identify.parameters import JITTER_BOUNDS

    path = tmp_path / "x.npz"
    np.savez(path, signal=np.random.default_rng(0).normal(size=6000), fs=12_000.0, rpm=1750.0)
    calls = []

    class Stop(Exception):
        pass

    def fake_identify(*args, **kwargs):
        calls.append(kwargs)
        raise Stop

    monkeypatch.setattr(identify_package, "identify", fake_identify)
    for extra in ([], ["--jitter"]):
        with pytest.raises(Stop):
            main(["identify", str(path), "--fault", "outer", "--force", "-q", *extra])
    plain, jittered = calls
    assert plain["bounds"].jitter is None and plain["options"].coherent_raw_lines is True
    assert jittered["bounds"].jitter == JITTER_BOUNDS
    assert jittered["options"].coherent_raw_lines is False
    capsys.readouterr()
    out = dict(width_mm=0.3, width_std_mm=0.01, depth_um=2.0, depth_std_um=0.2, rpm=1750.0)
    out.update(loss=1.0, converged=True, iterations=3, seconds=1.0, jitter_us=42.0)
    _print_result(out, False)
    assert "jitter 42.0 us" in capsys.readouterr().out
