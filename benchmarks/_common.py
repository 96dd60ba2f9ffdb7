"""Shared pieces of the benchmark scripts: arguments, the machine, timing and reports."""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

from bearing_jax.devices import use_every_core

# A script is its process's entry point: one CPU device per core, as the command line runs
# (unless XLA_FLAGS names a count), set before JAX starts. Batched `simulate` and `sweep` split
# over them; a run under the script's own jit stays on one device.
use_every_core()

import jax  # noqa: E402

# The benchmarks time float64 by default under their own jit, so they run with x64 on (the
# library itself changes no global setting).
jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import bearing_jax as bj  # noqa: E402
from bearing_jax._kernels import SINGLE_KERNEL_AVAILABLE  # noqa: E402
from bearing_jax.simulate import solver_step  # noqa: E402

RPM = 1750.0
STEP_DEG = 0.01
FS = 12_000.0
OVERSAMPLE = 4
WIDTH, DEPTH = 0.356e-3, 3e-6  # m: CWRU's 0.014" outer-race fault, 3 um deep
# --quick: simulated seconds and batch size, the same in every script, so that the runs the
# scripts share (one trajectory of `simulate`, a batch split over the devices) are the same
# compiled programs (the test suite's compilation cache serves them once).
QUICK_DURATION = 0.02
QUICK_CONFIGS = 8


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--quick", action="store_true", help="short runs: a smoke test, not a timing")
    p.add_argument("--json", type=Path, default=None, metavar="PATH", help="write results here")
    p.add_argument("--repeats", type=int, default=None, help="timed repeats (median reported)")
    return p


def machine() -> dict:
    """What the numbers were measured on: CPU, cores, load, versions and the JAX device."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    device = jax.devices()[0]
    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "load_average": [round(x, 2) for x in load],
        "python": sys.version.split()[0],
        "jax": jax.__version__,
        "bearing_jax": bj.__version__,
        "device": f"{device.platform}:{device.device_kind}",
        "device_count": jax.device_count(),
        "x64": bool(jax.config.jax_enable_x64),
        "single_kernel": SINGLE_KERNEL_AVAILABLE,
    }


def print_machine(info: dict) -> None:
    print(f"machine: {info['cpu']}, {info['cores']} cores, load {info['load_average']}")
    print(
        f"device: {info['device']} x {info['device_count']} (jax {info['jax']}, "
        f"python {info['python']}, x64={info['x64']}, single_kernel={info['single_kernel']})"
    )


def block(x):
    return jax.block_until_ready(x)


def time_call(fn: Callable[[], object], repeats: int, warmup: int = 1) -> dict:
    """Median and spread (s) of `repeats` calls of `fn`, after `warmup` untimed calls.

    `fn` must block until its result is ready (jax results through `block`)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return {
        "median_s": statistics.median(times),
        "min_s": min(times),
        "max_s": max(times),
        "repeats": repeats,
    }


def interleaved(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, dict]:
    """Time several callables round-robin (one warm-up each), so that a change of machine
    load hits every peer alike; returns `time_call`-style dicts."""
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t)
    return {
        k: {
            "median_s": statistics.median(v),
            "min_s": min(v),
            "max_s": max(v),
            "repeats": repeats,
        }
        for k, v in times.items()
    }


def steps_per_second(rpm: float = RPM, step_deg: float = STEP_DEG, fs: float = FS) -> int:
    """RK4 steps per simulated second at `step_deg` (as `simulate` chooses the step)."""
    n_sub, _ = solver_step(rpm, fs, step_deg, OVERSAMPLE)
    return int(round(n_sub * OVERSAMPLE * fs))


def envelope_lines(x: np.ndarray, fs: float, f0: float, harmonics=(1, 2, 3)) -> np.ndarray:
    """Envelope-spectrum amplitudes of `x` (sampled at `fs` Hz) at k x `f0` (largest bin
    within one bin of each): the severity features the accuracy targets are stated in."""
    from scipy.signal import hilbert

    x = np.asarray(x, dtype=np.float64)
    env = np.abs(hilbert(x - x.mean()))
    env = (env - env.mean()) * np.hanning(env.size)
    spec = np.abs(np.fft.rfft(env)) / env.size
    freqs = np.fft.rfftfreq(env.size, 1.0 / fs)
    out = []
    for k in harmonics:
        near = np.abs(freqs - k * f0) <= 1.01 * freqs[1]
        out.append(spec[near].max())
    return np.array(out)


def table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = "| " + " | ".join(str(h).ljust(w) for h, w in zip(header, widths, strict=True)) + " |"
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    body = [
        "| " + " | ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True)) + " |"
        for r in rows
    ]
    return "\n".join([line, sep, *body])


def write_json(path: Path | None, name: str, info: dict, results: dict) -> None:
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"benchmark": name, "machine": info, "results": _plain(results)}
    path.write_text(json.dumps(payload, indent=2) + "\n")
    print(f"wrote {path}")


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic | np.ndarray):
        return np.asarray(x).tolist()
    return x
