"""The cheap tier over arrays of candidates: validity, ligaments, mapped constants and the
analytic screen, vectorised, for searches and maps.

Building a :class:`~metagen.design.Design` and screening it costs milliseconds a design; a
search over thousands of candidates cannot afford that. :func:`evaluate` does the same
arithmetic on arrays, in the same order, so its numbers equal the per-design ones
(``Design``, ``params_from_design``, ``screen_designs``) to round-off; the tests hold it to
that on hundreds of random designs. Where the per-design path raises, the batch marks the
candidate (``valid`` or ``model_ok`` False) and says why, with the same first reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from ..design import (
    MAX_LAYERS,
    MAX_PORES,
    MIN_FEATURE_MM,
    S_MIN_FRACTION,
    TOUCH_GAP_MM,
    PrinterProfile,
)
from ..model.experiments import PHI_FIT_MAX
from ..model.params import DIMENSIONLESS_LIMITS, MM, MODEL_LIMITS, PAPER_Y, constant_rows
from ..model.predict import ZERO_THRESHOLD, closed_forms
from ..part.contour import s_of_u
from ..part.features import feature_rows


@dataclass(frozen=True)
class Batch:
    """N candidates and what the cheap tier says of each (arrays of length N).

    ``valid``: a Design would accept it (``invalid`` the first reason where not);
    ``printable``: valid, every hinge, the shell wall and the clamps at least the printer's
    error width, and the part fits the build volume; ``warning``: some feature below the
    printer's warning width. ``model_ok``: the mapped constants lie in the model's range
    (``model_error`` why not). Quantities without a value are NaN here and None in
    :meth:`row`, with the reason."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    pitch_z: np.ndarray
    layers: np.ndarray
    pores: np.ndarray
    r_outer: np.ndarray
    r_inner: np.ndarray
    clamp_height: np.ndarray
    valid: np.ndarray
    invalid: np.ndarray
    circ_outer: np.ndarray
    circ_inner: np.ndarray
    axial_outer: np.ndarray
    axial_inner: np.ndarray
    thinnest_mm: np.ndarray
    fits: np.ndarray
    printable: np.ndarray
    warning: np.ndarray
    model_ok: np.ndarray
    model_error: np.ndarray
    k: np.ndarray
    kb: np.ndarray
    theta_c: np.ndarray
    r_mm: np.ndarray
    bending_ratio: np.ndarray
    delta_b: np.ndarray
    delta_c: np.ndarray
    contact_compression: np.ndarray
    delta_plus: np.ndarray
    delta_end: np.ndarray
    lim_a: np.ndarray
    lim_b: np.ndarray
    twist_coefficient: np.ndarray
    extrapolation: np.ndarray
    outside: np.ndarray
    toothed: np.ndarray
    sd_k: np.ndarray
    sd_kb: np.ndarray
    sd_theta_c: np.ndarray
    sd_r: np.ndarray
    domain_sd: np.ndarray

    def __len__(self) -> int:
        return len(self.a)

    def row(self, i: int) -> dict:
        """Candidate i as plain Python values (None for a value the tier has not)."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)[i]
            if isinstance(v, np.bool_):
                v = bool(v)
            elif isinstance(v, np.integer):
                v = int(v)
            elif isinstance(v, np.floating):
                v = float(v) if math.isfinite(v) else None
            else:
                v = str(v)
            out[f.name] = v
        return out


# --------------------------------------------------------------------------- geometry
def _argmax_rows(f, lo: float, hi: float, n_rows: int, n: int = 257, rounds: int = 4):
    """:func:`metagen.part.contour._argmax_at` for N functions at once: f maps an (N, m) array of u
    to (N, m) values; the same grid and refinement, so the same (maximum, where)."""
    u = np.broadcast_to(np.linspace(lo, hi, n), (n_rows, n))
    idx = np.arange(n_rows)
    for _ in range(rounds):
        v = f(u)
        k = np.argmax(v, axis=1)
        h = u[:, 1] - u[:, 0]
        uk = u[idx, k]
        u = np.linspace(np.maximum(lo, uk - h), np.minimum(hi, uk + h), 33, axis=1)
    v = f(u)
    k = np.argmax(v, axis=1)
    return v[idx, k], u[idx, k]


def _extents(a, b, c, r_outer):
    """max x of the contour (its half-width) and max y / sqrt(R^2 + x^2) (its half-height
    per unit radius): what both hinge widths follow from
    (:func:`metagen.part.contour.hinge_gaps`)."""
    A, B, C, R = (v[:, None] for v in (a, b, c, r_outer))
    x_max, tip = _argmax_rows(lambda u: s_of_u(u, A, B, C) * np.cos(u), 0.0, math.pi / 4.0, len(a))

    def z_rel(u):
        s = s_of_u(u, A, B, C)
        return (s * np.sin(u)) / np.hypot(R, s * np.cos(u))

    return x_max, _argmax_rows(z_rel, math.pi / 4.0, math.pi / 2.0, len(a))[0], tip


def _hinges(x_max, z_rel_max, pores, r_outer, pitch_z, rho):
    circ = 2.0 * rho * (math.pi / pores - np.arctan2(x_max, r_outer))
    return circ, pitch_z - 2.0 * (rho * z_rel_max)


def _s_min(a, b):
    """min over u of s(u)/c (closed form in t = cos 4u, as
    :func:`metagen.part.contour.bracket_min`)."""

    def f(t):
        return 1.0 - a - 2.0 * b + a * t + 2.0 * b * t * t

    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = np.where(b != 0.0, -a / (4.0 * np.where(b != 0.0, b, 1.0)), 2.0)
    inner = np.where((t0 > -1.0) & (t0 < 1.0), f(t0), np.inf)
    return np.minimum(np.minimum(f(-1.0), f(1.0)), inner)


# --------------------------------------------------------------------------- evaluate
def _arrays(**kw) -> dict:
    arrs = np.broadcast_arrays(*(np.asarray(v) for v in kw.values()))
    out = {k: np.array(v, dtype=float).ravel() for k, v in zip(kw, arrs, strict=True)}
    for k in ("layers", "pores"):
        out[k] = out[k].astype(np.int64)
    return out


def _validity(g: dict, clamps: bool = True) -> np.ndarray:
    """The first reason a Design would refuse each candidate ('' where it accepts)."""
    why = np.full(len(g["a"]), "", dtype=object)

    def rule(bad, text):
        sel = bad & (why == "")
        why[sel] = text

    rule((g["layers"] < 1) | (g["layers"] > MAX_LAYERS), f"layers outside [1, {MAX_LAYERS}]")
    rule((g["pores"] < 3) | (g["pores"] > MAX_PORES), f"pores outside [3, {MAX_PORES}]")
    for name in ("a", "b"):
        rule(~((g[name] >= -1.0) & (g[name] <= 1.0)), f"{name} outside [-1, 1]")
    rule(~((g["r_outer"] > 0) & (g["r_outer"] <= 1000.0)), "r_outer outside (0, 1000] mm")
    rule(
        ~((g["r_inner"] > 0) & (g["r_inner"] <= g["r_outer"] - MIN_FEATURE_MM)),
        f"r_inner outside (0, r_outer - {MIN_FEATURE_MM:g}] mm",
    )
    rule(~((g["pitch_z"] > 0) & (g["pitch_z"] <= 1000.0)), "pitch_z outside (0, 1000] mm")
    rule(
        ~(g["clamp_height"] >= (MIN_FEATURE_MM if clamps else 0.0)) | (g["clamp_height"] > 1000.0),
        "clamp_height outside [0.05, 1000] mm",
    )
    rule(~(_s_min(g["a"], g["b"]) > S_MIN_FRACTION), "min s(u)/c too small: move a, b toward 0")
    rule(~((g["c"] > 0) & (g["c"] <= 1000.0)), "c outside (0, 1000] mm")
    return why


def evaluate(
    a,
    b,
    c=None,
    *,
    pores=8,
    layers=4,
    pitch_z=10.025,
    r_outer=12.5,
    r_inner=7.5,
    clamp_height=3.0,
    clamps: bool = True,
    min_beam=None,
    printer: PrinterProfile | None = None,
    youngs: float = PAPER_Y,
    phi_max: float = PHI_FIT_MAX,
) -> Batch:
    """The cheap tier for every candidate (scalars and arrays broadcast). ``min_beam`` (mm)
    sets c as a Design does; ``clamps`` (one for all) as the Design field."""
    printer = printer or PrinterProfile()
    if c is None and min_beam is None:
        c = 4.7
    g = _arrays(
        a=a,
        b=b,
        c=0.0 if c is None else c,
        pores=pores,
        layers=layers,
        pitch_z=pitch_z,
        r_outer=r_outer,
        r_inner=r_inner,
        clamp_height=clamp_height,
        min_beam=np.nan if min_beam is None else min_beam,
    )
    N = len(g["a"])
    if min_beam is not None:
        mb, n, R = g["min_beam"], g["pores"], g["r_outer"]
        with np.errstate(all="ignore"):
            g["c"] = R * np.tan(0.5 * (2.0 * math.pi / n - mb / R))
    why = _validity(g, clamps)
    if min_beam is not None:
        top = g["r_outer"] * 2.0 * math.pi / g["pores"]
        sel = ~((g["min_beam"] > 0) & (g["min_beam"] < top)) & (why == "")
        why[sel] = "min_beam outside (0, 2 pi r_outer / pores) mm"
    ok = why == ""
    nan = np.full(N, np.nan)
    circ_o, circ_i, ax_o, ax_i = nan.copy(), nan.copy(), nan.copy(), nan.copy()
    tip = nan.copy()
    idx = np.flatnonzero(ok)
    if len(idx):
        x_max, zr, tip[idx] = _extents(*(g[k][idx] for k in ("a", "b", "c", "r_outer")))
        n, R, ri, p = (g[k][idx] for k in ("pores", "r_outer", "r_inner", "pitch_z"))
        circ_o[idx], ax_o[idx] = _hinges(x_max, zr, n, R, p, R)
        circ_i[idx], ax_i[idx] = _hinges(x_max, zr, n, R, p, ri)
    with np.errstate(invalid="ignore"):
        touch = ok & ~(np.minimum(circ_o, ax_o) >= TOUCH_GAP_MM)
    why[touch] = f"pores touch: a ligament below {TOUCH_GAP_MM:g} mm at the outer surface"
    ok = why == ""
    hinges = np.stack([circ_o, circ_i, ax_o, ax_i])
    thinnest = np.where(ok, np.min(hinges, axis=0), np.nan)
    shell = g["r_outer"] - g["r_inner"]
    clamp = g["clamp_height"] if clamps else np.full(N, np.inf)  # no clamps: no such feature
    feature_min = np.minimum(np.minimum(thinnest, shell), clamp)
    height = (g["layers"] + 1) * g["pitch_z"] + (2.0 * g["clamp_height"] if clamps else 0.0)
    dia = 2.0 * g["r_outer"]
    bv = sorted(printer.build_volume)
    ext = np.sort(np.stack([dia, dia, height]), axis=0)
    fits = (ext[0] <= bv[0]) & (ext[1] <= bv[1]) & (ext[2] <= bv[2])
    features = np.vstack([hinges, shell[None, :], clamp[None, :]])
    with np.errstate(invalid="ignore"):
        printable = ok & fits & (feature_min >= printer.ligament_error)
        between = (features >= printer.ligament_error) & (features < printer.ligament_warning)
        warning = ok & between.any(axis=0)  # as metagen check's warnings: not the errors
    model = _model(g, ok, circ_o, tip, youngs, phi_max)
    return Batch(
        **{k: g[k] for k in ("a", "b", "c", "pitch_z", "layers", "pores", "r_outer")},
        r_inner=g["r_inner"],
        clamp_height=g["clamp_height"],
        valid=ok,
        invalid=why.astype(str),
        circ_outer=circ_o,
        circ_inner=circ_i,
        axial_outer=ax_o,
        axial_inner=ax_i,
        thinnest_mm=thinnest,
        fits=fits & ok,
        printable=printable,
        warning=warning,
        **model,
    )


def _model(g: dict, ok, circ_o, tip, youngs: float, phi_max: float) -> dict:
    """Mapped constants (:func:`metagen.model.params_from_design`) and the analytic screen
    (:func:`metagen.model.screen`) for the valid candidates."""
    N = len(ok)
    out = {
        k: np.full(N, np.nan)
        for k in (
            "k",
            "kb",
            "theta_c",
            "r_mm",
            "bending_ratio",
            "delta_b",
            "delta_c",
            "contact_compression",
            "delta_plus",
            "delta_end",
            "lim_a",
            "lim_b",
            "twist_coefficient",
            "sd_k",
            "sd_kb",
            "sd_theta_c",
            "sd_r",
            "domain_sd",
        )
    }
    out["toothed"] = np.zeros(N, dtype=bool)
    outside = np.full(N, "", dtype=object)
    err = np.where(ok, "", "not a valid design").astype(object)
    idx = np.flatnonzero(ok)
    if len(idx):
        a, b, c, n, R, ri, p, l = (
            g[k][idx] for k in ("a", "b", "c", "pores", "r_outer", "r_inner", "pitch_z", "layers")
        )
        sub = {k: g[k][idx] for k in ("a", "b", "c", "pores", "layers", "pitch_z")}
        sub.update(r_outer=R, r_inner=ri)
        f = feature_rows(a, b, c, n, R, ri, p, circ_o[idx], tip[idx])
        m = constant_rows(sub, f)
        m["k"], m["kb"] = m["k"] * (youngs / PAPER_Y), m["kb"] * (youngs / PAPER_Y)
        for name in ("sd_k", "sd_kb", "sd_theta_c", "sd_r", "domain_sd"):
            out[name][idx] = m[name]
        out["toothed"][idx] = m["toothed"]
        outside[idx] = m["outside"]
        k, kb, alpha, r = m["k"], m["kb"], m["alpha"], m["r"]
        a0 = p * MM
        theta_c = 0.5 * math.pi - 2.0 * alpha  # as ModelParams.theta_c
        q = 2.0 * kb / (k * a0 * a0)
        # the model's range (ModelParams would refuse): the first constant outside it
        e = np.full(len(idx), "", dtype=object)
        for name, v in (("k", k), ("kb", kb), ("alpha", alpha), ("r", r)):
            lo_, hi_, unit = MODEL_LIMITS[name]
            e[(e == "") & ~((v >= lo_) & (v <= hi_))] = (
                f"the mapped {name} lies outside the model's [{lo_:.3g}, {hi_:.3g}] {unit}"
            )
        for key, v in (("bending_ratio", q), ("arm_ratio", (r / a0) ** 2)):
            lo_, hi_, formula, _ = DIMENSIONLESS_LIMITS[key]
            e[(e == "") & ~((v >= lo_) & (v <= hi_))] = (
                f"{formula} = outside the model's [{lo_:.3g}, {hi_:.3g}]"
            )
        e[(e == "") & (l > 200)] = "more than 200 layers: beyond the model"
        err[idx] = e
        good = e == ""
        Rm = 0.5 * (R + ri) * MM
        h0 = l * a0
        J = 0.5 * math.pi * ((R * MM) ** 4 - (ri * MM) ** 4)
        f = closed_forms(k, kb, k * r * r, a0, theta_c, h0, Rm, n, J, youngs, phi_max)
        db = f["delta_b"]
        twist = np.where(np.isfinite(db), h0 / Rm * math.sqrt(2.0), np.nan)  # the paper's A
        vals = dict(
            twist_coefficient=twist,
            k=k,
            kb=kb,
            theta_c=theta_c,
            r_mm=r / MM,
            bending_ratio=q,
            delta_b=db,
            delta_c=f["delta_c"],
            contact_compression=f["contact_compression"],
            delta_plus=f["delta_plus"],
            delta_end=f["delta_end"],
            lim_a=f["lim_a"],
            lim_b=f["lim_b"],
        )
        for name, v in vals.items():
            out[name][idx] = np.where(good, v, np.nan)
    far = outside != ""
    out["model_ok"] = err == ""
    out["model_error"] = err.astype(str)
    out["extrapolation"] = far & ok
    out["outside"] = outside.astype(str)
    return out


def gn_sign_at(res: Batch, delta: float) -> np.ndarray:
    """The screen's G_n sign (-1, 0, +1) at pre-compression ``delta`` for each candidate:
    the window of :func:`metagen.model.screen`'s regimes that holds ``delta`` (0 where the
    model has no answer; see ``valid`` and ``model_ok``)."""
    d = float(delta)
    db, lo_p, end = res.delta_b, res.delta_plus, res.delta_end
    buckles = np.isfinite(db)
    with np.errstate(all="ignore"):
        top = np.where(buckles, db, np.inf)

        def crossing(level):
            den = res.lim_b + level
            return np.where(den > 0, 1.0 - res.lim_a / np.where(den > 0, den, 1.0), -np.inf)

        c1 = np.minimum(np.maximum(crossing(-ZERO_THRESHOLD), 0.0), top)
        c2 = np.minimum(np.maximum(crossing(ZERO_THRESHOLD), c1), top)
        straight = np.where(d < c1, -1, np.where(d < c2, 0, 1))
        # NaN: no branch at theta_c - gamma_max; inf: it lies beyond the onset limit
        lo = np.where(np.isnan(lo_p), db, np.maximum(lo_p, db))
        hi = np.where(np.isfinite(end), np.maximum(end, lo), np.inf)
        buckled = np.where(d < lo, 0, np.where(d < hi, 1, 0))
        sign = np.where(buckles & (d >= db), buckled, straight)
    known = res.model_ok & np.isfinite(res.lim_a)
    return np.where(known, sign, 0).astype(np.int8)
