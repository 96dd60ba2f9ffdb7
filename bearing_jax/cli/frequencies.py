"""`bearing-jax frequencies`: fault frequencies (Hz) of a bearing at a shaft speed.

The kinematic fault frequencies fr, FTF, BPFO, BPFI and BSF (Hz), no slip.
"""

from __future__ import annotations

import argparse

from ..geometry import BEARINGS, bearing, fault_frequencies
from ._common import add_subcommand, check_rpm, print_json

_NAMES = {
    "fr": "shaft rotation",
    "ftf": "fundamental train (cage)",
    "bpfo": "ball pass, outer race",
    "bpfi": "ball pass, inner race",
    "bsf": "ball spin (a ball defect strikes at 2 x BSF)",
}


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = add_subcommand(subparsers, __doc__, run)
    p.add_argument("--bearing", choices=sorted(BEARINGS), default="6205", help="geometry preset")
    p.add_argument("--rpm", type=float, required=True, help="shaft speed (rev/min)")
    p.add_argument("--json", action="store_true", help="print one JSON object (keys fr..bsf, Hz)")
    return p


def run(args: argparse.Namespace) -> int:
    check_rpm(args.rpm)
    freqs = fault_frequencies(bearing(args.bearing), args.rpm).as_dict()
    if args.json:
        print_json(freqs)
        return 0
    print(f"{args.bearing} bearing at {args.rpm:g} rpm")
    for key, value in freqs.items():
        print(
            f"  {key.upper():<5} {value:10.3f} Hz  {value / freqs['fr']:8.4f} x fr   {_NAMES[key]}"
        )
    return 0
