"""Benchmarks of the geometry: the default part by every build strategy in one run (median of
repeats, kernel time only: contour to finished solid, after imports and one warm-up), the
project's build at 4, 16 and 64 layers, the tolerance sweep, the check, and ``metagen build``
end to end in a fresh process (imports included)."""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace

from ..design import Design
from . import median_time, say, stage


def geometry_strategies(design: Design, repeats: int = 7) -> list[dict]:
    """Every strategy on the same design: median seconds, triangles, genus, correctness."""
    from ..errors import GeometryError
    from ..part.carve import STRATEGIES

    rows = []
    for name, builder in STRATEGIES.items():
        try:
            sec, solid = median_time(lambda b=builder: b(design), repeats)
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
    from ..part.carve import build_part

    rows = []
    for layers in layer_counts:
        d = replace(design, layers=layers)
        sec, solid = median_time(lambda d=d: build_part(d), repeats)
        rows.append(
            {
                "layers": layers,
                "seconds": sec,
                "triangles": solid.num_tri(),
                "seconds_per_layer": sec / layers,
            }
        )
    return rows


def check_timing(repeats: int = 5) -> dict:
    """``metagen check`` of the default part: the check itself (load, mesh statistics, the
    thinnest wall), median of repeats, and the whole command in a fresh process."""
    from ..api import build
    from ..io.meshfiles import load_mesh, stl_bytes
    from ..part.printability import check_file

    part = build(Design())
    with tempfile.TemporaryDirectory() as tmp:
        path = f"{tmp}/part.stl"
        with open(path, "wb") as f:
            f.write(stl_bytes(part.vertices, part.faces))
        sec, verdict = median_time(lambda: check_file(load_mesh(path), part.printer), repeats)
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "metagen.cli", "check", path], capture_output=True, check=False
        )
        cli = time.perf_counter() - t0
    return {
        "triangles": int(part.stats.triangles),
        "seconds_median": sec,
        "command_seconds": cli,
        "thinnest_wall_mm": verdict.checks["thinnest_wall_mm"],
        "goal_seconds": 1.0,
    }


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


TOLERANCES = (0.2, 0.1, 0.05, 0.025, 0.01, 0.005, 0.002)
PRINTER_RESOLUTION_MM = 0.1


def tolerance_sweep(
    design: Design, tolerances=TOLERANCES, strategies=None, repeats: int = 3
) -> list[dict]:
    """Build time against accuracy over the chord tolerance, one row per (strategy, tol).

    Accuracy, all against the exact part: the volume against the contour integral, the
    largest sampled deviation of the mesh from the exact walls and pores, and the error of
    the thinnest vertical-beam ligament measured on the mesh (both walls).
    """
    import numpy as np

    from ..errors import GeometryError
    from ..part.carve import STRATEGIES
    from ..part.measure import hinge_ligaments, max_deviation

    rows = []
    for tol in tolerances:
        d = replace(design, tolerance=tol)
        exact_v = d.volume_exact
        for name in strategies or STRATEGIES:
            builder = STRATEGIES[name]
            row = {"strategy": name, "layers": d.layers, "tolerance_mm": tol}
            try:
                sec, solid = median_time(lambda b=builder, d=d: b(d), repeats)
            except GeometryError as exc:
                rows.append(
                    {
                        **row,
                        "seconds": float("nan"),
                        "triangles": 0,
                        "stl_bytes": 0,
                        "volume_rel_error": float("nan"),
                        "max_deviation_mm": float("nan"),
                        "ligament_error_mm": float("nan"),
                        "ok": False,
                        "error": str(exc),
                    }
                )
                continue
            mesh = solid.to_mesh()
            v = np.asarray(mesh.vert_properties, dtype=np.float32)[:, :3]
            f = np.asarray(mesh.tri_verts, dtype=np.int64)
            dev = max_deviation(v, f, d)
            hinge = hinge_ligaments(v, f, d)
            lig_err = max(
                abs(hinge["outer"] - d.ligaments_outer.circumferential_hinge),
                abs(hinge["inner"] - d.ligaments_inner.circumferential_hinge),
            )
            rows.append(
                {
                    **row,
                    "seconds": sec,
                    "triangles": solid.num_tri(),
                    "stl_bytes": 84 + 50 * solid.num_tri(),
                    "volume_rel_error": abs(solid.volume() - exact_v) / exact_v,
                    "max_deviation_mm": dev["max"],
                    "ligament_error_mm": lig_err,
                    "ok": True,
                }
            )
    return rows


def run_geometry(repeats: int = 7, quick: bool = False, progress=None) -> dict:
    """Every geometry timing; ``progress(stage)`` is told each stage as it starts."""
    design = Design()
    if quick:
        repeats = min(repeats, 3)
    say(progress, "geometry: strategies")
    strategies = geometry_strategies(design, repeats)
    by = {r["strategy"]: r for r in strategies}
    ratio = by["naive"]["seconds"] / by["symmetric"]["seconds"] if by["naive"]["ok"] else None
    return {
        "design": f"paper default, tolerance {design.tolerance:g} mm",
        "repeats": repeats,
        "strategies": strategies,
        "speedup_vs_naive": ratio,
        "speedup_vs_batch": by["batch"]["seconds"] / by["symmetric"]["seconds"],
        "scaling": stage(
            progress,
            "geometry: scaling",
            lambda: geometry_scaling(design, (4, 16) if quick else (4, 16, 64)),
        ),
        "end_to_end": stage(
            progress, "geometry: build end to end", lambda: end_to_end(repeats=1 if quick else 5)
        ),
        "check": stage(progress, "check: the default part", lambda: check_timing(repeats)),
        "points": stage(
            progress,
            "geometry: tolerance sweep",
            lambda: [
                *tolerance_sweep(
                    design, TOLERANCES[:4] if quick else TOLERANCES, repeats=1 if quick else 3
                ),
                *tolerance_sweep(
                    replace(design, layers=16),
                    TOLERANCES[:3] if quick else TOLERANCES,
                    strategies=("symmetric", "batch"),
                    repeats=1 if quick else 3,
                ),
            ],
        ),
        "printer_resolution_mm": PRINTER_RESOLUTION_MM,
        "default_tolerance_mm": design.tolerance,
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
    c = res.get("check")
    if c:
        lines.append(
            f"  check of the default part ({c['triangles']} triangles): "
            f"{c['seconds_median']:.2f} s (goal {c['goal_seconds']:g} s), the command "
            f"{c['command_seconds']:.2f} s; thinnest wall {c['thinnest_wall_mm']:.3f} mm"
        )
    return "\n".join(lines)
