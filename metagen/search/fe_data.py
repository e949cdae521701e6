"""FE data over the search's whole domain: the draws, one calibration a design, the CSV.

The surrogate (:mod:`metagen.model.surrogate`) is fitted on these rows, so its validated
domain is the search domain (:data:`metagen.search.inverse.DEFAULT_BOUNDS`: every free
variable of ``metagen design``, round pores, 6 to 12 pores, pitches and layers included).
Three draws, each a list of valid, printable designs (the only ones a search may return):

- ``space-filling``: a Latin hypercube over a, b, c, pitch_z, pores and layers, with a tenth
  of the points on the round-pore corner (a = b = 0) and a tenth on the b = 0 edge, where
  the search goes for soft hinges;
- ``holdout``: the same kind of draw from another seed, which no fit ever sees;
- ``adaptive``: designs picked from a large pool where the surrogate fitted so far is least
  certain (:func:`adaptive_draw`).

Each design is one task of :func:`metagen.io.sweep.run_sweep` (in-process or Dask,
streamed, resumable) and one FE calibration through the user's cache, so a design the sweep
has calibrated costs ``metagen design --verify`` a file read.
"""

from __future__ import annotations

import math

import numpy as np

from ..design import Design, PrinterProfile
from ..errors import MetagenError, ParameterError

DRAWS = ("space-filling", "holdout", "adaptive")
DRAW_SEEDS = {"space-filling": 0, "holdout": 1, "adaptive": 2}
DIGITS = {"a": 4, "b": 4, "c": 3, "pitch_z": 2}
FIELDS = ("a", "b", "c", "pitch_z", "pores", "layers")
COLUMNS = (
    "key",
    "draw",
    "level",
    *FIELDS,
    "hinge_mm",
    "fe_k_N_per_m",
    "fe_kb_N_m",
    "fe_Yeff_over_Y",
    "fe_Gs0_over_Y",
    "fe_delta_b",
    "fe_mode_family",
    "fe_dofs",
    "fe_seconds",
    "fe_algorithm_3d",
    "fe_wall_size_repair",
    "fe_volume_error",
    "fe_theta_c_rad",
    "fe_arm_radius_mm",
    "fe_contact_error",
    "fe_error",
    "fe_wall_surfaces",  # last: added after the first sweep (geometry.ATTEMPTS)
)


def _bounds() -> dict:
    from .inverse import DEFAULT_BOUNDS

    return {k: DEFAULT_BOUNDS[k] for k in FIELDS}


def _valid(kw: dict, printer: PrinterProfile) -> Design | None:
    """The design when it is valid and its thinnest ligament prints, else None."""
    try:
        d = Design(**kw)
    except ParameterError:
        return None
    return d if d.thinnest_ligament >= printer.ligament_error else None


def _design_kw(u: np.ndarray, bounds: dict) -> dict:
    """Design fields from a point of the unit cube (integers for pores and layers, the other
    fields rounded as the search rounds its answers)."""
    kw = {}
    for x, name in zip(u, FIELDS, strict=True):
        lo, hi = bounds[name]
        if name in ("pores", "layers"):
            kw[name] = int(min(hi, lo + math.floor(x * (hi - lo + 1))))
        else:
            kw[name] = float(round(lo + x * (hi - lo), DIGITS[name]))
    return kw


def space_filling(n: int, seed: int = 0, printer: PrinterProfile | None = None) -> list[dict]:
    """``n`` valid, printable designs (as field dicts) from a Latin hypercube over the search
    bounds, a tenth on the round-pore corner and a tenth on the b = 0 edge. Deterministic for
    a seed; a draw of n is the first n of a draw of more only within one corner share, so
    keep n fixed for a sweep that is to resume."""
    from scipy.stats import qmc

    printer = printer or PrinterProfile()
    bounds = _bounds()
    round_n = edge_n = n // 10
    quotas = {"round": round_n, "edge": edge_n, "free": n - round_n - edge_n}
    out: dict[str, list[dict]] = {k: [] for k in quotas}
    seen = set()
    for kind, need in quotas.items():
        rng_seed = seed * 1000 + list(quotas).index(kind)
        sampler = qmc.LatinHypercube(d=len(FIELDS), seed=rng_seed)
        for _ in range(50):
            if len(out[kind]) >= need:
                break
            for u in sampler.random(max(4 * need, 8)):
                kw = _design_kw(u, bounds)
                if kind == "round":
                    kw["a"], kw["b"] = 0.0, 0.0
                elif kind == "edge":
                    kw["b"] = 0.0
                key = tuple(kw[f] for f in FIELDS)
                if key in seen or _valid(kw, printer) is None:
                    continue
                seen.add(key)
                out[kind].append(kw)
                if len(out[kind]) >= need:
                    break
    return out["free"] + out["round"] + out["edge"]


