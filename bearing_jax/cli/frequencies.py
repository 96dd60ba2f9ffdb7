"""`bearing-jax frequencies`: fault frequencies (Hz) of a bearing at a shaft speed.

The kinematic fault frequencies fr, FTF, BPFO, BPFI and BSF (Hz), no slip.
"""

from __future__ import annotations

import argparse

from ..geometry import DEFAULT_BEARING, fault_frequencies
from ._common import add_subcommand, check_rpm, describe_geometry, print_json
from ._geometry import add_geometry_arguments, geometry_from_args

_NAMES = {
    "fr": "shaft rotation",
    "ftf": "fundamental train (cage)",
    "bpfo": "ball pass, outer race",
    "bpfi": "ball pass, inner race",
    "bsf": "ball spin (a ball defect strikes at 2 x BSF)",
}


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = add_subcommand(subparsers, __doc__, run)
    add_geometry_arguments(p, default_help=f"default {DEFAULT_BEARING}, CWRU's drive end")
    p.add_argument("--rpm", type=float, required=True, help="shaft speed (rev/min)")
    p.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object (keys fr..bsf in Hz, and the geometry)",
    )
    return p


def run(args: argparse.Namespace) -> int:
    check_rpm(args.rpm)
    geometry = geometry_from_args(args, DEFAULT_BEARING)
    freqs = fault_frequencies(geometry, args.rpm).as_dict()
    if args.json:
        print_json(freqs | {"geometry": geometry.as_dict()})
        return 0
    print(f"{geometry.name} bearing ({describe_geometry(geometry)}) at {args.rpm:g} rpm")
    for key, value in freqs.items():
        print(
            f"  {key.upper():<5} {value:10.3f} Hz  {value / freqs['fr']:8.4f} x fr   {_NAMES[key]}"
        )
    return 0
