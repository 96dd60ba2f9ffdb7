"""Shared pieces of the subcommands: error handling, the progress bar, output helpers.

Conventions every subcommand follows:

- results go to stdout: a short human summary, or with `--json` exactly one JSON value;
- progress and messages go to stderr (`note`, `ProgressBar`);
- a user error is a `ValueError` (`UsageError` for the CLI's own checks) or an `OSError`: it
  prints `bearing-jax: error: <message>` and exits 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

PROG = "bearing-jax"
EXIT_USAGE = 2  # user error, as argparse's own
EXIT_FAILURE = 1  # the run itself failed (a non-finite simulation)


class UsageError(ValueError):
    """A bad command-line value; the message names the option."""


def error(message: str) -> None:
    """Print `bearing-jax: error: <message>` to stderr."""
    print(f"{PROG}: error: {message}", file=sys.stderr, flush=True)


def note(message: str, *, quiet: bool = False) -> None:
    """A message for the user on stderr (stdout stays for results)."""
    if not quiet:
        print(message, file=sys.stderr, flush=True)


def _failure_types() -> tuple[type[BaseException], ...]:
    # Run-time failures inside a compiled simulation (eqx.error_if), not user-input errors.
    from ..simulate import SimulationError

    types: list[type[BaseException]] = [SimulationError]
    try:
        import equinox as eqx

        types.append(eqx.EquinoxRuntimeError)
    except (ImportError, AttributeError):
        pass
    return tuple(types)


def run_guarded(func: Callable[[argparse.Namespace], int | None], args: argparse.Namespace) -> int:
    """Run a subcommand: its exit code, or 2 after printing a ValueError / OSError."""
    try:
        code = func(args)
        return 0 if code is None else int(code)
    except KeyboardInterrupt:
        error("interrupted")
        return 130
    except (ValueError, OSError) as exc:
        message = _describe(exc)
        if not isinstance(exc, UsageError | OSError):
            message = as_options(message, getattr(args, "option_names", {}))
        error(message)
        return EXIT_USAGE
    except _failure_types() as exc:
        # equinox's message carries a long explanation; its first line is the error itself.
        error(_describe(exc).strip().splitlines()[0])
        return EXIT_FAILURE


def option_names(parser: argparse.ArgumentParser) -> dict[str, str]:
    """The long option of each value the parser reads, by its name (`step_deg`:
    `--step-deg`); the library's parameters carry these names."""
    names = {}
    for action in parser._actions:
        longs = [o for o in action.option_strings if o.startswith("--")]
        if longs and action.nargs != 0 and action.dest != "help":
            names[action.dest] = longs[0]
    return names


# A library name inside a message: a whole word, not part of a path, an option or a quote.
_NAME_EDGE = r"(?<![\w\-/.'\"])({names})(?![\w\-/'\"]|\.\w)"
# Words that are also units or prose in the library's messages ("1750 rpm").
_NOT_TRANSLATED = frozenset({"rpm", "file", "out", "plot", "bearing", "fault", "channel", "model"})


def as_options(message: str, names: dict[str, str]) -> str:
    """`message` (the library's, for API users) with each parameter name of `names` replaced
    by the option the command-line user typed: "lower fs or step_deg" becomes "lower --fs or
    --step-deg"."""
    names = {k: v for k, v in names.items() if k not in _NOT_TRANSLATED}
    if not names:
        return message
    pattern = _NAME_EDGE.format(names="|".join(map(re.escape, sorted(names, key=len)[::-1])))
    return re.sub(pattern, lambda m: names[m.group(1)], message)


def _describe(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.strerror}: {os.fspath(exc.filename)!s}"
    return str(exc) or type(exc).__name__


# ---------------------------------------------------------------------------------------------
# Parsers
# ---------------------------------------------------------------------------------------------

_SUMMARY = re.compile(rf"^`{PROG} ([a-z-]+)`: (.+?)\.?$")


