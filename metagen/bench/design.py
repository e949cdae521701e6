"""Benchmarks of inverse design: the ``metagen design`` commands end to end and the vectorised
screen against the per-design path."""

from __future__ import annotations

import subprocess
import sys
import time

from ..design import Design
from . import median_time, say

# --------------------------------------------------------------------------- inverse design
DESIGN_COMMANDS = (
    ("--delta-c", "0.10", "--gn-sign", "0@0.06"),
    ("--delta-b", "0.02", "--delta-c", "0.12"),
    ("--delta-c", "0.10", "--gn-sign", "+@0.14", "--free", "a,b,c,pitch_z"),
)


def run_design(quick: bool = False, progress=None) -> dict:
    """``metagen design``: each README example as a fresh process (the 5 s goal is for a
    three-variable, two-target search), its candidates and time per candidate; and the
    vectorised screen against the per-design path it replaced (Design + screen_designs),
    per candidate, on the same random candidates."""
    import json

    import numpy as np

    from ..errors import ParameterError
    from ..model.predict import screen_designs
    from ..search.screen import evaluate

    rows = []
    for args in DESIGN_COMMANDS[:1] if quick else DESIGN_COMMANDS:
        say(progress, "metagen design " + " ".join(args))
        t0 = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-m", "metagen.cli", "design", *args, "--json"],
            capture_output=True,
            check=False,
            text=True,
        )
        wall = time.perf_counter() - t0
        r = json.loads(out.stdout)
        rows.append(
            {
                "command": "metagen design " + " ".join(args),
                "exit_code": out.returncode,
                "command_seconds": wall,
                "search_seconds": r["seconds"],
                "candidates_evaluated": r["candidates_evaluated"],
                "ms_per_candidate": 1e3 * r["seconds"] / r["candidates_evaluated"],
                "reachable": r["reachable"],
            }
        )
    say(progress, "vectorised screen against the per-design one")
    rng = np.random.default_rng(0)
    n = 200 if quick else 600
    kw = {
        "a": rng.uniform(-0.3, -0.1, n),
        "b": rng.uniform(0.15, 0.38, n),
        "c": rng.uniform(4.0, 5.2, n),
    }
    t0 = time.perf_counter()
    designs = []
    for i in range(n):
        try:
            designs.append(Design(a=float(kw["a"][i]), b=float(kw["b"][i]), c=float(kw["c"][i])))
        except ParameterError:
            pass
    screen_designs(designs)
    per_design = (time.perf_counter() - t0) / n
    evaluate(**{k: v[:4] for k, v in kw.items()})  # warm (the paper's geometry, once)
    sec, res = median_time(lambda: evaluate(**kw), 3)
    big = {k: np.tile(v, 8) for k, v in kw.items()}
    sec_big, _ = median_time(lambda: evaluate(**big), 3)
    return {
        "commands": rows,
        "goal_seconds": 5.0,
        "screen": {
            "candidates": n,
            "valid": int(res.valid.sum()),
            "per_design_ms": 1e3 * per_design,
            "vectorised_ms": 1e3 * sec / n,
            "vectorised_ms_at_8x": 1e3 * sec_big / (8 * n),
            "speedup": per_design / (sec / n),
        },
    }


def format_design(res: dict) -> str:
    lines = ["metagen design (fresh processes; goal: a 3-variable, 2-target search <= 5 s)"]
    for r in res["commands"]:
        lines.append(
            f"  {r['command']}\n      {r['command_seconds']:.2f} s command, "
            f"{r['search_seconds']:.2f} s search, {r['candidates_evaluated']} candidates, "
            f"{r['ms_per_candidate']:.3f} ms each, exit {r['exit_code']}"
        )
    s = res["screen"]
    lines.append(
        f"  screen per candidate: per design {s['per_design_ms']:.2f} ms (Design + "
        f"screen_designs), vectorised {s['vectorised_ms']:.3f} ms ({s['speedup']:.0f}x; "
        f"{s['vectorised_ms_at_8x']:.3f} ms at {8 * s['candidates']} candidates)"
    )
    return "\n".join(lines)
