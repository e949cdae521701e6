"""The virtual rheometer by nonlinear FE (``metagen test --tier fe``): the paper's experiments
on the design's own geometry, with every step's convergence, checkpointed and cached.

Experiments (:mod:`metagen.fe.rheometer` does the mechanics):

- ``compression``: plates free to rotate (torque-free), to delta_max or the walls' first
  contact: sigma / Y, the top's twist, the rings' rotations against delta;
- ``compression_clamped``: the plates held from turning, the same way (the rings' rotations);
- ``torsion``: from the clamped state at each pre-compression (the paper's protocol: "we use
  the clamped boundary condition and perform two series of torsion experiments"), the top
  turned on by phi_max at a fixed gap: F + F_n and F_s against phi, and G_n, G_s by the
  paper's definitions.

The result is a plain dict with the stable keys of issue 16 (``compression``,
``Yeff_pre_over_Y``, ``Yeff_plateau_over_Y``, ``delta_b``, ``delta_c_contact``,
``twist_coefficient``, ``torsion``, ``imperfection``, ``mesh``, ``solver``, ``seconds``,
``cached``); a quantity the run did not reach is None with its reason in ``reasons``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import struct
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..design import Design
from ..fe.forked import cores
from ..fe.rheometer_settings import DOMAINS, RHEOMETER_VERSION, Settings

# the FE stack (gmsh, scikit-fem, scipy's sparse solvers and MKL's thread control) is
# imported where a run computes: a cached run is read without it (0.35 s of a repeat's 1.9
# s; the factor module alone, scipy.sparse with its solvers, 0.3 s of 1.0 s on 2026-12-25)

PLATEAU_FROM = 1.3  # the plateau's slope is taken from delta = 1.3 delta_b ...
PLATEAU_TO = 0.9  # ... to 0.9 of delta_c (or to the last strain reached)
EVEN_MARGIN = 0.02  # the even family lower than the odd by more than this is reported


def cache_key(design: Design, settings: Settings) -> str:
    st = settings.to_dict()
    if st["domain"] == "wedge" and st["seed"] == "odd":  # the keys made before these existed
        del st["domain"], st["seed"]
    blob = json.dumps(
        {"version": RHEOMETER_VERSION, "design": design.to_dict(), "settings": st},
        sort_keys=True,
        default=repr,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


_RECORD_KEYS = (
    "delta",
    "phi_rad",
    "force_N",
    "stress_over_Y",
    "torque_N_mm",
    "twist_rad",
    "gap_mm",
    "iterations",
    "residual",
    "negative_eigenvalues",
)


def _columns(records: list[dict]) -> dict:
    keys = [k for k in records[0] if k != "ring_rotation_rad"] if records else _RECORD_KEYS
    out = {k: [r[k] for r in records] for k in keys}
    out["ring_rotation_rad"] = [r["ring_rotation_rad"] for r in records]
    return out


def rising(phi: np.ndarray) -> int:
    """The end (exclusive) of the twist's first rise: where |phi| has fallen back below 80 %
    of its largest so far, the buckled pattern has turned back (the paper's design, torque-
    free, peaks at 0.045 rad near delta = 0.009 and reverses by 0.025), and the square-root
    law of the onset holds only before that."""
    a = np.abs(np.asarray(phi, float))
    peak = np.maximum.accumulate(a) if len(a) else a
    back = np.flatnonzero((a < 0.8 * peak) & (peak >= 1e-3))
    return int(back[0]) if len(back) else len(a)


def twist_peak(delta: np.ndarray, phi: np.ndarray) -> dict | None:
    """The first rise's largest twist and where, with where the twist changes sign after
    it (None where it does not) and whether it is the path's last state (the twist rose to
    the end, no peak): the onset's law holds up to the peak only."""
    end = rising(phi)
    if end == 0 or np.abs(phi[:end]).max() < 1e-3:
        return None
    k = int(np.argmax(np.abs(phi[:end])))
    sign = np.sign(phi[k])
    flip = np.flatnonzero(np.sign(phi[k:]) == -sign)
    return {
        "delta": float(delta[k]),
        "twist_rad": float(phi[k]),
        "reverses_at_delta": float(delta[k + flip[0]]) if len(flip) else None,
        "at_last_state": bool(k == len(phi) - 1),  # no peak: the twist rose to the end
    }


