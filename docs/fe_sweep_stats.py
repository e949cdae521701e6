"""How the mapping's constants compare with FE over the sweep in docs/fe_sweep.csv.

Run: python docs/fe_sweep_stats.py docs/fe_sweep.csv (the CSV is `metagen bench fe-sweep`'s).
The fe-anchored value of a design is the paper's constant times FE(design) / FE(paper's
design); the paper's design's FE constants are those of `metagen calibrate` (default mesh).
"""

import csv, math, statistics, sys
from metagen.model.params import PAPER_K, PAPER_KB
rows = [r for r in csv.DictReader(open(sys.argv[1])) if r.get("fe_k_N_per_m")]
k_p, kb_p = 1379.67, 5.4288e-4
rk = [float(r["mapped_k_N_per_m"]) / (PAPER_K * float(r["fe_k_N_per_m"]) / k_p) for r in rows]
rb = [float(r["mapped_kb_N_m"]) / (PAPER_KB * float(r["fe_kb_N_m"]) / kb_p) for r in rows]
print(len(rows), "designs with FE constants")
for name, v in (("k", rk), ("k_b", rb)):
    print(f"mapped/fe-anchored {name}: median {statistics.median(v):.2f}, range {min(v):.2f}..{max(v):.2f}, "
          f"within 10 %: {sum(abs(x-1)<0.1 for x in v)}/{len(v)}, within 25 %: {sum(abs(x-1)<0.25 for x in v)}/{len(v)}")
# the FE's own law for k_b: log k_b against log hinge width (least squares)
x = [math.log(float(r["hinge_mm"])) for r in rows]; y = [math.log(float(r["fe_kb_N_m"])) for r in rows]
mx, my = statistics.mean(x), statistics.mean(y)
p = sum((a-mx)*(b-my) for a,b in zip(x,y)) / sum((a-mx)**2 for a in x)
print(f"FE k_b ~ hinge^{p:.2f} over these designs (the mapping assumes hinge^3)")
print("seconds per design (median):", statistics.median(float(r["fe_seconds"]) for r in rows))
