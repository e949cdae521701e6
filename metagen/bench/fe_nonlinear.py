"""``metagen bench fe-nonlinear``: time against the error to the experiment's numbers for the
three tiers that run the rheometer on the paper's design: the spring model with mapped
constants (on this design the same as fe-anchored), the spring model with the linear FE
tier's raw constants, and the nonlinear FE (read from its
cache when it ran before; its time is then the run's own, as stored)."""

from __future__ import annotations

import math
import time

import numpy as np

# the paper's measurements (Ghorbani et al.: Figs. 2-3 and the text)
EXPERIMENT = {
    "Yeff_pre_over_Y": 0.095,
    "delta_b": 0.012,
    "Yeff_plateau_over_Y": 0.004,
    "delta_c": 0.13,
    "twist_coefficient": 4.9,
    "largest_abs_G_n_over_G_s": 13.0,
}


def spring_numbers(p) -> dict:
    """The same headline numbers from the spring model, measured the same way as the FE's."""
    from ..model import chain
    from ..model import experiments as X
    from ..rheometer.fe import summarise

    d = np.round(np.linspace(0.0, 0.2, 201), 10)
    free = X.compression(p, d, clamped=False)
    tor = X.fixed_gap_torsion(p, np.array([0.005, 0.03, 0.06, 0.10, 0.13]))
    dc = chain.delta_c(p)
    data = {
        "compression": {
            "delta": d.tolist(),
            "stress_over_Y": list(free.sigma_over_Y),
            "twist_rad": list(free.phi),
        },
        "delta_c_contact": None if dc is None or not math.isfinite(dc) else float(dc),
        "torsion": [
            {"delta": float(x), "G_n_over_Y": float(n), "G_s_over_Y": float(s)}
            for x, n, s in zip(tor.delta, tor.G_n_over_Y, tor.G_s_over_Y, strict=True)
            if math.isfinite(n) and math.isfinite(s)
        ],
    }
    out = summarise(data)
    out.pop("twist_peak")  # not one of the experiment's numbers
    out["delta_c"] = data["delta_c_contact"]
    return out


def _errors(numbers: dict) -> dict:
    """Each quantity's factor to the experiment (>= 1; None where the tier has none)."""
    out = {}
    for k, want in EXPERIMENT.items():
        got = numbers.get(k)
        if got is None or not math.isfinite(got) or got == 0:
            out[k] = None
        else:
            r = abs(got) / want
            out[k] = max(r, 1.0 / r)
    return out


