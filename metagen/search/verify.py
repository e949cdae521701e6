"""FE in the loop: the search's best candidates calibrated by the FE tier and re-predicted
fe-anchored before an answer is given.

The cheap tier (the surrogate's constants through the spring model) proposes; the FE tier
decides. Each candidate is calibrated at the default mesh, the level the surrogate is
fitted on, through the user's cache (a
design calibrated before costs a file read), several at once on the Dask runner when more
than one needs computing; the constants are the paper's times FE(design) / FE(paper's
design) at that mesh, and the spring model re-predicts every target with them. A design
meets a target only if that prediction does.
"""

from __future__ import annotations

import time

from ..design import Design
from ..errors import MetagenError

# the mesh FE-in-the-loop calibrates at: the surrogate's data's own (tests check they agree),
# so the search's proposals and the check that decides are the same tier's numbers
LEVEL = "default"


def _calibrate(payload: dict) -> dict:
    """One calibration through the cache (a worker's task): what went wrong, if anything."""
    from ..calibration import fe_calibration

    d = Design(**payload["design"])
    try:
        fe_calibration(d, payload["level"])
    except MetagenError as exc:
        return {"error": str(exc)}
    return {"error": None}


def calibrate_all(designs: list[Design], level: str | None = None, scheduler: str | None = None):
    """Calibrate every design not yet in the cache at ``level`` (:data:`LEVEL` when None;
    in parallel where more than one needs it, or where a scheduler is given). Returns
    {index: the error text} of the failures; ``calibrate_all.computed`` holds the indices
    calibrated now (not read from the cache)."""
    from ..calibration import fe_calibration
    from ..fe.forked import cores

    level = LEVEL if level is None else level
    todo = [i for i, d in enumerate(designs) if fe_calibration(d, level, cached_only=True) is None]
    calibrate_all.computed = set(todo)
    # a design asked for twice (a candidate that is the paper's design, the anchor) is
    # calibrated once: two workers on one design would write one cache entry twice
    first: dict[Design, int] = {}
    unique = [i for i in todo if first.setdefault(designs[i], i) == i]
    payloads = [{"design": designs[i].to_dict(), "level": level} for i in unique]
    if not unique:
        return {}
    if (len(unique) == 1 or cores() < 2) and scheduler is None:
        results = [_calibrate(p) for p in payloads]
    else:
        from ..io.sweep import cluster

        with cluster(scheduler, n_tasks=len(unique)) as client:
            results = client.gather(client.map(_calibrate, payloads, pure=False))
    error = {i: r["error"] for i, r in zip(unique, results, strict=True)}
    return {i: error[first[designs[i]]] for i in todo if error[first[designs[i]]]}


def verify(entries: list[dict], targets, level: str | None = None, scheduler: str | None = None):
    """Each entry's ``verified`` record (in place): the fe-anchored prediction and margins at
    ``level`` (:data:`LEVEL` when None), whether it meets every target, and the
    calibration's summary; or why FE could not verify it. Returns the seconds spent."""
    from ..calibration import params_for
    from .inverse import forward

    level = LEVEL if level is None else level
    t0 = time.perf_counter()
    designs = [Design(**e["design"]) for e in entries]
    failed = calibrate_all(designs + [Design()], level, scheduler)
    computed = getattr(calibrate_all, "computed", set())
    for i, (e, d) in enumerate(zip(entries, designs, strict=True)):
        if i in failed or len(designs) in failed:
            why = failed.get(i) or f"the paper's design (the anchor): {failed[len(designs)]}"
            e["verified"] = False
            e["fe"] = {"tier": "fe-anchored", "level": level, "error": why, "meets_targets": False}
            continue
        try:
            p, info = params_for(d, "fe-anchored", level=level)
            pr, margins = forward(d, targets, params=p)
        except MetagenError as exc:
            e["verified"] = False
            e["fe"] = {
                "tier": "fe-anchored",
                "level": level,
                "error": str(exc),
                "meets_targets": False,
            }
            continue
        e["verified"] = True
        e["fe"] = {
            "tier": "fe-anchored",
            "level": level,
            "prediction": pr,
            "margins": margins,
            "meets_targets": all(m["met"] for m in margins.values()),
            "score": min(m["margin"] for m in margins.values()),
            "calibration": {**(info.get("calibration") or {}), "cached": i not in computed},
            "convergence": convergence(),
            "constants": {"k": p.k, "kb": p.kb, "alpha": p.alpha, "r": p.r},
            "source": {k: p.source.get(k) for k in ("k", "kb", "alpha", "r")},
        }
    return time.perf_counter() - t0


def convergence() -> dict:
    """How far the verification's mesh is from converged: the sweep's measure, the default
    mesh against the coarse on its fitted designs (``metagen bench fe-sweep --convergence``;
    median and worst relative change), the default mesh's own error taken as the size of
    that last change."""
    from ..model.surrogate import load

    report = load().info.get("report", {})
    measured = report.get("coarse_vs_default")
    if not measured:
        return {"why": "not measured: the shipped sweep has no default-mesh rows"}
    draw = report.get("coarse_vs_default_draw", "held-out")
    return {
        **measured,
        "draw": draw,
        "why": "the default mesh's error taken as the size of its last change: the default mesh "
        f"against the coarse on the sweep's {draw} designs (metagen bench fe-sweep)",
    }


def fe_points(designs: list[Design], level: str | None = None) -> list[tuple]:
    """(surrogate inputs, {constant: log-ratio to the paper's design}) of each design's
    cached calibration at ``level`` (:data:`LEVEL` when None): the data
    :func:`metagen.model.surrogate.conditioned` takes. Designs without a cached calibration
    are left out."""
    import math

    from ..calibration import fe_calibration
    from ..model.params import surrogate_inputs

    level = LEVEL if level is None else level
    ref = fe_calibration(Design(), level, cached_only=True)
    if ref is None:
        return []
    r0 = ref[0].result
    out = []
    for d in designs:
        found = fe_calibration(d, level, cached_only=True)
        if found is None:
            continue
        res = found[0].result
        # the stiffnesses only: theta_c and r are the contour's geometry, not fitted
        y = {"k": math.log(res.k_N_per_m / r0.k_N_per_m), "kb": math.log(res.kb_N_m / r0.kb_N_m)}
        out.append((surrogate_inputs(d), y))
    return out
