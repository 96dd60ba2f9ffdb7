"""What the identification study scripts share (a sibling module: `identify/` is not a package,
and each script runs with its own folder first on `sys.path`)."""

from __future__ import annotations

import math
import os
import platform
import sys

import jax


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
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "device": device.platform
        if device.device_kind == device.platform
        else f"{device.platform}:{device.device_kind}",
        "jax": jax.__version__,
        "python": sys.version.split()[0],
    }


def finite_or_none(obj):
    """`obj` with every non-finite float replaced by None, so the JSON is strict."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_or_none(v) for v in obj]
    return obj
