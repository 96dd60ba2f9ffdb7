"""The bearing a subcommand works with: a preset, a bearing file, or its dimensions.

Every subcommand that takes a bearing takes the same options (`add_geometry_arguments`):
`--bearing NAME` (a preset of `bearing_jax.geometry.BEARINGS`, any case) or
`--bearing FILE.toml` (`bearing_jax.geometry.load_bearing_file`), or the dimensions themselves,
`--balls N --ball-diameter-mm D --pitch-diameter-mm P [--contact-angle-deg A]
[--inner-conformity F] [--outer-conformity F]`.
"""

from __future__ import annotations

import argparse

from ._common import UsageError, option_value

_DIMENSIONS = {
    # option: (geometry_from_dimensions keyword, type, help)
    "--balls": ("balls", int, "number of balls Z"),
    "--ball-diameter-mm": ("ball_diameter_mm", float, "ball diameter d (mm)"),
    "--pitch-diameter-mm": ("pitch_diameter_mm", float, "pitch diameter D (mm)"),
    "--contact-angle-deg": ("contact_angle_deg", float, "contact angle (deg, default 0)"),
    "--inner-conformity": (
        "inner_conformity",
        float,
        "inner groove radius / ball diameter (default 0.52)",
    ),
    "--outer-conformity": (
        "outer_conformity",
        float,
        "outer groove radius / ball diameter (default 0.52)",
    ),
}
_REQUIRED = ("--balls", "--ball-diameter-mm", "--pitch-diameter-mm")
CUSTOM_NAME = "custom"


def add_geometry_arguments(p: argparse.ArgumentParser, *, default_help: str) -> None:
    """`--bearing NAME|FILE.toml` and the dimension options; `default_help` says what a
    command uses when none is given."""
    from ..geometry import BEARINGS

    group = p.add_argument_group(
        "bearing", "a preset, a TOML bearing file, or the dimensions (mm, deg) of any bearing"
    )
    group.add_argument(
        "--bearing",
        metavar="NAME|FILE.toml",
        help=f"geometry preset ({', '.join(BEARINGS)}) or bearing file; {default_help}",
    )
    for option, (_, kind, text) in _DIMENSIONS.items():
        metavar = "N" if kind is int else "X"
        group.add_argument(option, type=kind, metavar=metavar, help=text)


def geometry_from_args(args: argparse.Namespace, default=None):
    """The `BearingGeometry` the options name, else `default` (a preset name, a geometry,
    or None to return None); UsageError naming the option for anything wrong."""
    from ..geometry import bearing, geometry_from_dimensions

    given = {o: option_value(args, o) for o in _DIMENSIONS if option_value(args, o) is not None}
    if given:
        if args.bearing is not None:
            raise UsageError(
                f"give either --bearing or the dimensions ({', '.join(given)}), not both"
            )
        missing = [o for o in _REQUIRED if o not in given]
        if missing:
            raise UsageError(
                f"a bearing given by its dimensions needs {', '.join(_REQUIRED)}: missing"
                f" {', '.join(missing)}"
            )
        dims = {_DIMENSIONS[o][0]: v for o, v in given.items()}
        try:
            return geometry_from_dimensions(name=CUSTOM_NAME, **dims)
        except ValueError as exc:
            raise UsageError(f"bearing dimensions: {exc}") from None
    name = args.bearing if args.bearing is not None else default
    if name is None:
        return None
    try:
        return bearing(name)
    except ValueError as exc:
        raise UsageError(f"--bearing: {exc}") from None