def tasks_of(draw: str, designs: list[dict], level: str):
    """One sweep task a design, keyed by the draw and its index (stable across runs)."""
    from ..io.sweep import Task

    return [
        Task(f"{draw}-{i:04d}", {"draw": draw, "level": level, "design": kw}, n=1)
        for i, kw in enumerate(designs)
    ]


def calibrate_point(payload: dict) -> list[dict]:
    """One design through the FE tier (through the user's cache): its row. A design the FE
    tier cannot analyse gives a row with the reason in ``fe_error``, never a number."""
    from ..calibration import fe_calibration

    kw, level = payload["design"], payload["level"]
    d = Design(**kw)
    row = {"draw": payload["draw"], "level": level, **kw, "hinge_mm": d.thinnest_ligament}
    try:
        cal, _ = fe_calibration(d, level)
    except MetagenError as exc:
        return [{**row, "fe_error": str(exc)}]
    res = cal.result
    row.update(
        fe_k_N_per_m=res.k_N_per_m,
        fe_kb_N_m=res.kb_N_m,
        fe_Yeff_over_Y=res.Yeff_over_Y,
        fe_Gs0_over_Y=res.Gs0_over_Y,
        fe_delta_b=res.delta_b,
        fe_mode_family=res.mode_family,
        fe_dofs=res.mesh.dofs,
        fe_seconds=res.seconds["total"],
        fe_algorithm_3d=res.mesh.algorithm_3d,
        fe_wall_size_repair=res.mesh.wall_size_repair,
        fe_wall_surfaces=res.mesh.wall_surfaces,
        fe_volume_error=res.mesh.volume_error,
        fe_contact_error=cal.contact_error,
    )
    if cal.contact is not None:
        row.update(fe_theta_c_rad=cal.contact.theta_c, fe_arm_radius_mm=cal.contact.arm_radius_mm)
    return [row]


def run(
    draw: str,
    n: int,
    csv_path,
    *,
    level: str = "coarse",
    scheduler: str | None = None,
    n_workers: int | None = None,
    engine: str = "dask",
    progress=None,
    designs: list[dict] | None = None,
):
    """The FE sweep of one draw into ``csv_path`` (resumable: whole rows already there are
    kept). ``designs`` replaces the draw's own list (the adaptive draw passes its picks)."""
    from ..io.sweep import run_sweep

    if draw not in DRAWS:
        raise ParameterError("draw", draw, "one of " + ", ".join(DRAWS))
    if designs is None:
        if draw == "adaptive":
            raise ParameterError("draw", draw, "space-filling or holdout (adaptive needs picks)")
        designs = space_filling(n, DRAW_SEEDS[draw])
    return run_sweep(
        tasks_of(draw, designs, level),
        calibrate_point,
        csv_path,
        scheduler,
        progress,
        columns=COLUMNS,
        key="key",
        engine=engine,
        n_workers=n_workers,
    )


def anchor_of(level: str) -> dict:
    """The paper's design through the FE tier at ``level`` (through the cache): the
    denominators of the surrogate's log-ratios."""
    from ..calibration import fe_calibration

    cal, _ = fe_calibration(Design(), level)
    return {
        "k": cal.result.k_N_per_m,
        "kb": cal.result.kb_N_m,
        "theta_c": cal.contact.theta_c,
        "r_mm": cal.contact.arm_radius_mm,
        "level": level,
    }


def _covers(rows: list[dict], refined: list[dict]) -> bool:
    """Whether every row with FE values has a refined row with FE values (paired by key)."""
    have = {r["key"] for r in refined if r.get("fe_k_N_per_m")}
    return bool(refined) and all(r["key"] in have for r in rows if r.get("fe_k_N_per_m"))


def rows_of(path) -> list[dict]:
    from pathlib import Path

    from ..io.sweep import read_csv

    return read_csv(path)[1] if Path(path).exists() else []