def twist_fit(delta: np.ndarray, phi: np.ndarray):
    """phi = A sqrt(delta - delta_b) fitted on phi^2 = A^2 (delta - delta_b) over the points
    of the twist's first rise (:func:`rising`) where it has grown to between 20 % and 80 %
    of its peak: (A, delta_b), or None where the twist never grows (no buckling in the twist
    mode)."""
    end = rising(phi)
    delta, phi = np.asarray(delta, float)[:end], np.abs(np.asarray(phi, float)[:end])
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


def _compression(b, free_rotation: bool, keep, progress, so_far: str, save):
    """One compression, as the partial record keeps it (checkpointed at every step under
    ``so_far``), and the states kept at the ``keep`` strains."""
    from ..fe.rheometer import compress

    t = time.perf_counter()
    recs, steps, kept, why, st = compress(
        b, free_rotation, keep=keep, progress=progress, checkpoint=lambda r: save(so_far, r)
    )
    result = {
        "records": recs,
        "steps": [asdict(s) for s in steps],
        "why": why,
        "stats": st,
        "seconds": time.perf_counter() - t,
    }
    return result, kept


def _not_run() -> dict:
    """An experiment that was not asked for: no records, and that as its reason."""
    why = "not run: not asked for (--experiments)"
    return {"records": [], "steps": [], "why": {"reason": why}, "stats": {}, "not_run": why}


# the gap (:class:`~metagen.fe.rheometer.Gap`) pairs wall nodes whose normals face each other
# across a void within its reach: a pore without teeth (a round one, say) has none
NO_FACING_WALLS = (
    "no two pore walls face each other across a pore within the gap's reach (a pore without "
    "teeth, such as a round one): the walls cannot meet, so there is no contact onset to find"
)


def _contact(experiment: dict):
    """First contact of a compression: the gap's zero interpolated between its last two
    states, or None with the reason."""
    if experiment.get("not_run"):
        return None, experiment["not_run"]
    rec = experiment["records"]
    if not math.isfinite(experiment["why"].get("initial_gap_mm", 0.0)):
        return None, NO_FACING_WALLS
    g = [r["gap_mm"] for r in rec]
    if g[-1] <= 0.0 and len(g) >= 2:
        d1, d0 = rec[-1]["delta"], rec[-2]["delta"]
        return float(d0 + (d1 - d0) * g[-2] / (g[-2] - g[-1])), None
    return None, (
        f"the facing pore walls did not touch by delta = {rec[-1]['delta']:.4f} "
        f"(smallest gap {rec[-1]['gap_mm']:.4f} mm of {experiment['why']['initial_gap_mm']:.4f})"
    )