def add_subcommand(
    subparsers, doc: str, run: Callable, *, epilog: str | None = None
) -> argparse.ArgumentParser:
    """The parser of a subcommand documented by its module's docstring `doc`, `func=run` set.

    The docstring's first line, "`bearing-jax NAME`: summary.", gives the name and the one-line
    help; the whole docstring, first line first, is the command's --help description.
    """
    lines = doc.strip().splitlines()
    match = _SUMMARY.match(lines[0])
    if match is None:
        raise ValueError(
            f"subcommand docstring must start with `{PROG} NAME`: ..., got {lines[0]!r}"
        )
    name, summary = match.groups()
    description = "\n".join([summary[0].upper() + summary[1:] + ".", *lines[1:]])
    p = subparsers.add_parser(
        name,
        help=summary,
        description=description,
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.set_defaults(func=run)
    return p


# ---------------------------------------------------------------------------------------------
# Argument checks (the messages name the option as the user typed it)
# ---------------------------------------------------------------------------------------------

MAX_RPM = 1e6  # rev/min: above any rolling bearing's speed; a larger --rpm is a slip
MAX_SEED = 2**63 - 1  # the largest seed numpy and the record's int64 field hold
NPZ_SUFFIXES = (".npz",)
PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def check_positive(option: str, value: float | None) -> float | None:
    """`value` if finite and positive (None, an option not given, passes), else UsageError."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise UsageError(f"{option} must be a positive number, got {value:g}")
    return value


def check_nonnegative(option: str, value: float | None) -> float | None:
    """`value` if finite and zero or positive (None passes), else UsageError."""
    if value is not None and not (math.isfinite(value) and value >= 0):
        raise UsageError(f"{option} must be zero or positive, got {value:g}")
    return value


def check_finite(option: str, value: float | None) -> float | None:
    """`value` if finite (None passes), else UsageError."""
    if value is not None and not math.isfinite(value):
        raise UsageError(f"{option} must be a finite number, got {value:g}")
    return value


def check_at_most(option: str, value: float | None, limit: float, what: str) -> float | None:
    """`value` if at most `limit` (None passes), else UsageError; `what` says why the limit."""
    if value is not None and value > limit:
        raise UsageError(f"{option} must be at most {limit:g} ({what}), got {value:g}")
    return value


def check_integer(option: str, value: int | None, low: int, high: int) -> int | None:
    """`value` if in [low, high] (None passes), else UsageError."""
    if value is not None and not low <= value <= high:
        raise UsageError(f"{option} must be an integer from {low} to {high:_}, got {value}")
    return value


def check_rpm(value: float | None, option: str = "--rpm") -> float | None:
    """A shaft speed: positive and at most `MAX_RPM`."""
    check_positive(option, value)
    return check_at_most(option, value, MAX_RPM, "rev/min, beyond any rolling bearing's speed")


def check_seed(value: int | None, option: str = "--seed") -> int | None:
    """A noise seed: an integer numpy and the record file hold (0 to `MAX_SEED`)."""
    return check_integer(option, value, 0, MAX_SEED)


def check_output_file(
    option: str,
    path: str | os.PathLike,
    *,
    suffixes: tuple[str, ...] = PLOT_SUFFIXES,
    overwrite: bool | None = None,
) -> Path:
    """The path of a file to write, checked before any work: its name ends in one of
    `suffixes`, it is not a directory, its directory exists and takes a new file, and it does
    not exist yet, unless `overwrite` (the --overwrite option; None: the command has none).
    UsageError naming `option`."""
    p = Path(path)
    if p.suffix.lower() not in suffixes:
        raise UsageError(
            f"{option}: {os.fspath(p)!r} must end in {' or '.join(suffixes)} (a new file this "
            "command writes)"
        )
    if p.is_dir():
        raise UsageError(f"{option}: {os.fspath(p)!r} is a directory, expected a file name")
    parent = _existing_parent(option, p)
    if p.exists() and not overwrite:
        how = "choose another name" if overwrite is None else "pass --overwrite to replace it"
        raise UsageError(f"{option}: {os.fspath(p)!r} exists: {how}")
    check_writable(option, parent)
    return p


def check_output_dir(option: str, path: str | os.PathLike) -> Path:
    """A directory to write into, created later if missing: not a file, its parent exists,
    and it (or its parent, where it is missing) takes a new file. Creates nothing."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{option}: {os.fspath(p)!r} exists and is not a directory")
    check_writable(option, p if p.exists() else _existing_parent(option, p))
    return p


def _existing_parent(option: str, path: Path) -> Path:
    """The directory `path` is in, which must exist (UsageError naming `option`)."""
    parent = path.parent if os.fspath(path.parent) else Path(".")
    if parent.exists() and not parent.is_dir():
        raise UsageError(f"{option}: {os.fspath(parent)!r} is not a directory")
    if not parent.is_dir():
        raise UsageError(f"{option}: directory {os.fspath(parent)!r} does not exist")
    return parent


