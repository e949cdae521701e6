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
    """``metagen design --verify none``: each README example as a fresh process (the cheap
    tier alone; ``--verify`` measures the FE-verified search), its candidates and time per
    candidate; and the
    vectorised screen against the per-design path it replaced (Design + screen_designs),
    per candidate, on the same random candidates."""
    import json

    import numpy as np

    from ..search.screen import evaluate

    rows = []
    for args in DESIGN_COMMANDS[:1] if quick else DESIGN_COMMANDS:
        say(progress, "metagen design " + " ".join(args))
        t0 = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-m", "metagen.cli", "design", *args, "--verify", "none", "--json"],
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
    designs, per_design = _per_design(kw)
    evaluate(**{k: v[:4] for k, v in kw.items()})  # warm (the paper's geometry, once)
    sec, res = median_time(lambda: _fresh(evaluate, kw), 3)
    big = {k: np.tile(v, 8) for k, v in kw.items()}
    sec_big, _ = median_time(lambda: _fresh(evaluate, big), 3)
    contact = _contact_construction(designs[: 20 if quick else 60])
    free = _every_variable_free(200 if quick else 600)
    return {
        "contact": contact,
        "every_variable_free": free,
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


def _per_design(kw: dict) -> tuple[list, float]:
    """The per-design path the screen replaced (Design + screen_designs) on the candidates
    ``kw`` (arrays by field): the valid designs and its seconds per candidate."""
    from ..errors import ParameterError
    from ..model.predict import screen_designs

    n = len(next(iter(kw.values())))
    t0 = time.perf_counter()
    designs = []
    for i in range(n):
        try:
            designs.append(Design(**{k: v[i].item() for k, v in kw.items()}))
        except ParameterError:
            pass
    screen_designs(designs)
    return designs, (time.perf_counter() - t0) / n


def _fresh(fn, kw: dict):
    """``fn(**kw)`` with the screen's row memos emptied first: each repeat computes every
    candidate (a search meets a row again only across searches)."""
    from ..part.features import COMPLIANCE, CONTACT

    COMPLIANCE.clear()
    CONTACT.clear()
    return fn(**kw)


def _every_variable_free(n: int) -> dict:
    """The screen per candidate over the whole default search box (a, b, c, pitch_z, pores,
    layers all drawn): with the pitch free every candidate has a grid of its own for its
    beams' compliance (:func:`metagen.part.features.compliance_rows`), against the
    per-design path (Design + screen_designs) on the same candidates."""
    import numpy as np

    from ..search.screen import evaluate

    rng = np.random.default_rng(2)
    box = dict(a=(-0.35, 0.0), b=(0.0, 0.42), c=(3.5, 5.4), pitch_z=(8.0, 13.0))
    kw = {k: rng.uniform(*v, n) for k, v in box.items()}
    kw["pores"] = rng.integers(6, 13, n)
    kw["layers"] = rng.integers(2, 11, n)
    sec, res = median_time(lambda: _fresh(evaluate, kw), 3)
    _, per_design = _per_design(kw)
    return {
        "candidates": n,
        "valid": int(res.valid.sum()),
        "vectorised_ms": 1e3 * sec / n,
        "per_design_ms": 1e3 * per_design,
    }


def _contact_construction(designs) -> dict:
    """theta_c and r of the screen's candidates: the vectorised construction
    (:func:`metagen.part.features.contact_rows`) per candidate, over the default search box,
    against the FE tier's per-design one it reproduces
    (:func:`metagen.fe.contact.contact_geometry`) on ``designs``."""
    import numpy as np

    from ..fe.contact import contact_geometry
    from ..fe.errors import FEError
    from ..part.features import contact_rows

    rng = np.random.default_rng(1)
    n = 4928  # a default search's first screen
    box = dict(a=(-0.35, 0.0), b=(0.0, 0.42), c=(3.5, 5.4), pores=(6, 13))
    kw = {k: rng.uniform(*v, n) for k, v in box.items()}
    kw["pores"] = np.floor(kw["pores"])
    sec, _ = median_time(lambda: contact_rows(r_outer=Design().r_outer, **kw), 3)

    def per_design():
        for d in designs:
            try:
                contact_geometry(d)
            except FEError:
                pass

    sec_one, _ = median_time(per_design, 1)
    return {
        "candidates": n,
        "vectorised_ms": 1e3 * sec / n,
        "per_design_designs": len(designs),
        "per_design_ms": 1e3 * sec_one / max(len(designs), 1),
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
    f = res.get("every_variable_free")
    if f:
        lines.append(
            f"  screen per candidate, all six variables free over the default box (a grid a "
            f"candidate): vectorised {f['vectorised_ms']:.3f} ms, per design "
            f"{f['per_design_ms']:.2f} ms ({f['per_design_ms'] / f['vectorised_ms']:.0f}x; "
            f"{f['valid']} of {f['candidates']} valid)"
        )
    c = res.get("contact")
    if c:
        lines.append(
            f"  contact construction (theta_c, r) per candidate: vectorised "
            f"{c['vectorised_ms']:.3f} ms ({c['candidates']} over the default box), the FE "
            f"tier's per-design one {c['per_design_ms']:.1f} ms ({c['per_design_designs']} "
            f"designs; {c['per_design_ms'] / c['vectorised_ms']:.0f}x)"
        )
    return "\n".join(lines)


# --------------------------------------------------------------------- the verified search
TARGET_KINDS = (("delta_b", "delta_c"), ("delta_c", "gn_sign"), ("delta_b", "gn_sign"))


def random_targets(n: int, seed: int = 0) -> list[list]:
    """``n`` seeded target sets that the cheap tier can reach: each from a random printable
    design's own cheap-tier prediction (a, b, c in the default bounds, the paper's other
    fields), two targets a set, at the command's default tolerances."""
    import numpy as np

    from ..errors import MetagenError
    from ..model import params_from_design
    from ..model.predict import screen
    from ..search.inverse import DEFAULT_BOUNDS, sign_target, value_target

    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        kw = {k: float(round(rng.uniform(*DEFAULT_BOUNDS[k]), 3)) for k in ("a", "b", "c")}
        try:
            d = Design(**kw)
            if d.thinnest_ligament < 0.4:  # clear of the printer's warning width
                continue
            r = screen([params_from_design(d)])[0]
        except MetagenError:
            continue
        kinds = TARGET_KINDS[len(out) % len(TARGET_KINDS)]
        if any(k in ("delta_b", "delta_c") and r[k] is None for k in kinds):
            continue
        ts = []
        for k in kinds:
            if k == "gn_sign":
                at = float(round(rng.uniform(0.02, 0.2), 3))
                sign = next(
                    (g["G_n_sign"] for g in r["regimes"] if g["from"] <= at < (g["to"] or 1)),
                    None,
                )
                if sign is None:
                    break
                ts.append(sign_target(f"{sign}@{at:g}"))
            else:
                ts.append(value_target(k, "--" + k.replace("_", "-"), f"{r[k]:.4g}"))
        if len(ts) == 2:
            out.append(ts)
    return out


def run_verify(n: int = 20, seed: int = 0, progress=None) -> dict:
    """The FE-verified search over ``n`` random reachable target sets: how often the design
    it returns meets its targets under its fe-anchored prediction (FE-in-the-loop's mesh), and the
    same for ``--verify none`` (its winner calibrated afterwards, to judge it), with the
    search times. In-process searches over the default three free variables."""
    from ..calibration import params_for
    from ..errors import MetagenError
    from ..search.inverse import DEFAULT_BOUNDS, Space, forward, search
    from ..search.verify import LEVEL, calibrate_all

    base = Design().to_dict()
    fixed = {k: base[k] for k in ("pores", "layers", "pitch_z", "r_outer", "r_inner")}
    fixed["clamp_height"] = base["clamp_height"]
    space = Space(
        ("a", "b", "c"),
        {k: DEFAULT_BOUNDS[k] for k in ("a", "b", "c")},
        fixed,
        {"tolerance": base["tolerance"], "clamps": base["clamps"]},
    )
    rows = []
    for i, ts in enumerate(random_targets(n, seed)):
        label = "; ".join(t.label for t in ts)
        row = {"targets": label}
        for mode in ("fe", "none"):
            say(progress, f"design --verify {mode}, target set {i + 1} of {n}: {label}")
            t0 = time.perf_counter()
            res = search(ts, space, verify=mode)
            row[f"{mode}_seconds"] = time.perf_counter() - t0
            row[f"{mode}_returned"] = bool(res["reachable"])
            hit = False
            if res["reachable"]:
                d = Design(**res["designs"][0]["design"])
                if mode == "none":  # judge the unverified answer by the same FE
                    calibrate_all([d, Design()])
                try:
                    p, _ = params_for(d, "fe-anchored", level=LEVEL)
                    hit = all(m["met"] for m in forward(d, ts, params=p)[1].values())
                except MetagenError:
                    hit = False
            row[f"{mode}_meets_under_fe"] = hit
        rows.append(row)
    k = len(rows)
    return {
        "rows": rows,
        "targets": k,
        "seed": seed,
        "verified_hit_rate": sum(r["fe_meets_under_fe"] for r in rows) / k,
        "verified_returned": sum(r["fe_returned"] for r in rows) / k,
        "unverified_hit_rate": sum(r["none_meets_under_fe"] for r in rows) / k,
        "unverified_returned": sum(r["none_returned"] for r in rows) / k,
        "median_seconds": {
            m: sorted(r[f"{m}_seconds"] for r in rows)[k // 2] for m in ("fe", "none")
        },
        "goal_hit_rate": 0.9,
        "level": LEVEL,
    }


def format_verify(res: dict) -> str:
    return "\n".join(
        [
            f"metagen design over {res['targets']} random reachable target sets (seed "
            f"{res['seed']}): hits = the returned design meets its targets under its "
            f"fe-anchored ({res.get('level', 'coarse')}-mesh FE) prediction",
            f"  --verify fe:   {res['verified_hit_rate']:.0%} of the target sets hit "
            f"(goal {res['goal_hit_rate']:.0%}); a design returned for "
            f"{res['verified_returned']:.0%}; median search {res['median_seconds']['fe']:.1f} s",
            f"  --verify none: {res['unverified_hit_rate']:.0%} hit; a design returned for "
            f"{res['unverified_returned']:.0%}; median search "
            f"{res['median_seconds']['none']:.1f} s",
        ]
    )
