"""What the identification study scripts share (a sibling module: `identify/` is not a package,
and each script runs with its own folder first on `sys.path`): the machine description, the
command line they all take, and the writing of their outputs (a markdown table and a JSON file,
and with `--readme` their own section of identify/README.md)."""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import sys
from pathlib import Path

import jax

from bearing_jax.devices import use_every_core

# The studies run their own JAX code (noise, features, checks) beside the library's calls:
# all in float64, as the library computes by default.
jax.config.update("jax_enable_x64", True)

README = Path(__file__).resolve().parent / "README.md"
# The synthetic studies' defaults: recordings of 4 s, the draw of cases seeded with 2024.
DEFAULT_DURATION = 4.0
DEFAULT_SEED = 2024


def log(message: str) -> None:
    """Progress, on stderr."""
    print(message, file=sys.stderr, flush=True)


def machine() -> dict:
    """What the timings were measured on."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    device = jax.devices()[0]
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "device": device.platform
        if device.device_kind == device.platform
        else f"{device.platform}:{device.device_kind}",
        "devices": len(jax.devices()),
        "jax": jax.__version__,
        "python": sys.version.split()[0],
    }


def machine_line(info: dict) -> str:
    """The machine in one markdown line (the library computes in float64)."""
    cpu, cores, device = info["cpu"], info["cores"], info["device"]
    devices = info.get("devices", 1)
    if devices > 1:
        device = f"{device} ({devices} devices, `use_every_core`)"
    return f"Machine: {cpu}, {cores} cores, {device}, float64, jax {info['jax']}."


def finite_or_none(obj):
    """`obj` with every non-finite float replaced by None, so the JSON is strict."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_or_none(v) for v in obj]
    return obj


def fit_row(fit, nominal: float) -> dict:
    """A fit's numbers as the studies' JSON rows hold them (mm, um, %), against the true
    width `nominal` (m)."""
    return {
        "nominal_mm": nominal * 1e3,
        "width_mm": fit.width * 1e3,
        "width_std_mm": fit.width_std * 1e3,
        "depth_um": fit.depth * 1e6,
        "width_err_pct": 100.0 * (fit.width / nominal - 1.0),
        "loss": fit.loss,
        "converged": fit.converged,
        "refined_starts": fit.refined_starts,
        "seconds": fit.seconds,
        "warnings": list(fit.warnings()),
    }


def table(columns: list[str], rows: list[list[str]]) -> list[str]:
    """A markdown table's lines: the header of `columns`, the rule, then a line per row of cells
    (a short row, a failed case's, is padded with empty cells)."""

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(cells + [""] * (len(columns) - len(cells))) + " |"

    return [line(columns), "|" + "---|" * len(columns), *map(line, rows)]


def parser(doc: str, quick: str) -> argparse.ArgumentParser:
    """The options every study takes: `--quick` (what it does: `quick`), `--out`, `--readme`,
    `--every-core`."""
    p = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help=quick)
    p.add_argument("--out", type=Path, default=Path("."), help="folder for the .md and .json")
    p.add_argument(
        "--readme",
        type=Path,
        nargs="?",
        const=README,
        default=None,
        help="also write the table into its section of this README (default identify/README.md)",
    )
    p.add_argument(
        "--every-core", action=_EveryCore, help="one JAX device per core, as the CLI has"
    )
    return p


class _EveryCore(argparse.Action):
    """`--every-core`: one JAX host device per core, as the `bearing-jax` command has
    (`use_every_core`), set while the arguments are parsed, before JAX starts its backends."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=False, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        use_every_core()
        setattr(namespace, self.dest, True)


def add_draw_options(p: argparse.ArgumentParser) -> None:
    """The options of the studies of synthetic recordings (`synthetic_recovery.draw_cases`)."""
    p.add_argument("--fault", choices=("outer", "inner"), default="outer")
    p.add_argument("--duration", type=float, default=None, help="recording length (s), default 4")
    p.add_argument("--cases", type=int, default=None, help="number of cases (default 16)")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help="seed of the draw of cases")


def output_name(name: str, args: argparse.Namespace) -> str:
    """`name`, then `_16s` for a `--duration` other than the default and `_seed7` for another
    `--seed`: the outputs' (and the README section's) name."""
    parts = [name]
    if args.duration is not None and args.duration != DEFAULT_DURATION:
        parts.append(f"{args.duration:g}s")
    if args.seed != DEFAULT_SEED:
        parts.append(f"seed{args.seed}")
    return "_".join(parts)


def write(args: argparse.Namespace, stem: str, markdown: str, payload: dict) -> None:
    """Write `stem`.md and `stem`.json into `args.out`, print the markdown and, with
    `--readme`, put it into the README's section `stem`."""
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"{stem}.md").write_text(markdown)
    text = json.dumps(finite_or_none(payload), indent=2, allow_nan=False)
    (args.out / f"{stem}.json").write_text(text + "\n")
    print(markdown)
    log(f"wrote {args.out / stem}.md and .json")
    if args.readme is not None:
        update_readme(args.readme, stem, markdown)
        log(f"updated the section {stem} of {args.readme}")


def update_readme(path: Path, name: str, markdown: str) -> None:
    """Replace the text between `<!-- begin: name -->` and `<!-- end: name -->` in the file at
    `path` by `markdown` (its headings one level down); append the section if it is absent."""
    body = re.sub(r"^(#+ )", r"#\1", markdown.strip(), flags=re.MULTILINE)
    section = f"<!-- begin: {name} -->\n{body}\n<!-- end: {name} -->"
    text = path.read_text() if path.exists() else ""
    pattern = re.compile(
        rf"<!-- begin: {re.escape(name)} -->.*?<!-- end: {re.escape(name)} -->", re.DOTALL
    )
    if pattern.search(text):
        text = pattern.sub(lambda _: section, text, count=1)
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    path.write_text(text)
