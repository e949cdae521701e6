"""Fit the surrogate (:mod:`metagen.model.surrogate`) to the FE sweep, and measure it.

The rows are ``metagen bench fe-sweep``'s (docs/fe_domain/*.csv): one FE calibration a
design over the whole search domain, at the coarse mesh and again at the default one (the
fit takes the default rows where every design has one). The targets are log-ratios to the
paper's design's calibration at the same mesh (the fe-anchored constants); the paper's
design is itself a training point, at zero. For each fitted constant (k and k_b; theta_c and
r are the contour's own geometry, which :func:`contact_measure` checks against the FE tier's):

1. the mean: least squares of y on [1, x] (a power law in the geometric measures);
2. the hyperparameters (a Matern 5/2 length per input, the signal and the noise): the
   maximum of the marginal likelihood, from a few starts (L-BFGS-B, in logs, bounded);
3. the measures: leave-one-out (closed form) on the training rows, and on the held-out
   draw, which no fit sees: errors as factors (max(pred / FE, FE / pred) - 1, the fitted
   mapping's measure) and the share of FE values inside the stated 90 % band.

:func:`pick_adaptive` chooses the next FE points where the fitted processes are least sure.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..design import Design
from ..model.params import PAPER_R_MM
from ..model.surrogate import (
    CONSTANTS,
    INPUTS,
    MEAN_INPUTS,
    Z90,
    Process,
    Surrogate,
    inputs,
    matern52,
)
from ..part.features import Features

FIELDS = ("a", "b", "c", "pitch_z", "pores", "layers")


def _num(row: dict, key: str) -> float | None:
    v = row.get(key)
    return None if v in (None, "") else float(v)


def design_of(row: dict) -> Design:
    return Design(
        **{k: (int(float(row[k])) if k in ("pores", "layers") else float(row[k])) for k in FIELDS}
    )


def paper_features() -> dict:
    f = Features.of(Design())
    return dict(f.__dict__)


def feature_table(designs: Sequence[Design]) -> dict:
    """The features of each design as arrays (the per-design record, stacked)."""
    recs = [Features.of(d).__dict__ for d in designs]
    return {k: np.array([r[k] for r in recs], dtype=float) for k in recs[0]}


def targets(row: dict, anchor: dict) -> dict:
    """ln(FE(design) / FE(paper's design)) of each fitted constant the row has."""
    out = {}
    k, kb = _num(row, "fe_k_N_per_m"), _num(row, "fe_kb_N_m")
    if k and kb:
        out["k"] = math.log(k / anchor["k"])
        out["kb"] = math.log(kb / anchor["kb"])
    return out


def dataset(rows: Sequence[dict], anchor: dict, with_anchor: bool = True):
    """(X, {constant: (indices into X, y)}) of the rows with FE values (the paper's design
    first, at zero, when ``with_anchor``)."""
    good = [r for r in rows if _num(r, "fe_k_N_per_m")]
    designs = ([Design()] if with_anchor else []) + [design_of(r) for r in good]
    X = inputs(feature_table(designs), paper_features())
    ys = {c: ([], []) for c in CONSTANTS}
    if with_anchor:
        for c in CONSTANTS:
            ys[c][0].append(0)
            ys[c][1].append(0.0)
    off = 1 if with_anchor else 0
    for i, r in enumerate(good):
        for c, v in targets(r, anchor).items():
            ys[c][0].append(i + off)
            ys[c][1].append(v)
    return X, {c: (np.array(ix, dtype=int), np.array(y)) for c, (ix, y) in ys.items()}


def _nll(theta: np.ndarray, X: np.ndarray, r: np.ndarray) -> float:
    D = X.shape[1]
    ls, s, noise = np.exp(theta[:D]), math.exp(theta[D]), math.exp(theta[D + 1])
    K = matern52(X, X, ls, s) + (noise * noise + 1e-10) * np.eye(len(r))
    try:
        L = np.linalg.cholesky(K)
    except np.linalg.LinAlgError:
        return 1e10
    a = np.linalg.solve(L, r)
    return float(0.5 * a @ a + np.log(np.diag(L)).sum() + 0.5 * len(r) * math.log(2 * math.pi))


# Starts of the likelihood's search: with 4, theta_c's fit on the sweep with the flower
# designs meshed stopped in a local optimum (negative log-likelihood 103.3, noise 0.62: the
# contact tilt taken for noise); 16 found 97.04 (noise 1e-4), as 32 did.
STARTS = 16


def fit_process(name: str, X: np.ndarray, y: np.ndarray, starts: int = STARTS, seed: int = 0):
    """One constant's process (see the module docstring)."""
    from scipy.optimize import minimize

    cols = [INPUTS.index(m) for m in MEAN_INPUTS.get(name, INPUTS)]
    A = np.column_stack([np.ones(len(y)), X[:, cols]])
    coef = np.linalg.lstsq(A, y, rcond=None)[0]
    beta = np.zeros(X.shape[1] + 1)
    beta[0] = coef[0]
    beta[[c + 1 for c in cols]] = coef[1:]
    r = y - (beta[0] + X @ beta[1:])
    D = X.shape[1]
    spread = np.maximum(X.std(axis=0), 1e-3)
    sd = max(float(r.std()), 1e-3)
    bounds = (
        [(math.log(0.05 * s), math.log(50.0 * s)) for s in spread]
        + [(math.log(1e-3 * sd), math.log(10.0 * sd))]
        + [(math.log(1e-4), math.log(max(2.0 * sd, 2e-4)))]
    )
    rng = np.random.default_rng(seed)
    best = None
    for i in range(starts):
        if i == 0:
            t0 = np.concatenate([np.log(spread), [math.log(sd), math.log(0.1 * sd + 1e-4)]])
        else:
            t0 = np.array([rng.uniform(lo, hi) for lo, hi in bounds])
        t0 = np.clip(t0, [b[0] for b in bounds], [b[1] for b in bounds])
        res = minimize(_nll, t0, args=(X, r), method="L-BFGS-B", bounds=bounds)
        if best is None or res.fun < best.fun:
            best = res
    th = best.x
    return Process(
        name=name,
        X=X,
        y=y,
        beta=beta,
        lengthscale=np.exp(th[:D]),
        signal=float(math.exp(th[D])),
        noise=float(math.exp(th[D + 1])),
    )


def fit(rows: Sequence[dict], anchor: dict, **kw) -> Surrogate:
    """The processes (k and k_b) fitted on ``rows`` (the held-out rows never go here)."""
    X, ys = dataset(rows, anchor)
    procs = {c: fit_process(c, X[ix], y, **kw) for c, (ix, y) in ys.items() if len(y) > 3}
    info = {
        "inputs": list(INPUTS),
        "anchor": anchor,
        "designs": {c: int(len(ys[c][1])) for c in ys},
        "paper_r_mm": PAPER_R_MM,
    }
    return Surrogate(procs, info)


def _factor_errors(resid_logs: np.ndarray) -> dict:
    e = np.expm1(np.abs(np.asarray(resid_logs, dtype=float)))
    if not e.size:
        return {"median": None, "max": None, "designs": 0}
    return {"median": float(np.median(e)), "max": float(np.max(e)), "designs": int(e.size)}


def measure(sur: Surrogate, rows: Sequence[dict], anchor: dict, extra: dict | None = None) -> dict:
    """Each constant's errors and 90 % band coverage on ``rows`` (never fitted on). With
    ``extra`` (a log sd a constant, e.g. the mesh term) also the coverage with it added to
    the process's sd in quadrature (``coverage_90_with_mesh``)."""
    X, ys = dataset(rows, anchor, with_anchor=False)
    out = {}
    for c, p in sur.processes.items():
        ix, y = ys[c]
        if not len(y):
            continue
        mean, sd = p.predict(X[ix])
        inside = np.abs(mean - y) <= Z90 * sd
        out[c] = {
            **_factor_errors(mean - y),
            "coverage_90": float(inside.mean()),
            "band_median_factor": float(np.median(np.expm1(Z90 * sd))),
        }
        if extra is not None:
            wide = np.hypot(sd, extra.get(c, 0.0))
            out[c]["coverage_90_with_mesh"] = float(np.mean(np.abs(mean - y) <= Z90 * wide))
    return out


def contact_measure(rows: Sequence[dict]) -> dict:
    """The cheap tier's contact geometry (:func:`metagen.part.features.contact_rows`, not a
    fit) against the FE tier's on ``rows`` with an FE contact angle: errors as factors,
    and the share inside its stated 90 % band (:func:`metagen.model.params.contact_sd`);
    also whether the two agree on which designs have no contact."""
    from ..model.params import CONTACT_SD_ARM, contact_sd
    from ..part.features import contact_rows

    rows = [r for r in rows if not r.get("fe_error")]
    g = {k: np.array([float(r[k]) for r in rows]) for k in ("a", "b", "c", "pores")}
    geo = contact_rows(g["a"], g["b"], g["c"], g["pores"], Design().r_outer)
    fe_th = np.array([_num(r, "fe_theta_c_rad") or np.nan for r in rows])
    fe_arm = np.array([_num(r, "fe_arm_radius_mm") or np.nan for r in rows])
    has = np.isfinite(fe_th)
    out = {}
    for name, got, fe, sd in (
        ("theta_c", geo["theta_c"], fe_th, contact_sd(geo["theta_c"])),
        ("r", geo["arm_mm"], fe_arm, np.full(len(rows), CONTACT_SD_ARM)),
    ):
        e = np.log(got[has] / fe[has])
        out[name] = {
            **_factor_errors(e),
            "coverage_90": float(np.mean(np.abs(e) <= Z90 * sd[has])) if has.any() else None,
            "band_median_factor": float(np.median(np.expm1(Z90 * sd[has]))) if has.any() else None,
        }
    out["theta_c"]["same_none"] = bool(np.array_equal(has, np.isfinite(geo["theta_c"])))
    return out


def leave_one_out(sur: Surrogate) -> dict:
    out = {}
    for c, p in sur.processes.items():
        e, sd = p.loo()
        out[c] = {**_factor_errors(e), "coverage_90": float((np.abs(e) <= Z90 * sd).mean())}
    return out


def pick_adaptive(
    sur: Surrogate,
    pool: Sequence[Design],
    n: int,
    constant: str = "kb",
    failed: Sequence[Design] = (),
):
    """``n`` designs of ``pool`` chosen one at a time where ``constant``'s process is least
    sure, each conditioned on those chosen before (a GP's variance does not depend on the
    values, so the batch is chosen exactly, before any is calibrated). Designs the FE tier
    ``failed`` on count as known: their neighbourhood has been tried, and the picks go
    where FE can answer."""
    p = sur.processes[constant]
    Xp = inputs(feature_table(pool), paper_features())
    Xt = p.X.copy()
    if failed:
        Xt = np.vstack([Xt, inputs(feature_table(list(failed)), paper_features())])
    chosen: list[int] = []
    for _ in range(min(n, len(pool))):
        K = matern52(Xt, Xt, p.lengthscale, p.signal) + (p.noise**2 + 1e-10) * np.eye(len(Xt))
        L = np.linalg.cholesky(K)
        v = np.linalg.solve(L, matern52(Xt, Xp, p.lengthscale, p.signal))
        var = p.signal**2 - (v * v).sum(0)
        var[chosen] = -np.inf
        i = int(np.argmax(var))
        chosen.append(i)
        Xt = np.vstack([Xt, Xp[i : i + 1]])
    return [pool[i] for i in chosen]


def to_dict(sur: Surrogate, report: dict | None = None) -> dict:
    """The package-data form (:func:`metagen.model.surrogate.from_dict` reads it)."""
    return {
        "processes": {n: p.to_dict() for n, p in sur.processes.items()},
        "info": {**sur.info, **({"report": report} if report else {})},
    }


def _anchored_logs(coarse, default, anchors) -> dict:
    """{constant: [(coarse row, ln(anchored ratio at the default mesh / at the coarse))]} over
    the designs with both (paired by key)."""
    by_key = {r["key"]: r for r in coarse}
    out = {}
    for col, name in (("fe_k_N_per_m", "k"), ("fe_kb_N_m", "kb")):
        scale = anchors[0][name] / anchors[1][name]  # coarse paper / default paper
        out[name] = [
            (by_key[r["key"]], math.log(float(r[col]) / float(by_key[r["key"]][col]) * scale))
            for r in default
            if r.get(col) and by_key.get(r["key"], {}).get(col)
        ]
    return out


def mesh_term(coarse: Sequence[dict], default: Sequence[dict], anchors: tuple[dict, dict]) -> dict:
    """The mesh's own error as a log sd, for each fitted constant: the root mean square of
    ln(anchored ratio at the default mesh / at the coarse mesh) over the designs with both:
    the coarse data's error against the default mesh, and the estimate taken for the
    default data's own (its error taken as the size of its last change; a print is the
    converged part).
    One number a constant, not a per-design one (the fitted designs' pairs show no trend
    with the hinge: :func:`mesh_spread`)."""
    return {
        name: float(np.sqrt(np.mean(np.square([x for _r, x in pairs]))))
        for name, pairs in _anchored_logs(coarse, default, anchors).items()
        if pairs
    }


HINGE_BINS_MM = (0.0, 0.5, 0.8, 1.1, 1.6, math.inf)


def mesh_spread(coarse, default, anchors, sd: dict) -> dict:
    """How the anchored log change spreads, for each constant: its mean and sd, the share
    inside the bands' 90 % mesh term (1.645 ``sd[name]``), and its median size within bins
    of the thinnest hinge (``HINGE_BINS_MM``), to see whether it varies with it."""
    out = {}
    for name, pairs in _anchored_logs(coarse, default, anchors).items():
        if not pairs:
            continue
        x = np.array([v for _r, v in pairs])
        hinge = np.array([float(r["hinge_mm"]) for r, _v in pairs])
        bins = []
        for lo, hi in zip(HINGE_BINS_MM[:-1], HINGE_BINS_MM[1:], strict=True):
            sel = (hinge >= lo) & (hinge < hi)
            if sel.any():
                bins.append(
                    {"hinge_mm": [lo, hi if math.isfinite(hi) else None], "designs": int(sel.sum()),
                     "median_abs": float(np.median(np.abs(x[sel])))}
                )  # fmt: skip
        out[name] = {
            "mean": float(x.mean()),
            "sd": float(x.std()),
            "lower_at_default": float(np.mean(x < 0)),
            "within_band_90": float(np.mean(np.abs(x) <= 1.645 * sd[name]))
            if sd.get(name)
            else None,
            "by_hinge": bins,
        }
    return out


def mesh_change(
    coarse: Sequence[dict],
    default: Sequence[dict],
    anchors: tuple[dict, dict] | None = None,
) -> dict:
    """How far the default mesh moves each FE quantity of the coarse rows (same keys), as
    |default / coarse - 1|: median and worst, the coarse data's convergence. With
    ``anchors`` (the paper's design at the coarse and the default mesh) also the change of
    the anchored ratios, FE(design) / FE(paper's design), which is what the surrogate and
    the fe-anchored constants carry (``k_anchored``, ``kb_anchored``)."""
    by_key = {r["key"]: r for r in coarse}
    out = {}
    cols = (("fe_k_N_per_m", "k"), ("fe_kb_N_m", "kb"), ("fe_delta_b", "delta_b"))
    for col, name in cols:
        pairs = [
            (float(r[col]), float(by_key[r["key"]][col]))
            for r in default
            if r.get(col) and by_key.get(r["key"], {}).get(col)
        ]
        if not pairs:
            continue
        ch = [abs(d / c - 1.0) for d, c in pairs]
        out[name] = {"median": float(np.median(ch)), "max": float(np.max(ch)), "designs": len(ch)}
        if anchors is not None and name in ("k", "kb"):
            scale = anchors[0][name] / anchors[1][name]  # coarse paper / default paper
            ch = [abs(d / c * scale - 1.0) for d, c in pairs]
            out[f"{name}_anchored"] = {
                "median": float(np.median(ch)),
                "max": float(np.max(ch)),
                "designs": len(ch),
            }
    return out
