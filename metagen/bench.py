"""Benchmarks: timings side by side with their baselines, never part of the tests.

``geometry``: the default part by every build strategy in one run (median of repeats, kernel
time only: contour to finished solid, after imports and one warm-up), the project's build at
4, 16 and 64 layers, and ``metagen build`` end to end in a fresh process (imports included).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace

from .design import Design


def _median_time(fn, repeats: int) -> tuple[float, object]:
    fn()  # warm-up: first-call costs are start-up, not kernel
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def geometry_strategies(design: Design, repeats: int = 7) -> list[dict]:
    """Every strategy on the same design: median seconds, triangles, genus, correctness."""
    from .errors import GeometryError
    from .geometry import STRATEGIES

    rows = []
    for name, builder in STRATEGIES.items():
        try:
            sec, solid = _median_time(lambda b=builder: b(design), repeats)
            rows.append(
                {
                    "strategy": name,
                    "seconds": sec,
                    "triangles": solid.num_tri(),
                    "genus": solid.genus(),
                    "volume_mm3": solid.volume(),
                    "ok": True,
                }
            )
        except GeometryError as exc:  # a baseline that breaks is a finding, not a crash
            rows.append(
                {
                    "strategy": name,
                    "seconds": float("nan"),
                    "triangles": 0,
                    "genus": -1,
                    "volume_mm3": float("nan"),
                    "ok": False,
                    "error": str(exc),
                }
            )
    return rows


def geometry_scaling(design: Design, layer_counts=(4, 16, 64), repeats: int = 5) -> list[dict]:
    from .geometry import build_part

    rows = []
    for layers in layer_counts:
        d = replace(design, layers=layers)
        sec, solid = _median_time(lambda d=d: build_part(d), repeats)
        rows.append(
            {
                "layers": layers,
                "seconds": sec,
                "triangles": solid.num_tri(),
                "seconds_per_layer": sec / layers,
            }
        )
    return rows


def end_to_end(args=("--layers", "4", "--a", "-0.21", "--b", "0.28"), repeats: int = 3) -> dict:
    """``metagen build`` in a fresh interpreter, imports and file writing included."""
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "metagen.cli", "build", *args, "--out", tmp]
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            times.append(time.perf_counter() - t0)
    return {
        "command": "metagen build " + " ".join(args),
        "seconds_median": statistics.median(times),
        "seconds_all": times,
    }


def run_geometry(repeats: int = 7, quick: bool = False) -> dict:
    design = Design()
    strategies = geometry_strategies(design, repeats)
    by = {r["strategy"]: r for r in strategies}
    ratio = by["naive"]["seconds"] / by["symmetric"]["seconds"] if by["naive"]["ok"] else None
    return {
        "design": f"paper default, tolerance {design.tolerance:g} mm",
        "repeats": repeats,
        "strategies": strategies,
        "speedup_vs_naive": ratio,
        "speedup_vs_batch": by["batch"]["seconds"] / by["symmetric"]["seconds"],
        "scaling": geometry_scaling(design, (4, 16) if quick else (4, 16, 64)),
        "end_to_end": end_to_end(repeats=1 if quick else 3),
    }


def format_geometry(res: dict) -> str:
    lines = [f"geometry benchmark: {res['design']}, median of {res['repeats']} (kernel only)"]
    lines.append(f"  {'strategy':<10} {'ms':>9} {'triangles':>10} {'genus':>6}")
    for r in res["strategies"]:
        ms = f"{r['seconds'] * 1000:9.1f}" if r["ok"] else "   failed"
        lines.append(f"  {r['strategy']:<10} {ms} {r['triangles']:>10} {r['genus']:>6}")
    if res["speedup_vs_naive"]:
        lines.append(
            f"  symmetric is {res['speedup_vs_naive']:.1f}x faster than naive, "
            f"{res['speedup_vs_batch']:.1f}x faster than batch"
        )
    lines.append(f"  {'layers':>6} {'ms':>9} {'triangles':>10} {'ms/layer':>9}")
    for r in res["scaling"]:
        lines.append(
            f"  {r['layers']:>6} {r['seconds'] * 1000:9.1f} {r['triangles']:>10} "
            f"{r['seconds_per_layer'] * 1000:9.2f}"
        )
    e = res["end_to_end"]
    lines.append(f"  end to end: {e['command']}: {e['seconds_median']:.2f} s (median)")
    return "\n".join(lines)
