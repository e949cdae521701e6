"""How the mapping's constants compare with FE over the sweep in docs/fe_sweep.csv.

Run: python docs/fe_sweep_stats.py docs/fe_sweep.csv (the CSV is `metagen bench fe-sweep`'s).
The fe-anchored value of a design is the paper's constant times FE(design) / FE(paper's
design); the paper's design's FE constants are those of `metagen calibrate` (default mesh).
"""

import csv
import math
import statistics
import sys

from metagen.model.params import PAPER_K, PAPER_KB

K_FE_PAPER, KB_FE_PAPER = 1379.67, 5.4288e-4  # N/m, N m: metagen calibrate, default mesh


def main(path: str) -> None:
    with open(path) as f:
        rows = [r for r in csv.DictReader(f) if r.get("fe_k_N_per_m")]
    ratio_k = [
        float(r["mapped_k_N_per_m"]) / (PAPER_K * float(r["fe_k_N_per_m"]) / K_FE_PAPER)
        for r in rows
    ]
    ratio_kb = [
        float(r["mapped_kb_N_m"]) / (PAPER_KB * float(r["fe_kb_N_m"]) / KB_FE_PAPER) for r in rows
    ]
    print(len(rows), "designs with FE constants")
    for name, v in (("k", ratio_k), ("k_b", ratio_kb)):
        near = [sum(abs(x - 1) < tol for x in v) for tol in (0.1, 0.25)]
        print(
            f"mapped/fe-anchored {name}: median {statistics.median(v):.2f}, range "
            f"{min(v):.2f}..{max(v):.2f}, within 10 %: {near[0]}/{len(v)}, "
            f"within 25 %: {near[1]}/{len(v)}"
        )
    # the FE's own law for k_b: log k_b against log hinge width, least squares
    x = [math.log(float(r["hinge_mm"])) for r in rows]
    y = [math.log(float(r["fe_kb_N_m"])) for r in rows]
    mx, my = statistics.mean(x), statistics.mean(y)
    slope = sum((a - mx) * (b - my) for a, b in zip(x, y, strict=True)) / sum(
        (a - mx) ** 2 for a in x
    )
    print(f"FE k_b ~ hinge^{slope:.2f} over these designs (the mapping assumes hinge^3)")
    print("seconds per design (median):", statistics.median(float(r["fe_seconds"]) for r in rows))


if __name__ == "__main__":
    main(sys.argv[1])
