"""Predictions for a design: onsets, twist law, moduli over pre-compression, regimes.

The JSON keys of :meth:`Prediction.to_dict` are a stable interface (other tools read them):
``delta_b``, ``delta_c``, ``delta_b_formula``, ``delta_c_formula``, ``twist_coefficient``,
``twist_coefficient_formula``, ``moduli`` (list of ``delta``, ``G_n_over_Y``, ``G_s_over_Y``)
and ``regimes`` (list of ``from``, ``to``, ``G_n_sign``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import chain
from .experiments import PHI_FIT_MAX, compression, exact_limits, fixed_gap_torsion, twist_fit
from .params import ModelParams

ZERO_THRESHOLD = 0.005  # |G_n| / Y below this counts as "0" (~1% of the paper design's peak)
DEFAULT_DELTAS = np.round(np.linspace(0.0, 0.25, 51), 10)
MODEL_NAME = "Ghorbani et al. spring network (Eq. 1): one column of l beams, n columns"
ASSUMPTIONS = (
    "horizontal beams stay horizontal; the n columns deform alike (periodic around the ring)",
    "beams bend only at their nodes (k_b) and stretch axially (k); arms contact at "
    "theta_c = pi/2 - 2 alpha with stiffness k r^2",
    "phi = (h0 / R) gamma with R the mean radius; forces are n times the column's",
    "fixed gap: clamped at the pre-compression (global minimum at gamma = 0), then phi "
    "followed from 0 to 0.2 rad by continuation (where the continued state loses stability, "
    "it is released by energy descent to the next stable one)",
    "G_n, G_s: least-squares fits through the origin, F_n = c phi^2 and F_s = c phi, "
    "rescaled by h^2 / J and R h / J with h = h0 (1 - delta)",
)


@dataclass(frozen=True)
class Prediction:
    params: ModelParams
    method: str
    delta_b: float
    delta_c: float
    delta_b_formula: float
    delta_c_formula: float
    twist_coefficient: float
    twist_coefficient_formula: float
    deltas: np.ndarray
    G_n_over_Y: np.ndarray
    G_s_over_Y: np.ndarray
    G_n_limit: np.ndarray
    G_s_limit: np.ndarray
    converged: np.ndarray
    residual: np.ndarray
    stability_losses: int
    largest_jump_rad: float
    stiffness: dict

    @property
    def regimes(self) -> list[dict]:
        signs = np.where(
            np.abs(self.G_n_over_Y) < ZERO_THRESHOLD, "0", np.where(self.G_n_over_Y < 0, "-", "+")
        )
        out = []
        for d, s in zip(self.deltas, signs, strict=True):
            if out and out[-1]["G_n_sign"] == s:
                out[-1]["to"] = float(d)
            else:
                out.append({"from": float(d), "to": float(d), "G_n_sign": str(s)})
        return out

    @property
    def peak(self) -> dict:
        i = int(np.argmax(self.G_n_over_Y))
        return {"delta": float(self.deltas[i]), "G_n_over_Y": float(self.G_n_over_Y[i])}

    @property
    def all_converged(self) -> bool:
        return bool(self.converged.all())

    def to_dict(self) -> dict:
        p = self.params
        src = dict(p.source)
        far = src.pop("extrapolation", [])
        return {
            "model": {
                "name": MODEL_NAME,
                "method": self.method,
                "assumptions": list(ASSUMPTIONS),
                "constants": {
                    "n": p.n,
                    "l": p.l,
                    "a0_mm": p.a0 * 1e3,
                    "k_N_per_m": p.k,
                    "kb_N_m": p.kb,
                    "alpha_rad": p.alpha,
                    "arm_radius_mm": p.r * 1e3,
                    "youngs_MPa": p.youngs * 1e-6,
                    "theta_c_rad": p.theta_c,
                    "mean_radius_mm": p.mean_radius * 1e3,
                    "J_mm4": p.J * 1e12,
                },
                "source": src,
                "extrapolation": bool(far),
                "extrapolation_reasons": far,
            },
            "delta_b": self.delta_b,
            "delta_c": self.delta_c,
            "delta_b_formula": self.delta_b_formula,
            "delta_c_formula": self.delta_c_formula,
            "twist_coefficient": self.twist_coefficient,
            "twist_coefficient_formula": self.twist_coefficient_formula,
            "moduli": [
                {
                    "delta": float(d),
                    "G_n_over_Y": float(gn),
                    "G_s_over_Y": float(gs),
                    "G_n_over_Y_limit": None if math.isnan(ln) else float(ln),
                    "G_s_over_Y_limit": None if math.isnan(ls) else float(ls),
                    "converged": bool(c),
                    "residual": float(r),
                }
                for d, gn, gs, ln, ls, c, r in zip(
                    self.deltas,
                    self.G_n_over_Y,
                    self.G_s_over_Y,
                    self.G_n_limit,
                    self.G_s_limit,
                    self.converged,
                    self.residual,
                    strict=True,
                )
            ],
            "regimes": self.regimes,
            "G_n_peak": self.peak,
            "zero_threshold": ZERO_THRESHOLD,
            "fit": {
                "protocol": ASSUMPTIONS[3],
                "phi_max_rad": PHI_FIT_MAX,
                "limits": "G_*_over_Y_limit: exact phi -> 0 values (closed form, before "
                "buckling only)",
            },
            "solver": {
                "method": self.method,
                "converged": self.all_converged,
                "max_residual_N_m": float(np.max(self.residual)),
                "stability_losses": self.stability_losses,
                "largest_tilt_jump_at_a_loss_rad": self.largest_jump_rad,
            },
            "stiffness_over_Y": self.stiffness,
        }


def _stiffness(p: ModelParams, db: float, dc: float) -> dict:
    """Effective stiffness Y_eff / Y of the three regimes (slopes of sigma / Y)."""
    grid = np.concatenate(
        [
            np.linspace(0.0, 0.95 * db, 5),
            np.linspace(db, dc, 30)[1:-1],
            np.linspace(dc, dc + 0.05, 6)[1:],
        ]
    )
    comp = compression(p, grid, clamped=True)
    s = comp.sigma_over_Y

    def slope(sel):
        x, y = grid[sel], s[sel]
        return float(np.polyfit(x, y, 1)[0]) if sel.sum() >= 2 else math.nan

    return {
        "pre_buckling": slope(grid < db),
        "buckling": slope((grid > db) & (grid < dc)),
        "self_contact": slope(grid > dc),
        "converged": bool(comp.converged.all()),
    }


def predict(p: ModelParams, deltas=None, *, method: str = "chain", progress=None) -> Prediction:
    """Everything ``metagen predict`` reports, for the model constants ``p``."""
    d = DEFAULT_DELTAS if deltas is None else np.asarray(deltas, dtype=float)
    if d.ndim != 1 or not len(d) or not np.isfinite(d).all() or (d < 0).any() or (d >= 1).any():
        from ..errors import ParameterError

        raise ParameterError("delta", list(np.atleast_1d(d)), "finite strains in [0, 1)")
    db, dc = chain.delta_b(p), chain.delta_c(p)
    tf_grid = np.linspace(db, dc, 40)[1:-1] if math.isfinite(db) and dc > db else np.array([])
    comp = compression(p, tf_grid, clamped=False) if len(tf_grid) else None
    A = twist_fit(p, comp, dc) if comp is not None else math.nan
    tor = fixed_gap_torsion(p, d, method=method, progress=progress)
    gn_lim, gs_lim = exact_limits(p, d)
    path = tor.path
    return Prediction(
        params=p,
        method=method,
        delta_b=db,
        delta_c=dc,
        delta_b_formula=chain.delta_b_formula(p),
        delta_c_formula=chain.delta_c_formula(p),
        twist_coefficient=A,
        twist_coefficient_formula=chain.twist_coefficient_formula(p),
        deltas=d,
        G_n_over_Y=tor.G_n_over_Y,
        G_s_over_Y=tor.G_s_over_Y,
        G_n_limit=gn_lim,
        G_s_limit=gs_lim,
        converged=path.converged.all(axis=0) & path.stable.all(axis=0),
        residual=path.residual.max(axis=0),
        stability_losses=int(path.snapped.sum()),
        largest_jump_rad=path.largest_snap(),
        stiffness=_stiffness(p, db, dc),
    )


# ----------------------------------------------------------------- the analytic tier
def _branch_delta(k, kb, kc, a0, theta_c, theta):
    """The buckled branch's compression at tilt theta, for arrays of constants (closed form,
    see :func:`metagen.model.chain.branch`)."""
    th = np.asarray(theta, dtype=float)
    d1 = np.where(th >= theta_c, 2.0 * (th - theta_c), 0.0)
    Q = (2.0 * kb * th + kc * d1) / np.sin(th)
    c = np.cos(th)
    disc = a0 * a0 - 4.0 * c * Q / k
    P = np.where(disc >= 0, (a0 - np.sqrt(np.maximum(disc, 0.0))) * k / (2.0 * c), np.nan)
    return 1.0 - (1.0 - P * c / (k * a0)) * c


def screen(params: list[ModelParams], phi_max: float = PHI_FIT_MAX) -> list[dict]:
    """delta_b, delta_c and the G_n sign windows of many designs at once, from closed forms.

    The cheapest tier that answers "where is G_n negative, zero, positive": under a fixed-gap
    torsion up to phi_max the beams tilting with the shear gain about gamma_max = phi_max R / h0
    of tilt and those tilting against it lose as much, so G_n turns positive once the former
    reach contact, delta(theta_c - gamma_max) on the buckled branch, and falls back to ~0 once
    the latter stay in contact too, delta(theta_c + gamma_max). Before delta_b G_n is
    negative (exact limit). Checked against the full sweep in the tests and the benchmark.
    """
    if not params:
        return []
    arr = lambda f: np.array([f(p) for p in params], dtype=float)  # noqa: E731
    k, kb, kc, a0 = (
        arr(lambda p: p.k),
        arr(lambda p: p.kb),
        arr(lambda p: p.kc),
        arr(lambda p: p.a0),
    )
    tc, h0, R = arr(lambda p: p.theta_c), arr(lambda p: p.h0), arr(lambda p: p.mean_radius)
    q = 2.0 * kb / (k * a0 * a0)
    with np.errstate(invalid="ignore"):
        db = np.where(q < 0.25, 0.5 * (1.0 - np.sqrt(np.maximum(1.0 - 4.0 * q, 0.0))), np.nan)
        dc = _branch_delta(k, kb, kc, a0, tc, tc)
        g = phi_max * R / h0
        d_plus = _branch_delta(k, kb, kc, a0, tc, np.maximum(tc - g, 1e-9))
        d_end = _branch_delta(k, kb, kc, a0, tc, np.minimum(tc + g, 0.5 * math.pi - 1e-9))
    out = []
    for i in range(len(params)):
        lo = max(float(d_plus[i]), float(db[i]))
        out.append(
            {
                "delta_b": float(db[i]),
                "delta_c": float(dc[i]),
                "regimes": [
                    {"from": 0.0, "to": float(db[i]), "G_n_sign": "-"},
                    {"from": float(db[i]), "to": lo, "G_n_sign": "0"},
                    {"from": lo, "to": float(d_end[i]), "G_n_sign": "+"},
                    {"from": float(d_end[i]), "to": None, "G_n_sign": "0"},
                ],
                "tier": f"analytic (closed-form branch, phi_max = {phi_max:g} rad)",
            }
        )
    return out


def screen_designs(designs, phi_max: float = PHI_FIT_MAX) -> list[dict]:
    """:func:`screen` for designs: the mapping to the model's constants, then the closed
    forms (about 2 ms a design, nearly all of it the mapping)."""
    from .params import params_from_design

    return screen([params_from_design(d) for d in designs], phi_max)
