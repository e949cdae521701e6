"""How the predictions move with the design: ``python -m metagen.model.sensitivity``.

Prints a markdown table (docs/model.md embeds its output): for one-at-a-time changes of a, b,
c and layers around the paper's design, the mapped constants, delta_b, delta_c, the G_n
windows and the peak, and whether the point is an extrapolation.
"""

from __future__ import annotations

import math
from dataclasses import replace

from ..design import Design
from . import chain
from .params import params_from_design
from .predict import predict

VARIATIONS = (
    ("paper", {}),
    ("a", {"a": -0.25}),
    ("a", {"a": -0.17}),
    ("b", {"b": 0.24}),
    ("b", {"b": 0.32}),
    ("c", {"c": 4.5}),
    ("c", {"c": 4.85}),
    ("layers", {"layers": 2}),
    ("layers", {"layers": 6}),
    ("layers", {"layers": 8}),
)


def _windows(regimes) -> str:
    return "; ".join(f"{r['G_n_sign']} {r['from']:.3f}-{r['to']:.3f}" for r in regimes)


def rows():
    base = Design()
    for _, change in VARIATIONS:
        d = replace(base, **change)
        p = params_from_design(d)
        pr = predict(p).to_dict()
        yield {
            "change": ", ".join(f"{k} = {v:g}" for k, v in change.items()) or "paper",
            "k": p.k,
            "kb": p.kb,
            "theta_c": p.theta_c,
            "delta_b": chain.delta_b(p),  # NaN where there is none: printed "none"
            "delta_c": chain.delta_c(p),
            "windows": _windows(pr["regimes"]),
            "peak": (
                f"{pr['G_n_peak']['G_n_over_Y']:.3f} at {pr['G_n_peak']['delta']:.3f}"
                if pr["G_n_peak"]
                else "-"
            ),
            "extrapolation": "yes" if p.source["extrapolation"] else "no",
        }


def _onset(v: float) -> str:
    return f"{v:.4f}" if math.isfinite(v) else "none"


def table() -> str:
    head = (
        "| change | k (N/m) | k_b (N m) | theta_c | delta_b | delta_c | G_n windows | "
        "G_n/Y peak at delta | extrapolation |\n|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows():
        lines.append(
            f"| {r['change']} | {r['k']:.0f} | {r['kb']:.2e} | {r['theta_c']:.3f} | "
            f"{_onset(r['delta_b'])} | {_onset(r['delta_c'])} | {r['windows']} | {r['peak']} | "
            f"{r['extrapolation']} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    sys.stdout.write(table() + "\n")
