"""Predictions for a design: onsets, twist law, moduli over pre-compression, regimes.

The JSON keys of :meth:`Prediction.to_dict` are a stable interface (other tools read them):
``delta_b``, ``delta_c``, ``delta_b_formula``, ``delta_c_formula``, ``twist_coefficient``,
``twist_coefficient_formula``, ``moduli`` (list of ``delta``, ``G_n_over_Y``, ``G_s_over_Y``)
and ``regimes`` (list of ``from``, ``to``, ``G_n_sign``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ParameterError
from . import chain
from .budget import time_budget
from .experiments import PHI_FIT_MAX, compression, exact_limits, fixed_gap_torsion, twist_fit
from .params import MODEL_LIMITS, ModelParams
from .solve import check_method, solve
from .state import Loading

ZERO_THRESHOLD = 0.005  # |G_n| / Y below this counts as "0" (~1% of the paper design's peak)
SWEEP_TOP = 0.25  # the rheometer's pre-compressions and compression run to this (the paper's)
DEFAULT_DELTAS = np.round(np.linspace(0.0, SWEEP_TOP, 51), 10)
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
    reasons: dict = field(default_factory=dict)  # {key: why it has no value}
    notes: tuple = ()  # what the numbers alone do not say
    time_budget_s: float | None = None
    timed_out: bool = False

    @property
    def regimes(self) -> list[dict]:
        """Runs of the sweep's G_n sign ("-", "0" below the threshold, "+"); pre-compressions
        whose G_n has no value are left out (``notes`` says which)."""
        out = []
        for d, g in zip(self.deltas, self.G_n_over_Y, strict=True):
            if not math.isfinite(g):
                continue
            s = "0" if abs(g) < ZERO_THRESHOLD else ("-" if g < 0 else "+")
            if out and out[-1]["G_n_sign"] == s:
                out[-1]["to"] = float(d)
            else:
                out.append({"from": float(d), "to": float(d), "G_n_sign": s})
        return out

    @property
    def peak(self) -> dict | None:
        """The largest G_n / Y of the sweep and where (None if no G_n has a value)."""
        finite = np.isfinite(self.G_n_over_Y)
        if not finite.any():
            return None
        i = int(np.argmax(np.where(finite, self.G_n_over_Y, -np.inf)))
        return {"delta": float(self.deltas[i]), "G_n_over_Y": float(self.G_n_over_Y[i])}

    @property
    def all_converged(self) -> bool:
        return bool(self.converged.all())

    def to_dict(self) -> dict:
        """The JSON form: no NaN or inf anywhere; a quantity without a value is None and
        ``reasons`` says why, by key; ``notes`` says what else the numbers do not."""
        p = self.params
        src = dict(p.source)
        far = src.pop("extrapolation", [])
        res = self.residual[np.isfinite(self.residual)]
        out = {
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
            "delta_b": _value(self.delta_b),
            "delta_c": _value(self.delta_c),
            "delta_b_formula": _value(self.delta_b_formula),
            "delta_c_formula": _value(self.delta_c_formula),
            "twist_coefficient": _value(self.twist_coefficient),
            "twist_coefficient_formula": _value(self.twist_coefficient_formula),
            "moduli": [
                {
                    "delta": float(d),
                    "G_n_over_Y": _value(gn),
                    "G_s_over_Y": _value(gs),
                    "G_n_over_Y_limit": _value(ln),
                    "G_s_over_Y_limit": _value(ls),
                    "converged": bool(c),
                    "residual": _value(r),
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
                "max_residual_N_m": float(res.max()) if len(res) else None,
                "stability_losses": self.stability_losses,
                "largest_tilt_jump_at_a_loss_rad": _value(self.largest_jump_rad),
                "time_budget_s": self.time_budget_s,
                "timed_out": self.timed_out,
            },
            "stiffness_over_Y": {k: _value(v) for k, v in self.stiffness.items()},
            "reasons": dict(self.reasons),
            "notes": list(self.notes),
        }
        # every top-level quantity without a value has its reason (a safety net: predict
        # states them; this keeps the contract if a new one is added without)
        for key in ("delta_b", "delta_c", "twist_coefficient", "G_n_peak"):
            if out[key] is None:
                out["reasons"].setdefault(key, "the model gives no value")
        for key, v in out["stiffness_over_Y"].items():
            if v is None:
                out["reasons"].setdefault(f"stiffness_over_Y.{key}", "the model gives no value")
        return out


def _value(x):
    """A float for JSON, None where there is none (NaN, inf); bools and ints pass."""
    if x is None or isinstance(x, (bool, np.bool_)):
        return None if x is None else bool(x)
    x = float(x)
    return x if math.isfinite(x) else None


TIME_BUDGET_S = 10.0  # s: what predict and the harness may spend, at most (see time_budget)


def default_time_budget(l: int) -> float:
    """The wall time one predict (or harness run) may take by default: 10 s, and beyond 100
    beams in proportion to them (the solves grow as l; the paper's column takes ~0.05 s)."""
    return TIME_BUDGET_S * max(1.0, l / 100.0)


def _check_budget(time_budget_s, l: int) -> float:
    if time_budget_s is None:
        return default_time_budget(l)
    ok = isinstance(time_budget_s, (int, float)) and not isinstance(time_budget_s, bool)
    if not (ok and math.isfinite(time_budget_s) and time_budget_s > 0):
        raise ParameterError("time_budget_s", time_budget_s, "a number of seconds > 0")
    return float(time_budget_s)


def buckling_end(db: float, dc: float) -> float:
    """Where the buckling regime delta_b .. is fitted to: the self-contact onset, or without
    one the end of the rheometer's sweep, :data:`SWEEP_TOP` (so ``predict`` and ``test`` fit
    the twist law over the same compressions; the square-root law is the small-tilt one),
    or :data:`chain.ONSET_LIMIT` for a column that buckles only beyond the sweep."""
    if math.isfinite(dc):
        return dc
    if not math.isfinite(db):
        return math.nan
    return SWEEP_TOP if db < SWEEP_TOP else chain.ONSET_LIMIT


def _stiffness_grid(db: float, dc: float) -> tuple[np.ndarray, np.ndarray]:
    """The clamped compressions the buckling and self-contact slopes are fitted over."""
    end = buckling_end(db, dc)
    buck = np.linspace(db, end, 30)[1:-1] if math.isfinite(end) and end > db else []
    contact = np.linspace(dc, dc + 0.05, 6)[1:] if math.isfinite(dc) else []
    contact = np.asarray(contact, float)
    return np.asarray(buck, float), contact[contact < 0.95]


def _stiffness(p: ModelParams, db: float, dc: float, states=None) -> tuple[dict, dict]:
    """Effective stiffness Y_eff / Y of the three regimes (slopes of sigma / Y), and the
    reasons for the ones without a value. Before buckling the column is straight, P = k a0
    delta exactly, and the slope is n k a0 / (A Y) in closed form; the others are fitted to
    the clamped compression (``states``: its solves over :func:`_stiffness_grid`)."""
    buck, contact = _stiffness_grid(db, dc)
    grid = np.concatenate([buck, contact])
    conv = True
    s = np.zeros(0)
    if len(grid):
        if states is None:
            states = solve(p, Loading.gap(p, grid, 0.0), delta_guess=grid)
        s = p.n * states.P / p.area / p.youngs
        conv = bool(states.converged.all())
    q = p.bending_ratio
    reasons = {}

    def slope(sel, key, why):
        if sel.sum() >= 2 and np.isfinite(s[sel]).all():
            return float(np.polyfit(grid[sel], s[sel], 1)[0])
        if sel.sum() >= 2:
            why = "the clamped compression gave no finite force over that regime (not converged)"
        reasons[f"stiffness_over_Y.{key}"] = why
        return None

    idx = np.arange(len(grid))
    if not math.isfinite(db):
        why = f"no buckling regime: 2 k_b/(k a0^2) = {q:.3g} >= 1/4 (the column never buckles)"
        buckling = slope(idx < 0, "buckling", why)
        self_contact = slope(
            idx < 0,
            "self_contact",
            "no self-contact regime: the column never buckles, so its beams never tilt to "
            f"theta_c = {p.theta_c:.3g} rad",
        )
    else:
        buckling = slope(
            idx < len(buck),
            "buckling",
            f"no buckling regime: delta_c = {dc:.4g} does not exceed delta_b = {db:.4g}",
        )
        self_contact = slope(
            idx >= len(buck),
            "self_contact",
            "no self-contact regime: "
            + (
                f"delta_c = {dc:.4g} leaves no room below full compression"
                if math.isfinite(dc)
                else f"the beams reach no contact below delta = {chain.ONSET_LIMIT:g}"
            ),
        )
    stiff = {
        "pre_buckling": p.n * p.k * p.a0 / (p.area * p.youngs),
        "buckling": buckling,
        "self_contact": self_contact,
        "converged": conv,
    }
    return stiff, reasons


def _onset_reasons(p: ModelParams, db: float, dc: float) -> dict:
    q = p.bending_ratio
    out = {}
    if not math.isfinite(db):
        out["delta_b"] = (
            f"no twist buckling: 2 k_b/(k a0^2) = {q:.3g} >= 1/4, the largest value of "
            "delta(1 - delta), so the straight column stays stable at every compression"
        )
        out["delta_c"] = (
            f"no self-contact: the column never buckles (2 k_b/(k a0^2) = {q:.3g} >= 1/4), so "
            f"its beams never tilt to theta_c = {p.theta_c:.3g} rad"
        )
        out["delta_b_formula"] = (
            f"the paper's formula approximates the root of delta (1 - delta) = "
            f"2 k_b/(k a0^2) = {q:.3g}, which has none below 1/2"
        )
    elif not math.isfinite(dc):
        out["delta_c"] = contact_reason(p.theta_c, db, chain.contact_compression(p))
    if "delta_c" in out or not math.isfinite(chain.delta_c_formula(p)):
        out["delta_c_formula"] = (
            f"the paper's formula (1 - cos theta_c) + 2 k_b/(k a0^2) gives "
            f"{1.0 - math.cos(p.theta_c) + q:.3g}, at or beyond delta = "
            f"{chain.ONSET_LIMIT:g} where the model places no onset"
            if "delta_c" not in out or math.isfinite(db)
            else "no buckling, so no self-contact to approximate"
        )
    return out


def onset_reasons(p: ModelParams) -> dict:
    """Why delta_b, delta_c or the paper's formulas have no value for the constants ``p``
    (keys of :class:`Prediction`'s ``reasons``; empty where every onset exists)."""
    return _onset_reasons(p, chain.delta_b(p), chain.delta_c(p))


# theta_c of a contour without teeth (alpha at the model's floor: params.NO_TEETH)
NO_TEETH_THETA_C = 0.5 * math.pi - 2.0 * MODEL_LIMITS["alpha"][0] - 1e-12


def contact_reason(theta_c: float, db: float, at: float) -> str:
    """Why a column that buckles at ``db`` has no self-contact onset: its branch reaches
    theta_c only at ``at``, at or beyond :data:`chain.ONSET_LIMIT` (or never: NaN)."""
    tilt = f"theta_c = {theta_c:.4g} rad ({math.degrees(theta_c):.1f} degrees)"
    if theta_c >= NO_TEETH_THETA_C:
        return (
            "no self-contact: the contour has no teeth between its lobes and the beams' "
            "middles (or teeth whose walls never meet below a right angle of tilt), so no "
            "contact arms, and the model's self-contact needs them (the walls would meet "
            "only as the pore closes flat)"
        )
    if math.isfinite(at):
        return (
            f"no self-contact below delta = {chain.ONSET_LIMIT:g}: it buckles at delta_b = "
            f"{db:.4g}, but its beams reach contact, {tilt}, only at delta = {at:.3g} on the "
            "buckled branch, where the model places no onset"
        )
    return (
        f"no self-contact: it buckles at delta_b = {db:.4g}, but the buckled branch has no "
        f"equilibrium at contact ({tilt})"
    )


def predict(
    p: ModelParams,
    deltas=None,
    *,
    method: str = "chain",
    progress=None,
    time_budget_s: float | None = None,
) -> Prediction:
    """Everything ``metagen predict`` reports, for the model constants ``p``.

    ``time_budget_s``: the wall time it may take (default :func:`default_time_budget`);
    where it runs out the solves stop, and the prediction says so (``solver.timed_out``,
    unconverged pre-compressions and a note) instead of running on.
    """
    check_method(method)
    d = DEFAULT_DELTAS if deltas is None else np.asarray(deltas, dtype=float)
    if d.ndim != 1 or not len(d) or not np.isfinite(d).all() or (d < 0).any() or (d >= 1).any():
        raise ParameterError("delta", list(np.atleast_1d(d)), "finite strains in [0, 1)")
    budget_s = _check_budget(time_budget_s, p.l)
    with time_budget(budget_s) as budget:
        db, dc = chain.delta_b(p), chain.delta_c(p)
        end = buckling_end(db, dc)
        if math.isfinite(end) and end > db:
            comp = compression(p, np.linspace(db, end, 40)[1:-1], clamped=False)
            A = twist_fit(p, comp, end)
        else:
            comp, A = None, math.nan
        # the sweep's clamped starts and the stiffness fits' clamped compressions: one solve
        buck, contact = _stiffness_grid(db, dc)
        clamped_d = np.concatenate([d, buck, contact])
        clamped = solve(p, Loading.gap(p, clamped_d, 0.0), delta_guess=clamped_d)
        B = len(d)
        tor = fixed_gap_torsion(
            p, d, method=method, progress=progress, start=clamped.take(np.arange(B))
        )
        stiff_states = clamped.take(np.arange(B, len(clamped_d))) if len(clamped_d) > B else None
        stiffness, stiff_reasons = _stiffness(p, db, dc, stiff_states)
    gn_lim, gs_lim = exact_limits(p, d)
    path = tor.path
    converged = path.converged.all(axis=0) & path.stable.all(axis=0)
    residual = path.residual.max(axis=0)
    reasons = _onset_reasons(p, db, dc)
    if not math.isfinite(A):
        if math.isfinite(db):
            reasons["twist_coefficient"] = (
                f"no twist law to fit: the buckling regime delta_b = {db:.4g} .. delta_c = "
                f"{dc:.4g} is empty"
                if comp is None
                else "the torsion-free compression gave no converged twist over "
                f"delta_b = {db:.4g} .. delta_c = {dc:.4g}"
            )
        else:
            reasons["twist_coefficient"] = (
                f"no twist: the column never buckles (2 k_b/(k a0^2) = {p.bending_ratio:.3g} "
                ">= 1/4), so compression turns the top by nothing"
            )
    reasons.update(stiff_reasons)
    pred = Prediction(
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
        converged=converged,
        residual=residual,
        stability_losses=int(path.snapped.sum()),
        largest_jump_rad=path.largest_snap(),
        stiffness=stiffness,
        time_budget_s=budget_s,
        timed_out=budget.hit,
    )
    if pred.peak is None:
        reasons["G_n_peak"] = "no pre-compression of the sweep gave a finite G_n"
    notes = _notes(pred, db, dc, budget.hit, budget_s)
    return replace(pred, reasons=reasons, notes=tuple(notes))


def _notes(pr: Prediction, db: float, dc: float, timed_out: bool, budget_s: float) -> list:
    p, d = pr.params, pr.deltas
    notes = []
    top = float(d.max())
    for name, v in (("delta_b", db), ("delta_c", dc)):
        if math.isfinite(v) and v > top:
            notes.append(
                f"{name} = {v:.3g} lies beyond the sweep's largest pre-compression {top:.3g}"
            )
    bad = ~pr.converged
    if bad.any():
        res = pr.residual[bad]
        res = res[np.isfinite(res)]
        worst = f"{res.max():.2g} N m" if len(res) else "not finite"
        why = (
            f"the time budget of {budget_s:g} s ran out"
            if timed_out
            else "the solver did not reach a converged, stable state"
        )
        notes.append(
            f"{why}: {int(bad.sum())} of the {len(d)} pre-compressions are not converged "
            f"(largest residual {worst}); their moduli say converged = false"
        )
    elif timed_out:
        notes.append(f"the time budget of {budget_s:g} s ran out (the sweep had converged)")
    missing = d[~np.isfinite(pr.G_n_over_Y)]
    if len(missing):
        notes.append(
            "G_n has no value (non-finite forces) at delta = "
            + ", ".join(f"{x:.3g}" for x in missing[:8])
            + (" ..." if len(missing) > 8 else "")
            + "; the regimes leave them out"
        )
    pk = pr.peak
    if pk is not None and pk["G_n_over_Y"] <= ZERO_THRESHOLD:
        where = (
            "G_n is not positive anywhere on the sweep"
            if pk["G_n_over_Y"] <= 0
            else f"G_n never leaves the 0 band (|G_n| < {ZERO_THRESHOLD:g} Y) upwards"
        )
        notes.append(
            f"{where}: G_n_peak is its largest value, "
            f"{pk['G_n_over_Y']:.3g} Y at delta = {pk['delta']:.3g}"
        )
    if p.l == 1:
        notes.append(
            "one beam with its gap and travel held has no free tilt: each fixed-gap state is "
            "set by the plates alone (and stable); for the same reason the clamped "
            "compression stays straight, so its buckling and self-contact slopes are the "
            "pre-buckling one"
        )
    return notes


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


def _straight_windows(a: float, b: float, lo: float, hi: float | None) -> list[dict]:
    """The G_n sign windows of the straight column between compressions lo and hi (None: to
    the end), from its exact phi -> 0 limit G_n / Y = a / (1 - delta) - b (see
    :func:`metagen.model.experiments.exact_limits`): it grows with delta, so it crosses each
    threshold once, at delta = 1 - a / (b + level)."""

    def crossing(level):
        return 1.0 - a / (b + level) if b + level > 0 else -math.inf  # above it everywhere

    top = math.inf if hi is None else hi
    cuts = [lo, min(max(crossing(-ZERO_THRESHOLD), lo), top)]
    cuts.append(min(max(crossing(ZERO_THRESHOLD), cuts[-1]), top))
    cuts.append(top)
    out = []
    for sign, x0, x1 in zip("-0+", cuts[:-1], cuts[1:], strict=True):
        if x1 > x0 or (x1 == x0 == lo and not out and x1 == top):
            out.append({"from": x0, "to": None if x1 == math.inf else x1, "G_n_sign": sign})
    return out


def _joined(windows: list[dict]) -> list[dict]:
    """Adjacent windows of the same sign as one."""
    out = []
    for w in windows:
        if out and out[-1]["G_n_sign"] == w["G_n_sign"]:
            out[-1]["to"] = w["to"]
        else:
            out.append(dict(w))
    return out


def _screen_source(p: ModelParams) -> dict:
    src = dict(p.source)
    far = src.pop("extrapolation", [])
    return {"source": src, "extrapolation": bool(far), "extrapolation_reasons": list(far)}


def closed_forms(k, kb, kc, a0, theta_c, h0, R, n, J, Y, phi_max: float = PHI_FIT_MAX) -> dict:
    """The screen's closed forms on arrays of constants (SI): ``q`` = 2 k_b/(k a0^2),
    ``delta_b`` (NaN: never buckles), ``delta_c`` (NaN without buckling, without a branch
    at contact or at or beyond :data:`chain.ONSET_LIMIT`), ``contact_compression`` (the
    branch at theta_c wherever it lies), ``delta_plus`` and ``delta_end`` (the buckled
    branch at theta_c -+ gamma_max; ``delta_plus`` inf where it lies beyond the limit),
    ``gamma_max`` = phi_max R / h0, and ``lim_a``, ``lim_b`` of the straight column's exact
    limit G_n / Y = a / (1 - delta) - b. Shared by :func:`screen` and
    :mod:`metagen.search.screen`."""
    tc = theta_c
    q = 2.0 * kb / (k * a0 * a0)
    with np.errstate(all="ignore"):  # no branch (NaN) is a case of its own
        db = np.where(q < 0.25, 0.5 * (1.0 - np.sqrt(np.maximum(1.0 - 4.0 * q, 0.0))), np.nan)
        at_contact = np.where(np.isfinite(db), _branch_delta(k, kb, kc, a0, tc, tc), np.nan)
        dc = np.where(at_contact < chain.ONSET_LIMIT, at_contact, np.nan)
        g = phi_max * R / h0
        d_plus = _branch_delta(k, kb, kc, a0, tc, np.maximum(tc - g, 1e-9))
        # a + window that would open only beyond the onset limit does not open at all
        d_plus = np.where(d_plus >= chain.ONSET_LIMIT, np.inf, d_plus)
        d_end = _branch_delta(k, kb, kc, a0, tc, np.minimum(tc + g, 0.5 * math.pi - 1e-9))
    return {
        "q": q,
        "delta_b": db,
        "delta_c": dc,
        "contact_compression": at_contact,
        "delta_plus": d_plus,
        "delta_end": d_end,
        "gamma_max": g,
        "lim_a": n * R * R * 2.0 * kb / (a0 * J * Y),
        "lim_b": n * R * R * k * a0 / (2.0 * J * Y),
    }


def screen(params: list[ModelParams], phi_max: float = PHI_FIT_MAX) -> list[dict]:
    """delta_b, delta_c and the G_n sign windows of many designs at once, from closed forms.

    The cheapest tier that answers "where is G_n negative, zero, positive": under a fixed-gap
    torsion up to phi_max the beams tilting with the shear gain about gamma_max = phi_max R / h0
    of tilt and those tilting against it lose as much, so G_n turns positive once the former
    reach contact, delta(theta_c - gamma_max) on the buckled branch, and falls back to ~0 once
    the latter stay in contact too, delta(theta_c + gamma_max). Before delta_b (and for a
    column that never buckles, everywhere) the windows come from the straight column's exact
    phi -> 0 limit. Checked against the full sweep in the tests and the benchmark.

    Each dict: ``delta_b``, ``delta_c`` (None where there is none, with ``reasons``),
    ``regimes`` (``to`` None: to the end), ``tier`` (which closed form gave them), the
    constants' ``source`` and ``extrapolation``, and ``notes``.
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
    n, J, Y = arr(lambda p: p.n), arr(lambda p: p.J), arr(lambda p: p.youngs)
    f = closed_forms(k, kb, kc, a0, tc, h0, R, n, J, Y, phi_max)
    q, db, dc, d_plus, d_end = f["q"], f["delta_b"], f["delta_c"], f["delta_plus"], f["delta_end"]
    lim_a, lim_b, g = f["lim_a"], f["lim_b"], f["gamma_max"]
    out = []
    for i, p in enumerate(params):
        reasons, notes = _onset_reasons(p, float(db[i]), float(dc[i])), []
        if not math.isfinite(db[i]):
            regimes = _straight_windows(lim_a[i], lim_b[i], 0.0, None)
            tier = (
                "analytic (the straight column's exact phi -> 0 limit: it never buckles, "
                f"2 k_b/(k a0^2) = {q[i]:.3g} >= 1/4)"
            )
        else:
            b_i = float(db[i])
            lo = max(float(d_plus[i]), b_i) if not math.isnan(d_plus[i]) else b_i
            end = float(d_end[i]) if math.isfinite(d_end[i]) else None
            if math.isinf(lo):
                notes.append(
                    "G_n stays ~0 once buckled: no beam reaches contact below delta = "
                    f"{chain.ONSET_LIMIT:g}, even tilted by the shear"
                )
            elif end is None:
                notes.append(
                    "the + window is open-ended: the buckled branch has no equilibrium at "
                    f"theta_c + gamma_max = {tc[i] + g[i]:.3g} rad"
                )
            windows = _straight_windows(lim_a[i], lim_b[i], 0.0, b_i)
            windows.append({"from": b_i, "to": None if math.isinf(lo) else lo, "G_n_sign": "0"})
            if end is None and not math.isinf(lo):
                windows.append({"from": lo, "to": None, "G_n_sign": "+"})
            elif not math.isinf(lo):
                windows.append({"from": lo, "to": max(end, lo), "G_n_sign": "+"})
                windows.append({"from": max(end, lo), "to": None, "G_n_sign": "0"})
            regimes = _joined(w for w in windows if w["to"] is None or w["to"] > w["from"])
            tier = f"analytic (closed-form branch, phi_max = {phi_max:g} rad)"
        out.append(
            {
                "delta_b": _value(db[i]),
                "delta_c": _value(dc[i]),
                "regimes": regimes,
                "tier": tier,
                **_screen_source(p),
                "reasons": reasons,
                "notes": notes,
            }
        )
    return out


def _unavailable(exc: ParameterError) -> dict:
    """The screen's answer for a design the model has no constants for."""
    why = f"the model has no constants for this design: {exc}"
    return {
        "delta_b": None,
        "delta_c": None,
        "regimes": [],
        "tier": "none (the mapping to the model's constants left its range)",
        "source": {},
        "extrapolation": True,
        "extrapolation_reasons": [str(exc)],
        "reasons": {"delta_b": why, "delta_c": why, "regimes": why},
        "notes": [],
    }


def screen_designs(designs, phi_max: float = PHI_FIT_MAX) -> list[dict]:
    """:func:`screen` for designs: the mapping to the model's constants, then the closed
    forms (about 2 ms a design, nearly all of it the mapping). A design whose mapped
    constants leave the model's range gets None values and the reason, not an error."""
    from .params import params_from_design

    params, failed = [], {}
    for i, d in enumerate(designs):
        try:
            params.append(params_from_design(d))
        except ParameterError as exc:
            failed[i] = _unavailable(exc)
    done = iter(screen(params, phi_max))
    return [failed[i] if i in failed else next(done) for i in range(len(params) + len(failed))]
