"""The identification studies in `identify/` run in their `--quick` form and write parseable output.

They are scripts, not a package (`identify` must not be importable: it would shadow the PyPI
`identify`), so they run as subprocesses, as a user would run them. Each `--quick` run fits one
or two recordings with a few iterations: a smoke test of the script, not of the accuracy (that
is what the studies measure, see identify/README.md).
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STUDIES = ROOT / "identify"
CWRU_DIR = ROOT / ".." / "shared" / "data" / "cwru"


def _run(script: str, out: Path, *extra: str) -> subprocess.CompletedProcess:
    """Run a study with `--out out` and `extra` (`--quick` by default); it must exit 0."""
    extra = extra or ("--quick",)
    command = [sys.executable, str(STUDIES / script), "--out", str(out), *extra]
    proc = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{script} failed:\n{proc.stderr[-4000:]}"
    return proc


def test_studies_are_scripts_not_a_package():
    assert not (STUDIES / "__init__.py").exists()


@pytest.mark.slow
def test_synthetic_recovery_quick(tmp_path):
    # With --readme the table also replaces its own section of a README, and nothing else.
    readme = tmp_path / "README.md"
    other = "<!-- begin: cwru_sizes -->\nkept\n<!-- end: cwru_sizes -->"
    section = "<!-- begin: synthetic_recovery -->\nold table\n<!-- end: synthetic_recovery -->"
    readme.write_text(f"# Studies\n\n{section}\n\n{other}\n")
    proc = _run("synthetic_recovery.py", tmp_path, "--quick", "--readme", str(readme))
    md = (tmp_path / "synthetic_recovery.md").read_text()
    text = readme.read_text()
    assert text.startswith("# Studies\n") and "old table" not in text and other in text
    assert "## Synthetic recovery (outer race)" in text and "| # | fs kHz |" in text
    data = json.loads((tmp_path / "synthetic_recovery.json").read_text())
    assert "| # | fs kHz |" in md and "Summary over" in md
    assert data["settings"]["quick"] and data["summary"]["cases"] == len(data["cases"]) >= 1
    for case in data["cases"]:
        assert "error" not in case, case.get("error")
        assert case["width_est"] > 0 and case["depth_est"] > 0 and case["seconds"] > 0
        assert case["history"] and isinstance(case["converged"], bool)
        # The signed error is what the table says it is.
        assert case["width_err_pct"] == pytest.approx(100 * (case["width_est"] / case["width"] - 1))
    assert "case 1/" in proc.stderr  # progress goes to stderr


@pytest.mark.slow
def test_cwru_sizes_quick(tmp_path):
    if not CWRU_DIR.is_dir():
        pytest.skip(f"CWRU records not found at {CWRU_DIR.resolve()} (../shared/data/cwru)")
    _run("cwru_sizes.py", tmp_path)
    md = (tmp_path / "cwru_sizes.md").read_text()
    data = json.loads((tmp_path / "cwru_sizes.json").read_text())
    assert "| record | fault |" in md
    records = {r["record"] for r in data["results"]}
    assert records == {130}
    for r in data["results"]:
        assert "error" not in r, r.get("error")
        assert r["width_est"] > 0 and r["nominal_width"] > 0
        assert r["rpm"] == pytest.approx(r["rpm_file"], rel=0.05)  # the diagnosis' speed
    assert data["order_checks"] == []  # one record: no 0.007 / 0.021 pair to order


def test_cwru_sizes_skips_without_data(tmp_path):
    proc = _run("cwru_sizes.py", tmp_path, "--data", str(tmp_path / "absent"))
    assert "skipped" in proc.stderr
    assert not (tmp_path / "cwru_sizes.json").exists()


@pytest.mark.slow
def test_noise_bias_quick(tmp_path):
    proc = _run("noise_bias.py", tmp_path)
    md = (tmp_path / "noise_bias_outer.md").read_text()
    data = json.loads((tmp_path / "noise_bias_outer.json").read_text())
    assert "| # | fs kHz |" in md and "draws: d_r mean" in md
    assert data["settings"]["quick"] and data["summary"]["n"] == 2
    (case,) = data["cases"]
    assert len(case["depth_err_pct"]) == 2 and case["snr_db"] == 10.0
    # Two different noise draws read differently, and the summary is their mean.
    assert case["depth_err_pct"][0] != case["depth_err_pct"][1]
    assert data["summary"]["mean"] == pytest.approx(sum(case["depth_err_pct"]) / 2)
    assert "draw 1/2" in proc.stderr  # progress goes to stderr


@pytest.mark.slow
def test_coverage_quick_into_its_own_section(tmp_path):
    # --section writes the outputs and the README section of that name and leaves `coverage`.
    readme = tmp_path / "README.md"
    kept = "<!-- begin: coverage -->\n12 kHz table\n<!-- end: coverage -->"
    readme.write_text(f"# Studies\n\n{kept}\n")
    extra = ("--quick", "--warm", "--section", "coverage_q", "--readme", str(readme))
    _run("coverage.py", tmp_path, *extra)
    text = readme.read_text()
    assert kept in text and "<!-- begin: coverage_q -->" in text
    assert "## Coverage of the reported std" in text.split(kept)[1]
    data = json.loads((tmp_path / "coverage_q.json").read_text())
    assert not (tmp_path / "coverage.json").exists()
    assert data["summary"]["all"]["fits"] == len(data["cases"]) == 2
    for case in data["cases"]:
        for name in ("width", "depth"):  # covered is |error| <= 2 std, inf (null) covering
            std = case[f"{name}_std_reported"]
            err = abs(case[f"{name}_est"] - case[name])
            assert case[f"{name}_covered_reported"] == (std is None or err <= 2 * std)
    # --tabulate rewrites the same cases' table into another section without fitting.
    again = tmp_path / "again"
    _run("coverage.py", again, "--tabulate", str(tmp_path / "coverage_q.json"), "--section", "t")
    assert json.loads((again / "t.json").read_text())["summary"] == data["summary"]


@pytest.mark.slow
def test_ladder_quick(tmp_path):
    proc = _run("ladder.py", tmp_path)
    data = json.loads((tmp_path / "ladder.json").read_text())
    rows = data["rows"]
    assert [r["degrees"] for r in rows] == [2.0, 8.0]
    # 2 and 8 degrees of the 6205's outer race (contact radius (D + d) / 2 = 23.49 mm).
    assert [r["nominal_mm"] for r in rows] == pytest.approx([0.8199, 3.2797], rel=1e-3)
    for r in rows:
        assert r["width_mm"] > 0 and r["width_err_pct"] == pytest.approx(
            100 * (r["width_mm"] / r["nominal_mm"] - 1)
        )
    (ladder,) = data["ladders"]
    fits = [r["width_mm"] for r in rows]
    assert ladder["widths_mm"] == fits and ladder["spread"] == pytest.approx(fits[1] / fits[0])
    assert ladder["in_order"] == (fits[1] > 1.02 * fits[0])
    assert "| race | rpm | deg |" in (tmp_path / "ladder.md").read_text()
    assert "fitting ..." in proc.stderr  # progress goes to stderr