def _curve(
    d: np.ndarray,
    s: np.ndarray,
    tw: np.ndarray,
    dc: float | None,
    what: str,
    linear: float | None = None,
    negative: np.ndarray | None = None,
    linear_name: str = "the linear FE onset",
):
    """One compression's numbers: (Y_eff before buckling, plateau slope, A, delta_b,
    reasons), each None with its reason where the curve does not have it. ``tw`` is the
    rotation whose growth marks the onset (``what`` names it). A path that stopped before
    ``linear`` (the linear onset of its own problem, ``linear_name``) has no onset: what the
    rotation did by then is the imperfection's coupling (a one-layer part run to 0.004 fitted
    "delta_b 0.0017" from a twist of 2 mrad, its torque-free linear onset 0.0103).
    ``negative``: the states' negative eigenvalues, where a rotation that did not grow still
    passed a bifurcation (a perfect part stays on its untwisted branch)."""
    if len(d) == 0:
        why = "the compression was not run (--experiments)"
        return (
            None,
            None,
            None,
            None,
            dict.fromkeys(
                ("delta_b", "twist_coefficient", "Yeff_pre_over_Y", "Yeff_plateau_over_Y"), why
            ),
        )
    reasons = {}
    fit = twist_fit(d, tw)
    A, db = (None, None) if fit is None else fit
    lost = None
    if negative is not None:
        neg = np.array([0 if v is None else v for v in negative], dtype=float)
        if len(neg) == len(d) and (neg > 0).any():
            lost = float(d[np.argmax(neg > 0)])
    if fit is None:
        reasons["delta_b"] = reasons["twist_coefficient"] = (
            f"{what} did not grow before the compression stopped: no buckling in the twist mode"
            if lost is None
            else f"{what} did not grow, though the tangent lost stability by delta = "
            f"{lost:.4g}: the path passed the bifurcation on its untwisted branch (nothing "
            "seeded this twist: --imperfection)"
        )
    elif linear is not None and d.max() < linear:
        A = db = None
        reasons["delta_b"] = reasons["twist_coefficient"] = (
            f"the compression stopped at delta = {d.max():.4g}, before {linear_name} "
            f"({linear:.4g}): {what} of {np.abs(tw).max():.2g} rad by then is the "
            "imperfection's coupling, not a buckling"
        )
    # before buckling: sigma = Y_eff delta through the origin, over the states up to half the
    # onset (one state suffices)
    pre = (d > 0) & (d <= (0.5 * db if db else 0.5 * d.max()))
    Ypre = float(np.sum(s[pre] * d[pre]) / np.sum(d[pre] ** 2)) if pre.any() else None
    if Ypre is None:
        reasons["Yeff_pre_over_Y"] = "no state before half the onset"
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
    return Ypre, plateau, A, db, reasons


def summarise(data: dict) -> dict:
    """The headline numbers from the curves, each None with a reason where not reached: the
    torque-free compression's (the top's twist marks its onset) at the top level, the clamped
    one's (the rings' largest rotation marks it) under ``clamped``."""
    c = data["compression"]
    dc = data["delta_c_contact"]
    onsets = [data.get(k) for k in ("delta_b_linear", "delta_b_linear_even")]
    linear = min((x for x in onsets if x is not None and x > 0), default=None)
    # the torque-free compression's own linear onset where its run found it (runs before
    # had only the clamped tier's, which holds the top: a short part twists far earlier)
    free = data.get("delta_b_linear_torque_free")
    Ypre, plateau, A, db, reasons = _curve(
        np.array(c["delta"]),
        np.array(c["stress_over_Y"]),
        np.array(c["twist_rad"]),
        c.get("delta_c_contact", dc),
        "the top's twist",
        free if free is not None else linear,
        c.get("negative_eigenvalues"),
        "the torque-free linear onset" if free is not None else "the linear FE onset",
    )
    if dc is None:
        reasons["delta_c_contact"] = data.get("contact_reason") or "no contact before delta_max"
    clamped = None
    cc = data.get("compression_clamped")
    if cc is not None:
        rings = np.array(
            [
                np.nanmax(np.abs(r)) if np.isfinite(r).any() else 0.0
                for r in (np.asarray(x, float) for x in cc["ring_rotation_rad"])
            ]
        )
        cY, cP, _cA, cdb, creasons = _curve(
            np.array(cc["delta"]),
            np.array(cc["stress_over_Y"]),
            rings,
            cc.get("delta_c_contact"),
            "the rings' rotation",
            linear,
            cc.get("negative_eigenvalues"),
        )
        creasons.pop("twist_coefficient", None)
        clamped = {
            "Yeff_pre_over_Y": cY,
            "Yeff_plateau_over_Y": cP,
            "delta_b": cdb,
            "reasons": creasons,
        }
    gn = [t for t in data["torsion"] if t.get("G_n_over_Y") is not None]
    ratio = None
    if gn:
        ratio = max(abs(t["G_n_over_Y"] / t["G_s_over_Y"]) for t in gn if t["G_s_over_Y"])
    return {
        "Yeff_pre_over_Y": Ypre,
        "Yeff_plateau_over_Y": plateau,
        "delta_b": db,
        "twist_coefficient": A,
        "twist_peak": twist_peak(np.array(c["delta"]), np.array(c["twist_rad"])),
        "largest_abs_G_n_over_G_s": ratio,
        "clamped": clamped,
        "reasons": reasons,
    }


