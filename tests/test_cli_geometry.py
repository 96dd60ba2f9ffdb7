"""Every subcommand takes the same bearing: a preset, a TOML bearing file or its dimensions,
and its `--json` output says which geometry it used."""

from __future__ import annotations

import json

import numpy as np
import pytest

import bearing_jax as bj
from bearing_jax.cli import main

# The MFPT rig's bearing as a user would type it (mm, deg).
MFPT_DIMS = ["--balls", "8", "--ball-diameter-mm", "5.969", "--pitch-diameter-mm", "31.623"]


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_frequencies_of_a_bearing_given_by_its_dimensions(capsys):
    code, out, _ = run_cli(capsys, "frequencies", "--rpm", "1500", *MFPT_DIMS, "--json")
    assert code == 0
    result = json.loads(out)
    assert result["bpfo"] == pytest.approx(81.125, rel=1e-3)  # MFPT: 81.125 Hz at 25 Hz
    assert result["geometry"]["balls"] == 8
    assert result["geometry"]["ball_diameter_mm"] == pytest.approx(5.969)


@pytest.mark.parametrize("name", ["MFPT", "mfpt", "UER204", "ka t-6203".replace(" ", "")])
def test_frequencies_of_every_preset_name(capsys, name):
    code, out, _ = run_cli(capsys, "frequencies", "--rpm", "1500", "--bearing", name, "--json")
    assert code == 0
    assert json.loads(out)["geometry"]["name"] == bj.bearing(name).name


def test_frequencies_of_a_bearing_file(capsys, tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text("balls = 8\nball_diameter_mm = 5.969\npitch_diameter_mm = 31.623\n")
    code, out, _ = run_cli(capsys, "frequencies", "--rpm", "1500", "--bearing", str(path), "--json")
    assert code == 0
    result = json.loads(out)
    assert result["geometry"]["name"] == "rig"
    assert result["bpfo"] == pytest.approx(81.125, rel=1e-3)


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--balls", "2", "--ball-diameter-mm", "5", "--pitch-diameter-mm", "30"], "3 balls"),
        (["--balls", "20", "--ball-diameter-mm", "5", "--pitch-diameter-mm", "30"], "overlap"),
        (["--balls", "8", "--ball-diameter-mm", "40", "--pitch-diameter-mm", "30"], "below"),
        (
            [*MFPT_DIMS, "--contact-angle-deg", "50"],
            "contact angle",
        ),
        (["--balls", "8", "--ball-diameter-mm", "5"], "--pitch-diameter-mm"),
        (["--bearing", "6205", "--balls", "8"], "not both"),
        (["--bearing", "6206"], "unknown bearing"),
        (["--bearing", "absent.toml"], "absent.toml"),
    ],
)
def test_impossible_or_incomplete_geometry_exits_2(capsys, argv, words):
    code, _, err = run_cli(capsys, "frequencies", "--rpm", "1500", *argv)
    assert code == 2
    assert words in err and "Traceback" not in err


def test_simulate_and_diagnose_a_bearing_of_another_rig(capsys, tmp_path):
    # An outer-race fault of the MFPT bearing at 1500 rpm: the simulated record carries its
    # geometry, and diagnosing it with the same dimensions names the fault.
    out_path = tmp_path / "mfpt_outer.npz"
    code, out, _ = run_cli(
        capsys, "simulate", "--fault", "outer", "--rpm", "1500", "--duration", "1.0",
        "--fs", "24000", *MFPT_DIMS, "--width-mm", "0.3", "--depth-um", "3",
        "--noise-snr-db", "10", "--out", str(out_path), "--json", "-q",
    )  # fmt: skip
    assert code == 0
    assert json.loads(out)["geometry"]["balls"] == 8
    with np.load(out_path, allow_pickle=False) as z:
        assert int(z["balls"]) == 8
        assert float(z["ball_diameter_m"]) == pytest.approx(5.969e-3)
    code, out, _ = run_cli(capsys, "diagnose", str(out_path), *MFPT_DIMS, "--json")
    assert code == 0
    result = json.loads(out)
    assert result["fault"] == "outer"
    assert result["geometry"]["balls"] == 8