def convergence(
    folder,
    *,
    scheduler: str | None = None,
    n_workers: int | None = None,
    engine: str = "dask",
    progress=None,
) -> dict:
    """The sweep again at the default mesh (``metagen bench fe-sweep --convergence``): each
    point of the space-filling, adaptive and held-out draws in ``folder`` gets its own
    convergence, in ``<draw>-default.csv`` beside its coarse row (the same keys; resumable,
    so it can be run a piece at a time; the fit and its held-out measures then use these
    rows: :func:`sweep_and_fit`), and the report measures the coarse
    data's error over the pairs done: each constant's change as ``metagen bench fe-sweep``
    reports the held-out designs', the log sd that the bands add for it (``mesh_term``,
    against the shipped surrogate's ``mesh_sd``) and how the change spreads
    (:func:`~metagen.search.surrogate_fit.mesh_spread`: its mean, the share inside the bands'
    term, its size by hinge)."""
    from pathlib import Path

    from ..model.surrogate import load
    from . import surrogate_fit as sf

    folder = Path(folder)
    coarse, default = [], []
    held = {"designs": 0, "pairs": 0}
    for draw in ("space-filling", "adaptive", "holdout"):
        rows = rows_of(folder / f"{draw}.csv")
        if not rows and draw != "space-filling":
            continue  # a sweep run with --adaptive 0, say
        if not rows:
            raise ParameterError(
                "the FE data", str(folder / f"{draw}.csv"), "the sweep's CSV (run the sweep first)"
            )
        # the tasks are keyed by their index: the same design must get the same key
        rows = sorted(rows, key=lambda r: r["key"])
        if [r["key"] for r in rows] != [f"{draw}-{i:04d}" for i in range(len(rows))]:
            raise ParameterError(
                "the FE data",
                str(folder / f"{draw}.csv"),
                f"rows keyed {draw}-0000 on without a gap (the sweep's own CSV)",
            )
        designs = [{f: getattr(sf.design_of(r), f) for f in FIELDS} for r in rows]
        out = folder / f"{draw}-default.csv"
        run(
            draw,
            len(designs),
            out,
            level="default",
            designs=designs,
            scheduler=scheduler,
            n_workers=n_workers,
            engine=engine,
            progress=None
            if progress is None
            else (
                lambda done, total, d=draw: progress(f"{d} at the default mesh: {done} of {total}")
            ),
        )
        if draw == "holdout":  # measured at the fit's level, never fitted on
            held = {
                "designs": len(rows),
                "pairs": sum(1 for r in rows_of(out) if not r.get("fe_error")),
            }
            continue
        coarse += rows
        default += rows_of(out)
    anchors = (anchor_of("coarse"), anchor_of("default"))
    shipped = load().info.get("mesh_sd", {})
    return {
        "pairs": sum(1 for r in default if not r.get("fe_error")),
        "designs": len(coarse),
        "held_out": held,
        "anchors": {"coarse": anchors[0], "default": anchors[1]},
        "coarse_vs_default": sf.mesh_change(coarse, default, anchors),
        "mesh_sd": sf.mesh_term(coarse, default, anchors),
        "mesh_sd_shipped": shipped,
        "spread": sf.mesh_spread(coarse, default, anchors, shipped),
    }


