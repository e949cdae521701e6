"""Benchmarks: timings side by side with their baselines, never part of the tests. One module
for each thing measured: ``geometry`` (the build strategies, the tolerance, the check),
``model`` (the spring model's methods), ``fe`` (the FE tier's mesh levels and the sweep),
``design`` (inverse design and the vectorised screen).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time


def median_time(fn, repeats: int) -> tuple[float, object]:
    fn()  # warm-up: first-call costs are start-up, not kernel
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def say(progress, stage: str) -> None:
    if progress is not None:
        progress(stage)


def stage(progress, stage: str, fn):
    say(progress, stage)
    return fn()


def fresh(code: str, repeats: int) -> float:
    """Median seconds of ``python -c code`` in fresh processes (the floor under any command)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)