def check_writable(option: str, directory: Path) -> None:
    """UsageError unless a file can be created in `directory` (tried, then removed)."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".bearing-jax-probe-", dir=directory)
    except OSError as exc:
        raise UsageError(
            f"{option}: cannot write in {os.fspath(directory)!r} ({exc.strerror or exc})"
        ) from None
    os.close(fd)
    os.unlink(probe)


# ---------------------------------------------------------------------------------------------
# Recordings and the CWRU catalog
# ---------------------------------------------------------------------------------------------


def load_fault_channel(
    path,
    channel: str | None,
    fs: float | None,
    rpm: float | None,
    *,
    quiet: bool,
    variable: str | None = None,
    fs_variable: str | None = None,
    rpm_variable: str | None = None,
    shaft_hz_variable: str | None = None,
):
    """Load `channel` of a recording (`bearing_jax.data.load_recording`); by default the sensor
    at the faulty bearing: DE, or FE for a CWRU fan-end fault record, whose DE sensor sits at
    the healthy drive-end bearing. Says on stderr which variable gave the signal, fs and rpm of
    a file of any layout, and warns of a given fs or rpm the file or the catalog contradicts."""
    from ..data import load_recording

    options = dict(
        variable=variable,
        fs=fs,
        rpm=rpm,
        fs_variable=fs_variable,
        rpm_variable=rpm_variable,
        shaft_hz_variable=shaft_hz_variable,
    )
    recording = load_recording(path, channel=channel, **options)
    if channel is None and variable is None and recording.info.get("fault_end") == "fan":
        note(
            "note: the CWRU catalog puts this record's fault in the fan-end bearing: reading its"
            " FE channel (--channel to choose)",
            quiet=quiet,
        )
        recording = load_recording(path, channel="FE", **options)
    for message in _source_notes(recording):
        note(f"note: {message}", quiet=quiet)
    for message in recording.warnings:
        note(f"warning: {message}")
    return recording


_STANDARD_NAMES = (None, "signal", "fs", "rpm")  # the simulator's .npz: nothing to say


def _source_notes(recording) -> list[str]:
    """Where the signal, fs and rpm of a file of any layout came from (not for CWRU records)."""
    if recording.record is not None:
        return []
    info = recording.info
    notes = []
    if info.get("variable") not in _STANDARD_NAMES:
        notes.append(f"signal from variable {info['variable']}")
    for quantity, value, unit in (("fs", recording.fs, "Hz"), ("rpm", recording.rpm, "rpm")):
        source = info.get(f"{quantity}_source") or ""
        name = source.removeprefix("variable ")
        if source.startswith("variable ") and name not in _STANDARD_NAMES:
            notes.append(f"{quantity} {value:g} {unit} from variable {name}")
    return notes


def add_recording_arguments(p: argparse.ArgumentParser) -> None:
    """The recording a subcommand reads: FILE, --rpm, --fs, --bearing, --channel and the
    variables of a .mat/.npz file (--variable, --fs-variable, --rpm-variable,
    --shaft-hz-variable), and the bearing (`_geometry.add_geometry_arguments`)."""
    from ._geometry import add_geometry_arguments

    p.add_argument("file", metavar="FILE", help="recording: .mat, .npz, .wav, .csv or .txt")
    p.add_argument(
        "--rpm", type=float, help="shaft speed (rev/min); default: the one the file stores"
    )
    p.add_argument("--fs", type=float, help="sample rate (Hz); needed for .csv/.txt files")
    p.add_argument(
        "--channel",
        metavar="CH",
        help="DE, FE or BA of a CWRU record (default: the faulty bearing's end); the index of a "
        ".wav channel or of a 2-D array's row/column (its long axis is time); a CSV column's "
        "index or header name",
    )
    p.add_argument(
        "--variable",
        metavar="NAME",
        help=".mat/.npz variable holding the signal, struct fields as a.b (default: the only "
        "numeric array)",
    )
    p.add_argument(
        "--fs-variable",
        metavar="NAME",
        help=".mat/.npz variable holding the sample rate in Hz (default: one named fs, sr, ...)",
    )
    p.add_argument(
        "--rpm-variable", metavar="NAME", help=".mat/.npz variable holding the speed in rev/min"
    )
    p.add_argument(
        "--shaft-hz-variable",
        metavar="NAME",
        help=".mat/.npz variable holding the shaft rate in Hz (e.g. MFPT's bearing.rate)",
    )
    add_geometry_arguments(
        p,
        default_help="default: the one a simulated record stores, the CWRU catalog's for a CWRU"
        " record, else the 6205",
    )


def open_recording(args: argparse.Namespace, *, quiet: bool):
    """The recording of `add_recording_arguments`' options: `(recording, rpm, geometry)`, with
    `rpm` the --rpm or the file's (UsageError where neither gives one) and the geometry as
    `recording_bearing` chooses it."""
    check_positive("--rpm", args.rpm)
    check_positive("--fs", args.fs)
    for one, other in (
        ("--fs", "--fs-variable"),
        ("--rpm", "--rpm-variable"),
        ("--rpm", "--shaft-hz-variable"),
        ("--rpm-variable", "--shaft-hz-variable"),
    ):
        if option_value(args, one) is not None and option_value(args, other) is not None:
            raise UsageError(f"{one} and {other} both give the same quantity: pass one")
    recording = load_fault_channel(
        args.file,
        args.channel,
        args.fs,
        args.rpm,
        quiet=quiet,
        variable=args.variable,
        fs_variable=args.fs_variable,
        rpm_variable=args.rpm_variable,
        shaft_hz_variable=args.shaft_hz_variable,
    )
    rpm = args.rpm if args.rpm is not None else recording.rpm
    if rpm is None:
        numbers = recording.info.get("numbers") or {}
        hint = ""
        if numbers:
            listed = ", ".join(f"{name} = {value:g}" for name, value in numbers.items())
            hint = f", or --rpm-variable / --shaft-hz-variable naming one of {listed}"
        raise UsageError(f"{args.file}: the file stores no shaft speed: pass --rpm (rev/min){hint}")
    return recording, rpm, recording_bearing(args, recording, quiet=quiet)


def option_value(args: argparse.Namespace, option: str):
    """The value argparse stored for `option` ("--fs-variable": `args.fs_variable`)."""
    return getattr(args, option.removeprefix("--").replace("-", "_"))


_STORED_GEOMETRY = ("balls", "ball_diameter_m", "pitch_diameter_m", "contact_angle_rad")
# The dimensions a simulated record stores (`bearing_jax.records`).


def recording_bearing(args: argparse.Namespace, recording, *, quiet: bool):
    """The `BearingGeometry` to analyse `recording` with: the options' (--bearing or the
    dimensions), else the one a simulated record stores, else the CWRU catalog's for a CWRU
    record, else the 6205; stderr says which where the user gave none."""
    from ..geometry import ASSUMED_PRESETS, DEFAULT_BEARING, BearingGeometry, bearing
    from ._geometry import geometry_from_args

    geometry = geometry_from_args(args)
    if geometry is not None:
        return geometry
    numbers = recording.info.get("numbers") or {}
    if all(key in numbers for key in _STORED_GEOMETRY):
        try:
            geometry = BearingGeometry(
                name="from the file",
                n_balls=int(numbers["balls"]),
                ball_diameter=numbers["ball_diameter_m"],
                pitch_diameter=numbers["pitch_diameter_m"],
                contact_angle=numbers["contact_angle_rad"],
            )
        except ValueError as exc:
            raise UsageError(f"{args.file}: the bearing it stores cannot exist: {exc}") from None
        note(f"note: bearing from the file: {describe_geometry(geometry)}", quiet=quiet)
        return geometry
    catalog = recording.info.get("bearing")
    if catalog is not None:
        geometry = bearing(catalog)
        if geometry.name in ASSUMED_PRESETS:
            note(f"note: the CWRU catalog's bearing: {geometry.source}", quiet=quiet)
        return geometry
    geometry = bearing(DEFAULT_BEARING)
    note(
        f"note: no bearing given: assuming the {geometry.name}"
        f" ({describe_geometry(geometry)}); pass --bearing NAME|FILE.toml or --balls,"
        " --ball-diameter-mm and --pitch-diameter-mm",
        quiet=quiet,
    )
    return geometry


def describe_geometry(geometry) -> str:
    sheet = geometry.as_dict()
    return (
        f"{sheet['balls']} balls of {sheet['ball_diameter_mm']:.4g} mm on a"
        f" {sheet['pitch_diameter_mm']:.4g} mm pitch, {sheet['contact_angle_deg']:.4g} deg"
    )


# ---------------------------------------------------------------------------------------------
# Output
# ---------------------------------------------------------------------------------------------


def write_atomically(path: str | os.PathLike, write: Callable[[Path], Any]) -> Path:
    """Call `write(tmp)` on a new file name beside `path` (same suffix), then move it onto
    `path` in one step (`os.replace`): an interrupted or failed write leaves what was at
    `path` as it was, and no temporary file."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def print_json(value: Any, stream: TextIO | None = None) -> None:
    """Print one JSON value (stdout by default), NaN written as null."""
    stream = sys.stdout if stream is None else stream
    print(json.dumps(_jsonable(value), indent=2, allow_nan=False), file=stream, flush=True)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if hasattr(value, "item") and getattr(value, "ndim", 1) == 0:
        value = value.item()  # numpy / JAX scalars
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def format_seconds(seconds: float) -> str:
    """m:ss, or h:mm:ss."""
    s = max(0, int(round(seconds)))
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class ProgressBar:
    """A progress bar on stderr, fed fractions 0..1 (e.g. `simulate(progress=bar)`).

    On a terminal it redraws one line in place (at most ten times a second); otherwise (a pipe,
    a log file, a test) it prints one line each time another 10 % is done, so logs stay short.
    Each line shows the percentage, the time elapsed and an estimate of the time remaining,
    measured from the first report (so compilation before it does not skew the estimate).
    It is thread-safe and ignores a fraction lower than one already shown (JAX callbacks may
    arrive out of order). Use it as a context manager, or call `finish()`.
    """

    def __init__(
        self,
        label: str,
        *,
        stream: TextIO | None = None,
        enabled: bool = True,
        width: int = 30,
        step: float = 0.1,
    ):
        self.label = label
        self.stream = sys.stderr if stream is None else stream
        self.enabled = enabled
        self.width = width
        self.step = step
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._lock = threading.Lock()
        self._start = time.monotonic()
        self._first: tuple[float, float] | None = None  # (time, fraction) of the first report
        self._fraction = 0.0
        self._next_line = 0.0  # next fraction to print in line mode
        self._last_draw = 0.0
        self._done = False

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        fraction = min(max(float(fraction), 0.0), 1.0)
        with self._lock:
            if self._done or fraction < self._fraction:
                return
            now = time.monotonic()
            if self._first is None:
                self._first = (now, fraction)
            self._fraction = fraction
            if self.tty:
                if now - self._last_draw >= 0.1 or fraction >= 1.0:
                    self._last_draw = now
                    self._write("\r" + self._line(now) + " ")
            elif fraction >= self._next_line:
                self._write(self._line(now) + "\n")
                while self._next_line <= fraction:
                    self._next_line += self.step

    def finish(self) -> None:
        """Show 100 % (once) and end the line."""
        if not self.enabled:
            return
        with self._lock:
            if self._done:
                return
            self._done = True
            self._fraction = 1.0
            line = self._line(time.monotonic())
            self._write(("\r" + line + " \n") if self.tty else (line + "\n"))

    def remaining(self, now: float | None = None) -> float | None:
        """Estimated seconds left, or None before there is a rate to go by."""
        now = time.monotonic() if now is None else now
        if self._first is None or self._fraction >= 1.0:
            return None if self._first is None else 0.0
        t0, f0 = self._first
        if self._fraction <= f0 or now <= t0:
            return None
        rate = (self._fraction - f0) / (now - t0)
        return (1.0 - self._fraction) / rate

    def _line(self, now: float) -> str:
        filled = int(round(self.width * self._fraction))
        bar = "#" * filled + "." * (self.width - filled)
        left = self.remaining(now)
        left_text = "?" if left is None else format_seconds(left)
        return (
            f"{self.label} [{bar}] {100 * self._fraction:3.0f}%  "
            f"elapsed {format_seconds(now - self._start)}  remaining {left_text}"
        )

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # a closed stderr must not kill the run
            self.enabled = False

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.finish()
        elif self.enabled and self.tty and not self._done:
            with self._lock:
                self._done = True
                self._write("\n")
