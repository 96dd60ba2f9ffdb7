"""Random bad numbers at the numeric options of the command line.

Each example puts one bad value (negative, zero, huge, tiny, NaN, infinite, not a number, an
empty list, too many digits) into one option of an otherwise valid command, and expects exit
code 2, a last stderr line `bearing-jax: error: ...` that names the option, no traceback, and
no simulation: every value is refused while the options are checked, so the file stays fast.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bearing_jax.cli import main


@dataclass(frozen=True)
class Bad:
    """Which values an option refuses, beyond NaN, infinities and text that is no number:
    negative ones, zero, magnitudes from `huge` up, positive ones up to `tiny`."""

    negative: bool = True
    zero: bool = True
    huge: float | None = None
    tiny: float | None = None
    integer: bool = False
    listed: tuple[str, ...] = ()  # a comma-separated list: its good entries


POSITIVE = Bad()
# The base command runs 1750 rpm at 12 kHz with --step-deg 0.01 (demo, simulate, sweep).
RUN = {
    "--duration": Bad(huge=1e3, tiny=4e-3),  # 1e3 s: 1e9 steps; 4 ms: < 49 samples
    "--fs": Bad(huge=2e6, tiny=40.0),  # above the 1.05 MHz solver rate; < 49 samples in 1 s
    "--step-deg": Bad(huge=1.0, tiny=1e-6),  # a solver rate below fs; 1e9 steps
}
OPTIONS = {
    "simulate": {
        "--rpm": Bad(huge=2e6, tiny=10.0),
        "--width-mm": Bad(huge=17.0),  # wider than the 6205's ball spacing
        "--depth-um": Bad(zero=False, huge=4e3),  # deeper than the ball radius
        **RUN,
        "--noise-snr-db": Bad(negative=False, zero=False, huge=301.0),
        "--noise-rms": Bad(zero=False, huge=2e6),
        "--seed": Bad(zero=False, huge=2.0**63, integer=True),
    },
    "sweep": {
        "--widths-mm": Bad(huge=17.0, listed=("0.2", "1")),
        "--depths-um": Bad(zero=False, huge=4e3, listed=("0", "3")),
        "--rpms": Bad(huge=2e6, listed=("1000", "1750")),
        **RUN,
        "--chunk-size": Bad(huge=1e5, integer=True),
    },
    "identify": {
        "--rpm": Bad(huge=2e6),
        "--fs": Bad(huge=2e7),
        "--starts": Bad(huge=101, integer=True),
        "--max-iterations": Bad(huge=1001, integer=True),
    },
    "demo": {
        "--rpm": Bad(huge=2e6, tiny=10.0),
        "--duration": RUN["--duration"],
        "--fs": RUN["--fs"],
    },
    "frequencies": {"--rpm": Bad(huge=2e6)},
}
NOT_FINITE = ["nan", "-nan", "NaN", "inf", "-inf", "+inf", "Infinity", "1e400", "-1e400"]


def _is_number(text: str, integer: bool) -> bool:
    try:
        (int if integer else float)(text)
    except ValueError:
        return False
    return True


def bad_values(bad: Bad) -> st.SearchStrategy[str]:
    """Text of one bad value for an option refusing `bad`."""
    if bad.integer:
        return bad_integers(bad)
    parts = [
        st.sampled_from(NOT_FINITE),
        st.just("9" * 400),  # too many digits: infinite as a float
        st.text(min_size=0, max_size=6).filter(lambda s: not _is_number(s, False)),
    ]
    if bad.negative:
        parts.append(st.floats(max_value=-1e-300, allow_infinity=False).map(repr))
        parts.append(st.sampled_from(["-1", "-5", "-1e3", "-.5", "-1e-320"]))
    if bad.zero:
        parts.append(st.sampled_from(["0", "-0", "0.0", "-0.0", "0e5", "0." + "0" * 400 + "1"]))
    if bad.huge is not None:
        huge = st.floats(min_value=bad.huge, max_value=1.7e308).map(repr)
        parts += [huge, st.just("1e308")]
        if not bad.negative:  # a two-sided range
            parts.append(huge.map(lambda s: "-" + s))
    if bad.tiny is not None:
        parts.append(st.floats(min_value=5e-324, max_value=bad.tiny).map(repr))
        parts.append(st.just("1e-320"))
    values = st.one_of(parts)
    if bad.listed:
        good = st.sampled_from(bad.listed)
        item = values.filter(lambda s: "," not in s)
        one_bad = st.tuples(st.lists(good, max_size=2), item, st.lists(good, max_size=2))
        values = st.one_of(
            st.sampled_from(["", ",", " , "]),  # empty lists
            one_bad.map(lambda t: ",".join([*t[0], t[1], *t[2]])),
        )
    return values


def bad_integers(bad: Bad) -> st.SearchStrategy[str]:
    parts = [
        st.sampled_from(["1.5", "1e3", "nan", "inf", "", "9" * 5000]),  # 5000 digits: no int
        st.text(min_size=0, max_size=6).filter(lambda s: not _is_number(s, True)),
        st.integers(min_value=math.ceil(bad.huge), max_value=10**40).map(str),
    ]
    if bad.negative:
        parts.append(st.integers(max_value=-1).map(str))
    if bad.zero:
        parts.append(st.sampled_from(["0", "-0"]))
    return st.one_of(parts)


def base_argv(command: str, tmp) -> dict[str, str]:
    """A valid command's options (its positional FILE under "")."""
    return {
        "simulate": {"--fault": "outer", "--rpm": "1750", "--duration": "0.1",
                     "--out": str(tmp / "x.npz")},
        "sweep": {"--fault": "outer", "--widths-mm": "0.2", "--depths-um": "1",
                  "--rpms": "1750", "--out": str(tmp / "store")},
        "identify": {"": str(tmp / "recording.npz"), "--fault": "outer"},
        "demo": {"--duration": "0.1", "--out": str(tmp / "demo")},
        "frequencies": {"--rpm": "1750"},
    }[command]  # fmt: skip


RUNS = [
    ("bearing_jax.cli.simulate", "simulate_record"),
    ("bearing_jax.sweep", "sweep"),
    ("bearing_jax.identify", "identify"),
]


def _never(*args, **kwargs):
    raise AssertionError("a refused value reached a simulation")


CASES = [(command, option) for command, options in OPTIONS.items() for option in options]


@pytest.mark.parametrize("command, option", CASES)
@settings(
    max_examples=20,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(data=st.data())
def test_bad_number_is_refused_naming_the_option(
    capsys, tmp_path, monkeypatch, command, option, data
):
    for module, name in RUNS:  # the modules (the package names hold functions too)
        monkeypatch.setattr(importlib.import_module(module), name, _never)
    value = data.draw(bad_values(OPTIONS[command][option]), label=option)
    options = base_argv(command, tmp_path) | {option: value}
    argv = [command]
    for name, text in options.items():
        argv += [text] if name == "" else [name, text]
    code = main(argv)
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2, (argv, err)
    assert "Traceback" not in err + out
    assert lines and lines[-1].startswith("bearing-jax: error:"), err
    assert option in lines[-1], err
    assert list(tmp_path.iterdir()) == []