# the reasons that summarise() gives (the rest, the torsions' and the domain's, are the run's)
HEADLINE_REASONS = (
    "delta_b",
    "twist_coefficient",
    "Yeff_pre_over_Y",
    "Yeff_plateau_over_Y",
    "delta_c_contact",
)


def _no_facing_walls(curve: dict | None) -> bool:
    """Whether a compression's gap was never defined: no facing walls (:data:`NO_FACING_WALLS`;
    a record holds inf or, read back from strict JSON, null for every state)."""
    g = (curve or {}).get("gap_mm") or []
    return bool(g) and all(x is None or not math.isfinite(x) for x in g)


def read_finished(path: Path) -> dict:
    """A finished run's record as :func:`run` returns it from the cache: its headline
    numbers recomputed from its curves by today's rules (:func:`_headline`)."""
    data = json.loads(Path(path).read_text())
    _headline(data)
    return data


def _headline(data: dict) -> dict:
    """The headline numbers and their reasons put into ``data`` from its curves
    (:func:`summarise`), replacing any a cached record holds: they are a pure function of
    the curves, so a run finished under older rules reads back under today's."""
    # a run finished before the reason for a part without facing walls was its own: the
    # gap's curves say so (every state's gap undefined)
    curves = [data.get("compression"), data.get("compression_clamped")]
    for curve in curves:
        if _no_facing_walls(curve) and curve.get("delta_c_contact") is None:
            curve["contact_reason"] = NO_FACING_WALLS
    if data.get("delta_c_contact") is None and all(map(_no_facing_walls, curves)):
        data["contact_reason"] = NO_FACING_WALLS
    headline = summarise(data)
    data.update({k: v for k, v in headline.items() if k not in ("reasons", "clamped")})
    if headline["clamped"] is not None:
        data["compression_clamped"]["summary"] = headline["clamped"]
    kept = {k: v for k, v in data.get("reasons", {}).items() if k not in HEADLINE_REASONS}
    data["reasons"] = {**kept, **headline["reasons"]}
    return headline


EXPERIMENTS = ("clamped", "torsion", "free")


