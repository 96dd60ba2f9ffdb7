"""The paper's frequency tables, and reading them off an envelope spectrum."""

import numpy as np
import pytest

import bearing_jax as bj
from bearing_jax.reproduction import (
    PAPER_RPMS,
    PAPER_TABLES,
    harmonic_rows,
    harmonic_table,
    markdown_table,
    paper_values,
)


@pytest.mark.parametrize("fault", ["outer", "inner"])
@pytest.mark.parametrize("rpm", PAPER_RPMS)
def test_paper_theory_rows_follow_from_its_geometry(fault, rpm):
    # The paper's theoretical rows are k times its rounded fundamental (Eq. for BPFO/BPFI with
    # Table 1's geometry): the "paper" preset must give them back.
    ff = bj.fault_frequencies(bj.bearing("paper"), rpm)
    f0 = float(ff.bpfo if fault == "outer" else ff.bpfi)
    theory = PAPER_TABLES[(fault, rpm)]["theoretical"]
    assert theory[0] == pytest.approx(f0, abs=0.05)
    for k, value in enumerate(theory, start=1):
        assert value == pytest.approx(k * round(f0, 1), abs=0.01)


def _impacts(f0, fs, duration, carrier=3000.0, decay=400.0):
    """Decaying carrier bursts at rate f0 (Hz): an idealised fault signal."""
    t = np.arange(round(duration * fs)) / fs
    phase = np.mod(t * f0, 1.0) / f0  # time since the last impact (s)
    return np.exp(-decay * phase) * np.sin(2 * np.pi * carrier * phase)


@pytest.mark.parametrize("spectrum", ["envelope", "squared"])
@pytest.mark.parametrize("fault", ["outer", "inner"])
def test_harmonic_rows_find_the_fault_lines(fault, spectrum):
    fs, rpm = 12_000.0, 1772.0
    ff = bj.fault_frequencies(bj.bearing("paper"), rpm)
    f0 = float(ff.bpfo if fault == "outer" else ff.bpfi)
    x = _impacts(f0, fs, 1.0)
    rows = harmonic_rows(x, fs, rpm, fault, spectrum=spectrum)
    assert [r.order for r in rows] == [1, 2, 3]
    label = "BPFO" if fault == "outer" else "BPFI"
    assert [r.label for r in rows] == [label, f"2{label}", f"3{label}"]
    for r in rows:
        assert r.theory_hz == pytest.approx(r.order * f0)
        # 1 Hz bins: the Hann interpolation puts the line well inside one bin.
        assert abs(r.deviation_hz) < 0.1
        assert r.prominence_db > 20.0 and r.amplitude > 0.0
        paper = PAPER_TABLES[(fault, rpm)]
        assert r.paper_theoretical_hz == paper["theoretical"][r.order - 1]
        assert r.paper_simulated_hz == paper["simulated"][r.order - 1]
        assert r.paper_experimental_hz == paper["experimental"][r.order - 1]


def test_harmonic_rows_accept_defects_and_other_speeds():
    fs, rpm = 12_000.0, 1500.0
    ff = bj.fault_frequencies(bj.bearing("paper"), rpm)
    x = _impacts(float(ff.bpfi), fs, 1.0)
    rows = harmonic_rows(x, fs, rpm, bj.InnerRaceDefect(width=1.78e-4, depth=1e-6), n=4)
    assert len(rows) == 4 and rows[0].fault == "inner"
    assert all(r.paper_simulated_hz is None for r in rows)  # no paper table at 1500 rpm
    assert paper_values("outer", 1500.0) is None
    table = markdown_table(rows)
    assert table.count("\n") == 2 + 3  # header, rule, four rows
    assert "| inner | 1500 | 4BPFI |" in table and "–" in table


def test_harmonic_rows_of_a_ball_fault_read_2bsf_without_paper_values():
    fs, rpm = 12_000.0, 1750.0
    f0 = 2.0 * float(bj.fault_frequencies(bj.bearing("paper"), rpm).bsf)
    rows = harmonic_rows(_impacts(f0, fs, 1.0), fs, rpm, bj.BallDefect(width=1e-4, depth=1e-6))
    assert [r.label for r in rows] == ["2BSF", "4BSF", "6BSF"]
    assert all(abs(r.deviation_hz) < 0.1 for r in rows)
    assert all(r.paper_simulated_hz is None for r in rows)  # the paper tabulates races only


def test_harmonic_rows_reject_bad_arguments():
    x = np.zeros(1000)
    with pytest.raises(ValueError, match="fault"):
        harmonic_rows(x, 12_000.0, 1750.0, "none")
    with pytest.raises(ValueError, match="fault"):
        harmonic_rows(x, 12_000.0, 1750.0, "cage")
    with pytest.raises(ValueError, match="spectrum"):
        harmonic_rows(x, 12_000.0, 1750.0, "outer", spectrum="cepstrum")
    with pytest.raises(ValueError, match="1-D"):
        harmonic_rows(np.zeros((2, 100)), 12_000.0, 1750.0, "outer")


def test_markdown_table_prints_the_paper_values():
    fs, rpm = 12_000.0, 1750.0
    ff = bj.fault_frequencies(bj.bearing("paper"), rpm)
    rows = harmonic_rows(_impacts(float(ff.bpfo), fs, 1.0), fs, rpm, "outer")
    table = markdown_table(rows)
    lines = table.splitlines()
    assert len(lines) == 5 and lines[1].count("---") == 10
    assert "| 104.3 | 104.2 | 105.0 |" in lines[2]  # paper theory, simulated, experimental
    assert "| 312.9 | 312.6 | 315.1 |" in lines[4]


def test_harmonic_table_puts_sources_beside_the_theory():
    rpm = 1750.0
    paper = PAPER_TABLES[("outer", rpm)]
    table = harmonic_table("outer", rpm, {"experimental": paper["experimental"]})
    assert table.labels == ("BPFO", "2BPFO", "3BPFO")
    np.testing.assert_allclose(
        table.rows["theoretical"], paper["theoretical"], atol=0.1
    )  # k x its rounded fundamental
    assert max(abs(d) for d in table.deviation_percent("experimental")) < 1.0
    assert "| experimental |" in table.to_markdown()
    ball = harmonic_table("ball", rpm, {}, bearing="6205")
    f0 = 2.0 * float(bj.fault_frequencies(bj.bearing("6205"), rpm).bsf)
    assert ball.labels == ("2BSF", "4BSF", "6BSF")
    np.testing.assert_allclose(ball.rows["theoretical"], f0 * np.arange(1, 4))
    with pytest.raises(ValueError, match="2 values for 3 columns"):
        harmonic_table("inner", rpm, {"short": (1.0, 2.0)})
