"""The virtual rheometer by nonlinear FE (``metagen test --tier fe``): the paper's experiments
on the design's own geometry, with every step's convergence, checkpointed and cached.

Experiments (:mod:`metagen.fe.rheometer` does the mechanics):

- ``compression``: plates free to rotate (torque-free), to delta_max or the walls' first
  contact: sigma / Y, the top's twist, the rings' rotations against delta;
- ``torsion``: from the torque-free state at each pre-compression, the plates held and the
  top turned on by phi_max at a fixed gap: F + F_n and F_s against phi, and G_n, G_s by the
  paper's definitions;
- ``compression_clamped``: the plates held from turning, the same way (the rings' rotations).

The result is a plain dict with the stable keys of issue 16 (``compression``,
``Yeff_pre_over_Y``, ``Yeff_plateau_over_Y``, ``delta_b``, ``delta_c_contact``,
``twist_coefficient``, ``torsion``, ``imperfection``, ``mesh``, ``solver``, ``seconds``,
``cached``); a quantity the run did not reach is None with its reason in ``reasons``.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..design import Design
from ..fe.rheometer import RHEOMETER_VERSION, Settings, body, compress, moduli, twist

PLATEAU_FROM = 1.3  # the plateau's slope is taken from delta = 1.3 delta_b ...
PLATEAU_TO = 0.9  # ... to 0.9 of delta_c (or to the last strain reached)


def cache_key(design: Design, settings: Settings) -> str:
    blob = json.dumps(
        {"version": RHEOMETER_VERSION, "design": design.to_dict(), "settings": settings.to_dict()},
        sort_keys=True,
        default=repr,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def _columns(records: list[dict]) -> dict:
    keys = [k for k in records[0] if k != "ring_rotation_rad"]
    out = {k: [r[k] for r in records] for k in keys}
    out["ring_rotation_rad"] = [r["ring_rotation_rad"] for r in records]
    return out


def twist_fit(delta: np.ndarray, phi: np.ndarray):
    """phi = A sqrt(delta - delta_b) fitted on phi^2 = A^2 (delta - delta_b) over the points
    where the twist has grown to between 20 % and 80 % of its largest: (A, delta_b), or None
    where the twist never grows (no buckling in the twist mode)."""
    phi = np.abs(phi)
    top = phi.max() if len(phi) else 0.0
    if top < 1e-3:
        return None
    sel = (phi > 0.2 * top) & (phi < 0.8 * top)
    if sel.sum() < 3:
        sel = phi > 0.2 * top
    if sel.sum() < 2:
        return None
    slope, icept = np.polyfit(delta[sel], phi[sel] ** 2, 1)
    if slope <= 0:
        return None
    return float(math.sqrt(slope)), float(-icept / slope)


def summarise(data: dict) -> dict:
    """The headline numbers from the curves, each None with a reason where not reached."""
    reasons = {}
    c = data["compression"]
    d, s = np.array(c["delta"]), np.array(c["stress_over_Y"])
    tw = np.array(c["twist_rad"])
    fit = twist_fit(d, tw)
    A, db = (None, None) if fit is None else fit
    if fit is None:
        reasons["delta_b"] = reasons["twist_coefficient"] = (
            "the top did not twist before the compression stopped: no buckling in the twist mode"
        )
    # before buckling: sigma = Y_eff delta through the origin, over the states up to half the
    # onset (one state suffices)
    pre = (d > 0) & (d <= (0.5 * db if db else 0.5 * d.max()))
    Ypre = float(np.sum(s[pre] * d[pre]) / np.sum(d[pre] ** 2)) if pre.any() else None
    if Ypre is None:
        reasons["Yeff_pre_over_Y"] = "no state before half the onset"
    dc = data["delta_c_contact"]
    plateau = None
    if db is not None:
        end = PLATEAU_TO * dc if dc is not None else d.max()
        sel = (d >= PLATEAU_FROM * db) & (d <= end)
        if sel.sum() >= 2:
            plateau = float(np.polyfit(d[sel], s[sel], 1)[0])
        else:
            reasons["Yeff_plateau_over_Y"] = (
                "fewer than two states between 1.3 delta_b and 0.9 delta_c (or the last strain)"
            )
    else:
        reasons["Yeff_plateau_over_Y"] = "no buckling, so no plateau"
    if dc is None:
        reasons["delta_c_contact"] = data.get("contact_reason") or "no contact before delta_max"
    gn = [t for t in data["torsion"] if t.get("G_n_over_Y") is not None]
    ratio = None
    if gn:
        ratio = max(abs(t["G_n_over_Y"] / t["G_s_over_Y"]) for t in gn if t["G_s_over_Y"])
    return {
        "Yeff_pre_over_Y": Ypre,
        "Yeff_plateau_over_Y": plateau,
        "delta_b": db,
        "twist_coefficient": A,
        "largest_abs_G_n_over_G_s": ratio,
        "reasons": reasons,
    }


def run(
    design: Design,
    settings: Settings,
    *,
    cache: Path | None = None,
    progress=None,
) -> dict:
    """Every experiment; with ``cache`` a finished run is read back (``cached`` True) and an
    unfinished one resumes from its last finished experiment."""
    from ..io.atomic import write_all

    t0 = time.perf_counter()
    key = cache_key(design, settings)
    done_path = None if cache is None else Path(cache) / f"{key}.json"
    part_path = None if cache is None else Path(cache) / f"{key}.partial.json"
    if done_path is not None and done_path.exists():
        data = json.loads(done_path.read_text())
        data["cached"] = True
        data["seconds"] = time.perf_counter() - t0
        return data
    partial = {}
    if part_path is not None and part_path.exists():
        partial = json.loads(part_path.read_text())

    def save(name: str, value) -> None:
        partial[name] = value
        if part_path is not None:
            part_path.parent.mkdir(parents=True, exist_ok=True)
            write_all({part_path: json.dumps(partial).encode()})

    weights = {"mesh": 0.05, "free": 0.4, "torsion": 0.25, "clamped": 0.3}
    done = {"mesh": 0.0, "free": 0.0, "clamped": 0.0, "torsion": 0.0}

    def tick(stage):
        def f(x):
            done[stage] = min(1.0, x)
            if progress is not None:
                progress(sum(weights[k] * done[k] for k in weights), stage)

        return f

    b = body(design, settings)
    tick("mesh")(1.0)
    stats = {"steps": 0, "newton_iterations": 0, "factorizations": 0, "failures": []}

    def account(name, steps, st):
        stats["steps"] += sum(1 for s in steps if s["converged"])
        stats["newton_iterations"] += sum(s["iterations"] for s in steps if s["converged"])
        stats["factorizations"] += st.get("factorizations", 0)
        for s in steps:
            if not s["converged"] or s["note"]:
                stats["failures"].append({"experiment": name, **s})

    # --- torque-free compression (the twist), keeping the torsions' starting states
    keep = sorted(settings.torsion_deltas)
    torsion_names = [f"torsion@{d:g}" for d in keep]
    kept = {}
    if "free" not in partial or not all(n in partial for n in torsion_names):
        recs, steps, kept, why, st = compress(
            b,
            True,
            keep=keep,
            progress=tick("free"),
            checkpoint=lambda r: save("free_so_far", r),
        )
        save(
            "free", {"records": recs, "steps": [asdict(s) for s in steps], "why": why, "stats": st}
        )
    free = partial["free"]
    tick("free")(1.0)
    # --- torsions at a fixed gap from the torque-free states (the plates then held)
    torsion, tors_curves, tors_reasons = [], {}, {}
    for k, d in enumerate(keep):
        name = f"torsion@{d:g}"
        if name not in partial and d in kept:
            r, stp, sst = twist(
                b, kept[d], d, progress=lambda x, k=k: tick("torsion")((k + x) / max(1, len(keep)))
            )
            save(name, {"records": r, "steps": [asdict(s) for s in stp], "stats": sst})
        if name not in partial:
            fr_ = free["records"][-1]
            tors_reasons[f"{d:g}"] = (
                f"the compression stopped at delta = {fr_['delta']:.4f} "
                f"({free['why']['reason']}) before this pre-compression"
            )
            continue
        tr = partial[name]
        torsion.append(moduli(b, tr["records"], d))
        tors_curves[f"{d:g}"] = _columns(tr["records"])
        account(name, tr["steps"], tr["stats"])
    kept.clear()
    tick("torsion")(1.0)
    # --- clamped compression (the rings' rotations with the plates held)
    if "clamped" not in partial:
        recs, steps, _k, why, st = compress(b, False, progress=tick("clamped"))
        save(
            "clamped",
            {"records": recs, "steps": [asdict(s) for s in steps], "why": why, "stats": st},
        )
    clamped = partial["clamped"]
    recs, why = clamped["records"], clamped["why"]
    account("compression", free["steps"], free["stats"])
    account("compression_clamped", clamped["steps"], clamped["stats"])
    fr = free["records"]
    # first contact: the gap's zero, interpolated between the last two states
    dc, contact_reason = None, None
    g = [r["gap_mm"] for r in fr]
    if g[-1] <= 0.0 and len(g) >= 2:
        d1, d0 = fr[-1]["delta"], fr[-2]["delta"]
        dc = float(d0 + (d1 - d0) * g[-2] / (g[-2] - g[-1]))
    if dc is None:
        contact_reason = (
            f"the facing pore walls did not touch by delta = {fr[-1]['delta']:.4f} "
            f"(smallest gap {fr[-1]['gap_mm']:.4f} mm of {free['why']['initial_gap_mm']:.4f})"
        )
    comp = _columns(fr)
    data = {
        "design": design.to_dict(),
        "tier": "nonlinear FE (neo-Hookean, total Lagrangian, P2 tetrahedra, mean dilatation)",
        "compression": {
            "delta": comp["delta"],
            "stress_over_Y": comp["stress_over_Y"],
            "twist_rad": comp["twist_rad"],
            "converged": [True] * len(fr),
            "ring_rotation_rad": comp["ring_rotation_rad"],
            "gap_mm": comp["gap_mm"],
            "iterations": comp["iterations"],
            "residual": comp["residual"],
            "negative_eigenvalues": comp["negative_eigenvalues"],
            "stopped": free["why"]["reason"],
        },
        "compression_clamped": {**_columns(recs), "stopped": why["reason"]},
        "torsion": torsion,
        "torsion_curves": tors_curves,
        "delta_c_contact": dc,
        "contact_reason": contact_reason,
        "delta_b_linear": b.wedge.delta_b_linear,
        "imperfection": {
            "mode": "the linear tier's lowest twist mode odd about mid-height",
            "fraction_of_thinnest_hinge": settings.imperfection,
            "amplitude_mm": b.amplitude_mm,
        },
        "mesh": {
            "level": settings.level,
            "domain": "pi/n wedge, full height, half-turn symmetric (C2) cuts",
            "elements": int(len(b.wedge.tets)),
            "dofs": int(3 * len(b.X)),
            "unknowns": int(b.T.shape[1]),
        },
        "solver": stats,
        "settings": settings.to_dict(),
    }
    headline = summarise(data)
    data.update({k: v for k, v in headline.items() if k != "reasons"})
    data["reasons"] = {
        **headline["reasons"],
        **{f"torsion@{k}": v for k, v in tors_reasons.items()},
    }
    data["seconds"] = time.perf_counter() - t0
    data["cached"] = False
    if done_path is not None:
        write_all({done_path: json.dumps(data).encode()})
        if part_path.exists():
            part_path.unlink()
    return data