def run(
    design: Design,
    settings: Settings,
    *,
    cache: Path | None = None,
    progress=None,
    experiments=EXPERIMENTS,
) -> dict:
    """The ``experiments`` (all by default: ``clamped`` compression, the ``torsion`` s from
    it, the torque-free compression ``free``); with ``cache`` a finished run is read back
    (``cached`` True) and an unfinished one resumes from its last finished experiment. A
    subset is kept in the partial record, so that a later run of the rest resumes from it;
    what was not asked for is reported so, with empty curves."""
    from ..io.atomic import write_all

    t0 = time.perf_counter()
    key = cache_key(design, settings)
    done_path = None if cache is None else Path(cache) / f"{key}.json"
    part_path = None if cache is None else Path(cache) / f"{key}.partial.json"
    if done_path is not None and done_path.exists():
        data = read_finished(done_path)
        data["cached"] = True
        data["seconds"] = time.perf_counter() - t0
        return data
    from ..fe.factor import mkl_threads, mkl_threads_here
    from ..fe.rheometer import body, free_seed, moduli, twist

    partial = {}
    if part_path is not None and part_path.exists():
        partial = json.loads(part_path.read_text())
    # the torque-free compression's own record, where it ran beside the rest (see below)
    free_path = None if cache is None else Path(cache) / f"{key}.free.partial.json"
    if free_path is not None and free_path.exists():
        partial.update(json.loads(free_path.read_text()))

    def save(name: str, value) -> None:
        partial[name] = value
        if part_path is not None:
            part_path.parent.mkdir(parents=True, exist_ok=True)
            write_all({part_path: json.dumps(partial).encode()})

    weights = {"mesh": 0.05, "clamped": 0.25, "torsion": 0.2, "free": 0.5}
    done = {"mesh": 0.0, "free": 0.0, "clamped": 0.0, "torsion": 0.0}

    beside = None  # the torque-free compression's process, where it runs beside this one

    def tick(stage):
        def f(x):
            done[stage] = min(1.0, x)
            if beside is not None:
                done["free"] = beside.fraction
                if beside.finished:  # this process is alone now: back to both cores
                    mkl_threads_here(0)
            if progress is not None:
                progress(sum(weights[k] * done[k] for k in weights), stage)

        return f

    experiments = set(experiments)
    unknown = experiments - set(EXPERIMENTS)
    if unknown:
        raise ValueError(f"unknown experiments {sorted(unknown)}: expected some of {EXPERIMENTS}")
    keep = sorted(settings.torsion_deltas) if "torsion" in experiments else []
    torsion_names = [f"torsion@{d:g}" for d in keep]
    needs = {
        "clamped": bool(experiments & {"clamped", "torsion"})
        and ("clamped" not in partial or not all(n in partial for n in torsion_names)),
        "free": "free" in experiments and "free" not in partial,
    }
    b = None
    if any(needs.values()) or "meta" not in partial:
        tb = time.perf_counter()
        b = body(design, settings)
        save(
            "meta",
            {
                "delta_b_linear": b.wedge.delta_b_linear,
                "delta_b_even": b.wedge.delta_b_even,
                "amplitude_mm": b.amplitude_mm,
                "elements": int(len(b.wedge.tets)),
                "dofs": int(3 * len(b.X)),
                "unknowns": int(b.T.shape[1]),
                "seconds": time.perf_counter() - tb,
            },
        )
    meta = partial["meta"]
    tick("mesh")(1.0)
    stats = {"steps": 0, "newton_iterations": 0, "factorizations": 0, "failures": []}

    def account(name, steps, st):
        stats["steps"] += sum(1 for s in steps if s["converged"])
        stats["newton_iterations"] += sum(s["iterations"] for s in steps if s["converged"])
        stats["factorizations"] += st.get("factorizations", 0)
        for s in steps:
            if not s["converged"] or s["note"]:
                r = s["residual"]
                ok = r is not None and math.isfinite(r)  # records of old runs held NaN
                stats["failures"].append({"experiment": name, **s, "residual": r if ok else None})

    def free_compression(progress_free, save_free) -> dict:
        ts = time.perf_counter()
        bf, seed = free_seed(b)
        ts = time.perf_counter() - ts
        result, _kept = _compression(bf, True, (), progress_free, "free_so_far", save_free)
        result["seed"], result["seconds"] = seed, result["seconds"] + ts
        return result

    def clamped_and_torsions():
        kept = {}
        if needs["clamped"]:
            result, kept = _compression(b, False, keep, tick("clamped"), "clamped_so_far", save)
            save("clamped", result)
        clamped = partial.get("clamped") or _not_run()
        tick("clamped")(1.0)
        # --- torsions at a fixed gap from the clamped states
        torsion, tors_curves, tors_reasons = [], {}, {}
        for k, d in enumerate(keep):
            name = f"torsion@{d:g}"
            if name not in partial and d in kept:
                tt = time.perf_counter()
                r, stp, sst = twist(
                    b,
                    kept[d],
                    d,
                    progress=lambda x, k=k: tick("torsion")((k + x) / max(1, len(keep))),
                )
                save(
                    name,
                    {
                        "records": r,
                        "steps": [asdict(s) for s in stp],
                        "stats": sst,
                        "seconds": time.perf_counter() - tt,
                    },
                )
            if name not in partial:
                cr = clamped["records"][-1]
                tors_reasons[f"{d:g}"] = (
                    f"the clamped compression stopped at delta = {cr['delta']:.4f} "
                    f"({clamped['why']['reason']}) before this pre-compression"
                )
                continue
            tr = partial[name]
            torsion.append(moduli(design, settings, tr["records"], d))
            tors_curves[f"{d:g}"] = _columns(tr["records"])
            account(name, tr["steps"], tr["stats"])
        if "torsion" not in experiments:
            for d in settings.torsion_deltas:
                tors_reasons[f"{d:g}"] = "not asked for (--experiments)"
        kept.clear()
        tick("torsion")(1.0)
        return clamped, torsion, tors_curves, tors_reasons

    # the paper's protocol: the torsions start from the *clamped* pre-compression, so that
    # compression runs first (keeping the torsions' starting states), then the torsions at a
    # fixed gap; the torque-free compression (the twist; the longest: its soft mode makes
    # every step past the onset a hard one) needs neither, so on two cores it runs beside
    # them in a forked process (:class:`_Beside`), else after them
    if needs["free"] and needs["clamped"] and cores() >= 2:
        b.congruence_map(build=True)  # built once, here: the forked process inherits it
        beside = _Beside(free_compression, free_path)
    try:
        with mkl_threads(1) if beside is not None else contextlib.nullcontext():
            clamped, torsion, tors_curves, tors_reasons = clamped_and_torsions()
    except BaseException:
        if beside is not None:
            beside.stop()
        raise
    # --- torque-free compression (the top free to turn: the twist)
    if beside is not None:
        record = beside.result(lambda: tick("free")(beside.fraction))
        tick("free")(beside.fraction)
        save("free", record)
    elif needs["free"]:
        save("free", free_compression(tick("free"), save))
    free = partial.get("free") or _not_run()
    account("compression", free["steps"], free["stats"])
    account("compression_clamped", clamped["steps"], clamped["stats"])
    fr = free["records"]
    dc_free, free_reason = _contact(free)
    dc_clamped, clamped_reason = _contact(clamped)
    # the part's first self-contact: the earlier of the two compressions' (the paper saw it
    # at one strain in both)
    met = [(v, k) for v, k in ((dc_free, "torque-free"), (dc_clamped, "clamped")) if v is not None]
    dc, dc_from = min(met) if met else (None, None)
    contact_reason = (
        None
        if met
        else free_reason
        if free_reason == clamped_reason
        else f"torque-free: {free_reason}; clamped: {clamped_reason}"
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
            "delta_c_contact": dc_free,
            "contact_reason": free_reason,
        },
        "compression_clamped": {
            **_columns(clamped["records"]),
            "stopped": clamped["why"]["reason"],
            "delta_c_contact": dc_clamped,
            "contact_reason": clamped_reason,
        },
        "torsion": torsion,
        "torsion_curves": tors_curves,
        "delta_c_contact": dc,
        "delta_c_from": dc_from,
        "contact_reason": contact_reason,
        "delta_b_linear": meta["delta_b_linear"],
        "delta_b_linear_even": meta["delta_b_even"],
        "delta_b_linear_torque_free": (free.get("seed") or {}).get("delta_b_linear"),
        "imperfection": {
            "mode": {
                "odd": "the linear tier's lowest twist mode odd about mid-height",
                "even": "the linear tier's lowest twist mode even about mid-height",
                "both": "the sum of the linear tier's lowest twist modes odd and even about "
                "mid-height (each of largest displacement 1, the sum rescaled)",
            }[settings.seed],
            "fraction_of_thinnest_hinge": settings.imperfection,
            "amplitude_mm": meta["amplitude_mm"],
            # the torque-free compression's own seed (same amplitude), where it ran
            "torque_free": free.get("seed"),
        },
        "mesh": {
            "level": settings.level,
            "domain": DOMAINS[settings.domain],
            "elements": meta["elements"],
            "dofs": meta["dofs"],
            "unknowns": meta["unknowns"],
        },
        "solver": stats,
        "settings": settings.to_dict(),
    }
    headline = _headline(data)
    even, odd = meta["delta_b_even"], meta["delta_b_linear"]
    if settings.domain == "wedge" and even < (1.0 - EVEN_MARGIN) * odd:
        # the domain's limit, said where it matters: the clamped curve past that strain
        headline["reasons"]["compression_clamped"] = (
            f"the linear tier's even twist family (rings turning most at mid-height, the "
            f"paper's clamped pattern) buckles at delta = {even:.4g}, below the odd family's "
            f"{odd:.4g} that this domain holds: past {even:.4g} the clamped curve (and the "
            "torsions started from it) is not this part's; --domain sector holds both"
        )
    data["reasons"] = {
        **headline["reasons"],
        **{f"torsion@{k}": v for k, v in tors_reasons.items()},
    }
    data["seconds"] = time.perf_counter() - t0
    data["cached"] = b is None  # nothing computed: every result asked for was on file
    data["experiments"] = [e for e in EXPERIMENTS if e in experiments]
    # the FE work behind these results, however many runs it took (None where a record
    # predates the timing)
    asked = (["clamped"] if experiments & {"clamped", "torsion"} else []) + (
        ["free"] if "free" in experiments else []
    )
    parts = [meta] + [partial[k] for k in (*asked, *torsion_names) if k in partial]
    times = [x.get("seconds") for x in parts]
    data["compute_seconds"] = None if None in times else float(sum(times))
    if done_path is not None and experiments == set(EXPERIMENTS):
        write_all({done_path: json.dumps(data).encode()})
        for path in (part_path, free_path):
            if path.exists():
                path.unlink()
    return data