def run_fe_nonlinear(progress=None) -> dict:
    from ..calibration import cache_dir, params_for
    from ..design import Design
    from ..fe.rheometer import Settings
    from ..rheometer import fe as R

    design = Design()
    rows = []
    # on the paper's own design fe-anchored constants are the mapped ones by construction
    # (anchored to this design), so the second spring row uses the raw FE constants
    for source in ("mapped", "fe"):
        if progress:
            progress(f"spring model, {source} constants")
        t = time.perf_counter()
        p, _info = params_for(design, source)
        t_const = time.perf_counter() - t
        t = time.perf_counter()
        nums = spring_numbers(p)
        secs = time.perf_counter() - t
        rows.append({"tier": f"spring model ({source})", "seconds": secs + t_const, **nums})
    import json

    folder = cache_dir() / "rheometer"
    for level in ("coarse", "default"):
        settings = Settings(level=level)
        path = folder / f"{R.cache_key(design, settings)}.json"
        if path.exists():
            if progress:
                progress(f"nonlinear FE ({level}), from its cache")
            data = R.read_finished(path)
            rows.append(
                {
                    "tier": f"nonlinear FE ({level})",
                    "seconds": data.get("compute_seconds") or data["seconds"],
                    "delta_c": data["delta_c_contact"],
                    **{k: data.get(k) for k in EXPERIMENT if k != "delta_c"},
                }
            )
            continue
        rows.append(
            {
                "tier": f"nonlinear FE ({level})",
                "seconds": None,
                "note": f"not run: metagen test --tier fe --mesh {level}",
            }
        )
        # the README's run without the torque-free compression (`--delta-max 0.11
        # --experiments clamped,torsion`: the clamped compression to contact and the four
        # torsions), where its results are on file: read back, never computed here
        short = Settings(level=level, delta_max=0.11)
        part = folder / f"{R.cache_key(design, short)}.partial.json"
        have = json.loads(part.read_text()) if part.exists() else {}
        need = ["meta", "clamped", *(f"torsion@{d:g}" for d in short.torsion_deltas)]
        if not all(k in have for k in need):
            continue
        data = R.run(design, short, cache=folder, experiments=("clamped", "torsion"))
        cs = data["compression_clamped"]["summary"]
        rows.append(
            {
                "tier": f"nonlinear FE ({level}, clamped to contact and its torsions)",
                "seconds": data["compute_seconds"],
                "note": "time not recorded by that run" if data["compute_seconds"] is None else "",
                "Yeff_pre_over_Y": cs["Yeff_pre_over_Y"],
                "delta_b": cs["delta_b"],
                "Yeff_plateau_over_Y": cs["Yeff_plateau_over_Y"],
                "delta_c": data["delta_c_contact"],
                "twist_coefficient": None,
                "largest_abs_G_n_over_G_s": data["largest_abs_G_n_over_G_s"],
            }
        )
    for r in rows:
        r["factor_to_experiment"] = _errors(r)
        f = [v for v in r["factor_to_experiment"].values() if v is not None]
        r["worst_factor"] = max(f) if f else None
        r["median_factor"] = float(np.median(f)) if f else None
    return {"experiment": EXPERIMENT, "rows": rows}


def format_fe_nonlinear(res: dict) -> str:
    keys = list(EXPERIMENT)
    lines = ["tier | seconds | " + " | ".join(keys) + " | median x | worst x"]
    lines.append("experiment | | " + " | ".join(f"{EXPERIMENT[k]:g}" for k in keys) + " | |")
    for r in res["rows"]:
        if r.get("seconds") is None and r.get("Yeff_pre_over_Y") is None:
            lines.append(f"{r['tier']} | {r.get('note', '')}")
            continue
        vals = []
        for k in keys:
            v = r.get(k)
            vals.append("none" if v is None else f"{v:.4g}")
        med, worst = r["median_factor"], r["worst_factor"]
        lines.append(
            f"{r['tier']} | "
            # 3 significant figures: the spring model's 0.02-0.05 s is not "0.0"
            + (f"{r['seconds']:.3g}" if r["seconds"] is not None else r.get("note") or "?")
            + " | "
            + " | ".join(vals)
            + f" | {'none' if med is None else f'{med:.2f}'}"
            + f" | {'none' if worst is None else f'{worst:.2f}'}"
        )
    return "\n".join(lines)


def chart_png(res: dict) -> bytes:
    import io

    from matplotlib.figure import Figure  # not pyplot: no backend switched under a caller

    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    shown = [
        r
        for r in res["rows"]
        if r.get("seconds") is not None and r.get("median_factor") is not None
    ]
    for r in shown:
        ax.scatter(r["seconds"], r["median_factor"], s=40)
        # the label inside the axes: toward the left of the points on the right half
        right = r["seconds"] > 10.0
        ax.annotate(
            r["tier"].replace(" and its torsions", "\nand its torsions"),
            (r["seconds"], r["median_factor"]),
            fontsize=8,
            xytext=(-6 if right else 6, 4),
            textcoords="offset points",
            ha="right" if right else "left",
        )
    ax.set_xscale("log")
    if shown:
        t = [r["seconds"] for r in shown]
        ax.set_xlim(min(t) / 3.0, max(t) * 3.0)
    ax.axhline(2.0, color="r", lw=0.8, ls="--", label="the goal: within 2x")
    ax.set_xlabel("seconds (this machine)")
    ax.set_ylabel("median factor to the experiment")
    ax.legend(fontsize=8)
    ax.set_title("the paper's design: time against error to the experiment", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()
