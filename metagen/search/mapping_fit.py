"""Fit the cheap tier's mapping to the FE tier: the data behind :data:`MAPPING_LAWS`.

The rows are ``metagen bench fe-sweep``'s (docs/fe_sweep.csv): each design's FE constants at
the default mesh. The target of each law is the fe-anchored constant over the paper's, i.e.
FE(design) / FE(paper's design), so the paper's design keeps the paper's constants and FE
carries the change of shape (the same anchoring as ``--constants fe-anchored``). The laws are
linear in logs with no intercept (they pass through the paper's design), fitted by least
squares; their error is reported three ways: on the fit itself, leave-one-out, and on a
separate set of designs the fit never saw.

Pure numpy on top of the model's geometry: no FE is run here (the rows carry it).
"""

from __future__ import annotations

import math

import numpy as np

from ..design import Design
from ..model.params import MAPPING_LAWS, mapping_features

# The paper's design through the FE tier at the default mesh (``metagen calibrate --json``):
# the denominators of the anchored targets.
FE_PAPER = {"k": 1379.67, "kb": 5.4288e-4, "theta_c": 0.650471, "r_over_c": 3.67979 / 4.7}


def _design(row: dict) -> Design:
    return Design(**{k: float(row[k]) for k in ("a", "b", "c", "pitch_z")})


def targets(row: dict) -> dict[str, float]:
    """ln(FE(design) / FE(paper's design)) for each constant the row has a value of."""
    out = {}
    if row.get("fe_k_N_per_m"):
        out["k"] = math.log(float(row["fe_k_N_per_m"]) / FE_PAPER["k"])
        out["kb"] = math.log(float(row["fe_kb_N_m"]) / FE_PAPER["kb"])
    if row.get("fe_theta_c_rad"):
        out["theta_c"] = math.log(float(row["fe_theta_c_rad"]) / FE_PAPER["theta_c"])
        r_over_c = float(row["fe_arm_radius_mm"]) / float(row["c"])
        out["r"] = math.log(r_over_c / FE_PAPER["r_over_c"])
    return out


def table(rows: list[dict]) -> list[tuple[dict, dict]]:
    """(features, targets) of each row with FE constants."""
    return [(mapping_features(_design(r)), targets(r)) for r in rows if r.get("fe_k_N_per_m")]


def _system(data, name: str, law: tuple[str, ...]):
    pts = [(f, t[name]) for f, t in data if name in t]
    A = np.array([[f[x] for x in law] for f, _ in pts])
    y = np.array([t for _, t in pts])
    return A, y


def _errors(residual_logs: np.ndarray) -> dict:
    """A law's errors as factors: max(mapped / FE, FE / mapped) - 1 (so 1.0 is a factor of
    2 either way), median and worst, and the number of designs."""
    e = np.expm1(np.abs(np.asarray(residual_logs)))
    return {"median": float(np.median(e)), "max": float(np.max(e)), "designs": int(e.size)}


def fit(rows: list[dict], holdout: list[dict] | None = None, laws=None) -> dict:
    """Least-squares exponents of each law over ``rows``, with the errors of the fit,
    leave-one-out over ``rows`` and on ``holdout`` (never fitted). ``laws`` maps a constant
    to the features it uses (default: those of :data:`MAPPING_LAWS`)."""
    laws = laws or {name: tuple(law) for name, law in MAPPING_LAWS.items()}
    data, held = table(rows), table(holdout or [])
    out = {}
    for name, law in laws.items():
        A, y = _system(data, name, law)
        beta = np.linalg.lstsq(A, y, rcond=None)[0]
        loo = [
            A[i] @ np.linalg.lstsq(np.delete(A, i, 0), np.delete(y, i), rcond=None)[0] - y[i]
            for i in range(len(y))
        ]
        res = {
            "exponents": dict(zip(law, (float(b) for b in beta), strict=True)),
            "fit_error": _errors(A @ beta - y),
            "leave_one_out_error": _errors(loo),
            # the law before the fit: k and k_b linear in compliance and bending, theta_c in q
            "unfitted_error": _errors(_unfitted_residuals(data, name)),
        }
        if held:
            Ah, yh = _system(held, name, law)
            if len(yh):
                res["held_out_error"] = _errors(Ah @ beta - yh)
                res["held_out_shipped_error"] = _errors(Ah @ _shipped(name, law) - yh)
                res["held_out_unfitted_error"] = _errors(_unfitted_residuals(held, name))
        out[name] = res
    return out


def _shipped(name: str, law: tuple[str, ...]) -> np.ndarray:
    return np.array([MAPPING_LAWS[name].get(x, 0.0) for x in law])


# the rules of thumb the fitted laws replaced: exponent 1 on the one controlling quantity
# (k the axial compliance, k_b the hinges' w^3 measure, theta_c the throat), r = c
RULES_OF_THUMB = {"k": {"compliance": 1.0}, "kb": {"bending": 1.0}, "theta_c": {"closing": 1.0}}


def _unfitted_residuals(data, name: str) -> np.ndarray:
    rule = RULES_OF_THUMB.get(name, {})
    pts = [(f, t[name]) for f, t in data if name in t]
    return np.array([sum(b * f[x] for x, b in rule.items()) - y for f, y in pts])