def sweep_and_fit(
    folder,
    n_space: int = 160,
    n_holdout: int = 40,
    n_adaptive: int = 55,
    *,
    level: str = "coarse",
    scheduler: str | None = None,
    n_workers: int | None = None,
    engine: str = "dask",
    progress=None,
) -> dict:
    """The whole FE sweep and the surrogate's fit (``metagen bench fe-sweep``): the
    space-filling and held-out draws, then adaptive points where the first fit is least
    sure of k_b, then the fit on all but the held-out rows and its measures. Where every
    design also has its default-mesh row (:func:`convergence`), the fit and its held-out
    measures are at the default mesh, and the bands add the default data's own error.
    CSVs (resumable) and ``surrogate.json`` in ``folder``. Returns the report."""
    import json
    import time
    from pathlib import Path

    from . import surrogate_fit as sf

    folder = Path(folder)
    t0 = time.perf_counter()

    def say(text):
        if progress is not None:
            progress(text)

    def counted(draw):
        return lambda done, total: say(f"fe sweep, {draw}: {done} of {total} designs")

    kw = dict(level=level, scheduler=scheduler, n_workers=n_workers, engine=engine)
    run(
        "space-filling",
        n_space,
        folder / "space-filling.csv",
        progress=counted("space-filling"),
        **kw,
    )
    run("holdout", n_holdout, folder / "holdout.csv", progress=counted("holdout"), **kw)
    anchor = anchor_of(level)
    first = rows_of(folder / "space-filling.csv")
    if n_adaptive:
        say("fe sweep: the first fit, to place the adaptive points")
        failed = [sf.design_of(r) for r in first if r.get("fe_error")]
        picks = sf.pick_adaptive(
            sf.fit(first, anchor),
            [Design(**kw_) for kw_ in space_filling(12 * n_adaptive, DRAW_SEEDS["adaptive"])],
            n_adaptive,
            failed=failed,
        )
        fields = [{f: getattr(d, f) for f in FIELDS} for d in picks]
        run(
            "adaptive",
            n_adaptive,
            folder / "adaptive.csv",
            designs=fields,
            progress=counted("adaptive"),
            **kw,
        )
    train = first + rows_of(folder / "adaptive.csv")
    held = rows_of(folder / "holdout.csv")
    # the fit's level: the default mesh where every fitted and held-out design has its row
    # there (convergence()), the sweep's own otherwise
    refined = {
        which: rows_of(folder / f"{draw}-default.csv")
        for which, draw in (
            ("space", "space-filling"),
            ("adaptive", "adaptive"),
            ("held", "holdout"),
        )
    }
    fitted_default = refined["space"] + refined["adaptive"]
    fit_level, fit_train, fit_held, fit_anchor = level, train, held, anchor
    if level == "coarse" and _covers(train + held, fitted_default + refined["held"]):
        fit_level, fit_train, fit_held = "default", fitted_default, refined["held"]
        fit_anchor = anchor_of(fit_level)
    say(f"fe sweep: the fit ({fit_level} mesh)")
    sur = sf.fit(fit_train, fit_anchor)
    # the mesh's own error, added to every band (params.constant_rows): the anchored ratios'
    # change from the coarse to the default mesh (the fitted designs', else the held-out
    # ones'); for a default-mesh fit the size taken for the default data's own error, for a
    # coarse fit the coarse data's error against the default mesh
    mesh_sd, draw = None, "fitted" if fitted_default else "held-out"
    pairs = (train, fitted_default) if fitted_default else (held, refined["held"])
    if pairs[1]:
        refit = fit_level == "default"
        anchors = (anchor, fit_anchor if refit else anchor_of("default"))
        if refit:
            sur.info["anchor_coarse"] = anchors[0]
        else:
            sur.info["anchor_default"] = anchors[1]
        mesh_sd = sur.info["mesh_sd"] = sf.mesh_term(*pairs, anchors)
        what = (
            "the default mesh's error taken as the size of its last change"
            if refit
            else "the coarse data's error against the default mesh"
        )
        sur.info["mesh_sd_from"] = (
            f"the {draw} designs' anchored ratios, the default mesh against the coarse: the "
            f"root mean square of their log change ({what})"
        )
    report = {
        "level": fit_level,
        "sweep_level": level,
        "designs": {
            "space_filling": len(first),
            "adaptive": len(rows_of(folder / "adaptive.csv")),
            "holdout": len(held),
            "failed": [
                {"key": r["key"], "error": r["fe_error"]} for r in train + held if r.get("fe_error")
            ],
        },
        "leave_one_out": sf.leave_one_out(sur),
        "held_out": sf.measure(sur, fit_held, fit_anchor, mesh_sd),
        # theta_c and r are not fitted: the cheap tier's contour construction against the FE
        # tier's, on the held-out and on the training designs
        "contact_geometry": {
            "held_out": sf.contact_measure(held),
            "fitted": sf.contact_measure(train),
        },
    }
    if mesh_sd is not None:
        report["mesh_sd"] = mesh_sd
        report["coarse_vs_default"] = sf.mesh_change(*pairs, anchors)
        report["coarse_vs_default_draw"] = draw
        report["mesh_spread"] = sf.mesh_spread(*pairs, anchors, mesh_sd)
        if refined["held"]:
            report["coarse_vs_default_held_out"] = sf.mesh_change(held, refined["held"], anchors)
    if fit_level != level:
        # the same fit against the held-out designs' coarse values: what a coarse
        # calibration would find
        report["held_out_coarse"] = sf.measure(sur, held, anchor)
    report["seconds"] = time.perf_counter() - t0
    (folder / "surrogate.json").write_text(json.dumps(sf.to_dict(sur, report)))
    return report
