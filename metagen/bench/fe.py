"""Benchmarks of the FE tier: its mesh levels against the finest, a cached repeat, and the
sweep over designs that the fitted mapping needs."""

from __future__ import annotations

import tempfile
import time

from ..design import Design
from . import say


# ------------------------------------------------------------------------------ FE tier
def run_fe(quick: bool = False, progress=None) -> dict:
    """The FE tier on the paper's design at each mesh level: time, dofs, memory and each
    quantity's change against the finest level run; then a cached repeat of the calibration
    (the cost a second predict pays)."""

    from ..fe import FECalibration, analyze, contact_geometry
    from ..fe.cache import cached_calibrate, store

    levels = ("coarse",) if quick else ("coarse", "default", "fine", "finest")
    results = []
    for level in levels:
        say(progress, f"fe: {level} mesh")
        results.append(analyze(Design(), level))
    ref = results[-1].quantities()
    rows = []
    for res in results:
        q = res.quantities()
        rows.append(
            {
                "level": res.level,
                "seconds": res.seconds["total"],
                "dofs": res.mesh.dofs,
                "elements": res.mesh.elements,
                "peak_memory_mb": res.peak_memory_mb,
                **q,
                **{f"{k}_change": abs(q[k] - ref[k]) / abs(ref[k]) for k in q},
            }
        )
    say(progress, "fe: a cached repeat")
    with tempfile.TemporaryDirectory() as tmp:
        # the coarse analysis just run, stored as its calibration (no second FE run)
        d = Design()
        cal = FECalibration(d.to_dict(), results[0], None, None, contact_geometry(d))
        store(cal, d, tmp, "coarse")
        t0 = time.perf_counter()
        _, hit = cached_calibrate(Design(), tmp, "coarse")
        repeat = time.perf_counter() - t0
    return {
        "design": "paper default",
        "rows": rows,
        "reference_level": levels[-1],
        "default_level": "default",
        "cached_repeat_seconds": repeat,
        "cached": hit,
    }


def format_fe(res: dict) -> str:
    lines = [
        f"FE tier: {res['design']}, each mesh level; change against the "
        f"{res['reference_level']} mesh"
    ]
    lines.append(
        f"  {'level':<8} {'dofs':>8} {'s':>6} {'MB':>6} {'Y_eff/Y':>8} {'k_b N m':>9} "
        f"{'delta_b':>8} {'dY':>6} {'dk_b':>6} {'ddb':>6}"
    )
    for r in res["rows"]:
        lines.append(
            f"  {r['level']:<8} {r['dofs']:>8} {r['seconds']:6.1f} {r['peak_memory_mb']:6.0f} "
            f"{r['Yeff_over_Y']:8.4f} {r['kb_N_m']:9.3e} {r['delta_b']:8.5f} "
            f"{r['Yeff_over_Y_change']:6.1%} {r['kb_N_m_change']:6.1%} {r['delta_b_change']:6.1%}"
        )
    lines.append(
        f"  a cached repeat of the calibration: {res['cached_repeat_seconds'] * 1e3:.1f} ms "
        "(goal 0.1 s)"
    )
    return "\n".join(lines)


def fe_sweep(n: int = 32, seed: int = 0, level: str = "default", progress=None) -> list[dict]:
    """The FE tier over a spread of valid designs (a Latin hypercube over a, b, c and pitch_z,
    invalid draws skipped): each design's mapped and FE constants side by side, the data a
    fitted mapping is to be fitted to. Deterministic for a seed."""
    import numpy as np

    from ..errors import MetagenError, ParameterError
    from ..fe import analyze, contact_geometry
    from ..model import params_from_design

    rng = np.random.default_rng(seed)
    ranges = {"a": (-0.28, -0.12), "b": (0.2, 0.34), "c": (4.3, 4.95), "pitch_z": (9.0, 11.5)}
    rows, tries = [], 0
    while len(rows) < n and tries < 20 * n:
        batch = {
            k: lo + (hi - lo) * (rng.permutation(n) + rng.random(n)) / n
            for k, (lo, hi) in ranges.items()
        }
        for i in range(n):
            if len(rows) >= n:
                break
            tries += 1
            kw = {k: float(round(v[i], 4)) for k, v in batch.items()}
            try:
                d = Design(**kw)
                m = params_from_design(d)
            except ParameterError:
                continue
            say(progress, f"fe sweep: design {len(rows) + 1} of {n}: {kw}")
            row = {
                **kw,
                "hinge_mm": d.thinnest_ligament,
                "mapped_k_N_per_m": m.k,
                "mapped_kb_N_m": m.kb,
                "mapped_theta_c_rad": m.theta_c,
            }
            try:
                res = analyze(d, level)
            except MetagenError as exc:
                rows.append({**row, "fe_error": str(exc)})
                continue
            row.update(
                fe_k_N_per_m=res.k_N_per_m,
                fe_kb_N_m=res.kb_N_m,
                fe_Yeff_over_Y=res.Yeff_over_Y,
                fe_Gs0_over_Y=res.Gs0_over_Y,
                fe_delta_b=res.delta_b,
                fe_mode_family=res.mode_family,
                fe_dofs=res.mesh.dofs,
                fe_seconds=res.seconds["total"],
            )
            try:
                c = contact_geometry(d)
                row.update(fe_theta_c_rad=c.theta_c, fe_arm_radius_mm=c.arm_radius_mm)
            except MetagenError as exc:
                row["fe_contact_error"] = str(exc)
            rows.append(row)
    return rows