class _Beside:
    """The torque-free compression in a forked process beside this one's clamped
    compression and torsions, each process on one MKL thread while both run (two a
    process would spin on each other's cores), the survivor back on the machine's count
    once the other is done. ``job(progress, save)`` runs in the child; its checkpoints go
    to its own partial record ``path`` (this process writes the other one), which a
    resumed run reads back; its progress (0..1) is shared through a page of memory."""

    def __init__(self, job, path: Path | None):
        import mmap

        from ..fe.factor import mkl_threads_here
        from ..fe.forked import Forked

        self._shared = mmap.mmap(-1, 24)  # child's fraction, child done, parent done
        own: dict = {}

        def save(name: str, value) -> None:
            from ..io.atomic import write_all

            own[name] = value
            if path is not None:
                path.parent.mkdir(parents=True, exist_ok=True)
                write_all({path: json.dumps(own).encode()})

        def progress(x: float) -> None:
            self._put(0, min(1.0, x))
            if self._get(2) and not alone[0]:  # the clamped side finished: both cores
                mkl_threads_here(0)
                alone[0] = True

        def child():
            mkl_threads_here(1)
            try:
                out = job(progress, save)
                save("free", out)
                return out
            finally:
                self._put(1, 1.0)

        alone = [False]
        self._child = Forked(child)

    def _put(self, i: int, v: float) -> None:
        struct.pack_into("d", self._shared, 8 * i, v)

    def _get(self, i: int) -> float:
        return struct.unpack_from("d", self._shared, 8 * i)[0]

    @property
    def fraction(self) -> float:
        return self._get(0)

    @property
    def finished(self) -> bool:
        return self._get(1) > 0.0

    def result(self, tick) -> dict:
        """Tell the child it is alone now, wait for it (``tick()`` about once a second) and
        return its record; raise what it raised."""
        self._put(2, 1.0)
        status, value = self._child.result(tick=tick)
        if status == "raised":
            raise value
        if status != "ok":
            from ..fe.errors import FESolveError

            raise FESolveError(f"the torque-free compression's process stopped ({status})")
        return value

    def stop(self) -> None:
        self._child.stop()
