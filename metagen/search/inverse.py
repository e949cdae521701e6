"""Inverse design: which printable design puts the onsets and the Poynting sign where asked.

The cheap tier searches, the spring model confirms ("no more model than the question needs"):

1. the analytic screen (:mod:`metagen.search.screen`, vectorised) scores a scrambled Sobol sample of
   the free variables, then three rounds of Gaussian refinement around the best;
2. the best distinct candidates, rounded to the digits a user types, are rebuilt as
   :class:`~metagen.design.Design` objects, checked against the printer as ``metagen build``
   checks them, and predicted by the spring model (``metagen predict``'s sweep, with the
   targets' pre-compressions added); only that prediction decides whether a target is met;
3. where no design meets every target, the search is repeated with the printer's limit
   relaxed, then with wider bounds, to name the constraint that binds.

Every target has a margin: 1 - |error| / tolerance for a value (>= 0: met), and for a G_n
sign how far (in units of 0.01 strain, capped at 1) the sign holds on either side of the
asked pre-compression (negative: how far away the asked sign is). A design's score is its
smallest margin; a printer warning costs 0.5 of it and an extrapolation of the mapping 0.25.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..design import TOUCH_GAP_MM, Design, PrinterProfile
from ..errors import MetagenError, ParameterError

SIGN_NAMES = {"-": -1, "0": 0, "+": 1}
SIGN_TEXT = {-1: "-", 0: "0", 1: "+"}
ROBUST = 0.01  # strain: a sign that holds this far on both sides has margin 1
WARNING_COST, EXTRAPOLATION_COST = 0.5, 0.25
DEFAULT_BOUNDS = {
    "a": (-0.35, 0.0),
    "b": (0.0, 0.42),
    "c": (3.5, 5.4),
    "pitch_z": (8.0, 13.0),
    "layers": (2, 10),
    "pores": (6, 12),
}
WIDE_BOUNDS = {
    "a": (-0.6, 0.3),
    "b": (-0.2, 0.6),
    "c": (1.5, 7.0),
    "pitch_z": (5.0, 20.0),
    "layers": (1, 16),
    "pores": (4, 16),
}
FREE_NAMES = tuple(DEFAULT_BOUNDS)
INTEGER = ("layers", "pores")
DIGITS = {"a": 4, "b": 4, "c": 3, "pitch_z": 2}  # what the returned designs are rounded to
DISTINCT = 0.03  # confirmed designs differ by at least this fraction of some free range


# --------------------------------------------------------------------------- targets
@dataclass(frozen=True)
class Target:
    """One target: a value (``delta_b``, ``delta_c``, ``twist``) within ``tol``, a G_n sign
    at pre-compression ``at`` (``gn_sign``), or G_n positive over [lo, hi] (``gn_positive``)."""

    kind: str
    value: float | None = None
    tol: float | None = None
    sign: int | None = None
    at: float | None = None
    lo: float | None = None
    hi: float | None = None

    @property
    def key(self) -> str:
        if self.kind == "gn_sign":
            return f"gn_sign@{self.at:g}"
        if self.kind == "gn_positive":
            return f"gn_positive@{self.lo:g}:{self.hi:g}"
        return self.kind

    @property
    def label(self) -> str:
        if self.kind == "gn_sign":
            return f"G_n {SIGN_TEXT[self.sign]} at delta = {self.at:g}"
        if self.kind == "gn_positive":
            return f"G_n + for delta {self.lo:g}..{self.hi:g}"
        name = {"delta_b": "delta_b", "delta_c": "delta_c", "twist": "twist coefficient"}
        return f"{name[self.kind]} = {self.value:g} +- {self.tol:g}"

    def deltas(self) -> list[float]:
        """The pre-compressions the forward check needs."""
        if self.kind == "gn_sign":
            return [self.at + h for h in (-ROBUST, -0.5 * ROBUST, 0.0, 0.5 * ROBUST, ROBUST)]
        if self.kind == "gn_positive":
            n = max(2, int(round((self.hi - self.lo) / 0.0025)) + 1)
            return list(np.linspace(self.lo - ROBUST, self.hi + ROBUST, n + 8))
        return []

    def to_dict(self) -> dict:
        out = {"kind": self.kind, "key": self.key, "label": self.label}
        for k in ("value", "tol", "at", "lo", "hi"):
            if getattr(self, k) is not None:
                out[k] = getattr(self, k)
        if self.sign is not None:
            out["sign"] = SIGN_TEXT[self.sign]
        return out


def _float(flag: str, text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ParameterError(flag, text, what) from None
    if not math.isfinite(v):
        raise ParameterError(flag, text, what)
    return v


# the model places onsets below delta = 1/2 (metagen.model.chain.ONSET_LIMIT)
VALUE_RANGE = {"delta_b": (0.0, 0.5), "delta_c": (0.0, 0.5), "twist": (0.0, 1e3)}


def value_target(kind: str, flag: str, text: str) -> Target:
    """'0.10' or '0.10+-0.005' (also '0.10±0.005'); the default tolerance is 5 % of the
    value, at least 0.001 (or half the value, if smaller)."""
    shape = "a number VALUE or VALUE+-TOL, e.g. 0.10 or 0.10+-0.005"
    t = text.replace("±", "+-")
    value_text, _, tol_text = t.partition("+-")
    v = _float(flag, value_text, shape)
    lo, hi = VALUE_RANGE[kind]
    if not lo < v < hi:
        raise ParameterError(flag, text, f"a value in ({lo:g}, {hi:g})")
    tol = max(0.05 * v, min(0.001, 0.5 * v)) if not tol_text else _float(flag, tol_text, shape)
    if not 0.0 < tol < v:
        raise ParameterError(flag, text, f"a tolerance in (0, {v:g}), the value itself")
    return Target(kind, value=v, tol=tol)


def sign_target(text: str) -> Target:
    """'+@0.10', '-@0.02' or '0@0.06'."""
    shape = "SIGN@DELTA with SIGN one of +, -, 0 and DELTA in [0, 1), e.g. +@0.10"
    sign, at, delta = text.strip().partition("@")
    if sign not in SIGN_NAMES or not at:
        raise ParameterError("--gn-sign", text, shape)
    d = _float("--gn-sign", delta, shape)
    if not 0.0 <= d < 1.0:
        raise ParameterError("--gn-sign", text, shape)
    return Target("gn_sign", sign=SIGN_NAMES[sign], at=d)


def window_target(text: str) -> Target:
    """'0.08:0.12': G_n positive on that whole window."""
    shape = "LO:HI with 0 <= LO < HI < 1, e.g. 0.08:0.12"
    lo_text, colon, hi_text = text.partition(":")
    if not colon:
        raise ParameterError("--gn-positive", text, shape)
    lo, hi = _float("--gn-positive", lo_text, shape), _float("--gn-positive", hi_text, shape)
    if not 0.0 <= lo < hi < 1.0:
        raise ParameterError("--gn-positive", text, shape)
    return Target("gn_positive", lo=lo, hi=hi)


def check_targets(targets: list[Target]) -> None:
    """Targets that contradict themselves (exit 2), before any search."""
    if not targets:
        raise ParameterError(
            "targets",
            "none",
            "at least one of --delta-b, --delta-c, --gn-sign, --gn-positive, --twist",
        )
    by = {t.kind: t for t in targets if t.kind in ("delta_b", "delta_c")}
    if "delta_b" in by and "delta_c" in by:
        b, c = by["delta_b"], by["delta_c"]
        if b.value - b.tol >= c.value + c.tol:
            raise ParameterError(
                "--delta-b",
                b.value,
                f"a value below --delta-c = {c.value:g}: contact comes after buckling",
            )
    signs: dict[float, int] = {}
    for t in targets:
        if t.kind == "gn_sign":
            if signs.get(t.at, t.sign) != t.sign:
                raise ParameterError(
                    "--gn-sign", f"{SIGN_TEXT[t.sign]}@{t.at:g}", "one sign per pre-compression"
                )
            signs[t.at] = t.sign
    for t in targets:
        if t.kind == "gn_positive":
            for at, s in signs.items():
                if t.lo <= at <= t.hi and s != 1:
                    raise ParameterError(
                        "--gn-sign",
                        f"{SIGN_TEXT[s]}@{at:g}",
                        f"a sign consistent with --gn-positive {t.lo:g}:{t.hi:g} (+ there)",
                    )


# --------------------------------------------------------------------------- the space
@dataclass(frozen=True)
class Space:
    """The free variables with their bounds, and every other design field fixed."""

    free: tuple[str, ...]
    bounds: dict
    fixed: dict = field(default_factory=dict)  # the fields evaluate() takes, fixed
    extra: dict = field(default_factory=dict)  # other Design fields (tolerance, clamps)

    def __post_init__(self):
        if not self.free:
            raise ParameterError("--free", "", "at least one of " + ", ".join(FREE_NAMES))
        for name in self.free:
            if name not in FREE_NAMES:
                raise ParameterError("--free", name, "names among " + ", ".join(FREE_NAMES))
            lo, hi = self.bounds[name]
            if not lo < hi:
                raise ParameterError(f"bounds of {name}", (lo, hi), "LO < HI")

    def sample(self, n: int, rng: np.random.Generator) -> dict:
        from .sobol import sobol

        return self._scale(sobol(n, len(self.free), rng))

    def _scale(self, u: np.ndarray) -> dict:
        out = {}
        for j, name in enumerate(self.free):
            lo, hi = self.bounds[name]
            v = lo + (hi - lo) * u[:, j]
            out[name] = np.clip(np.round(v), lo, hi).astype(int) if name in INTEGER else v
        return out

    def grid(self, limit: int) -> dict | None:
        """Every candidate, where the free variables are all integers with at most ``limit``
        combinations (``--free layers`` has a handful: sampling them thousands of times
        screens the same few designs over and over); None otherwise."""
        if not all(name in INTEGER for name in self.free):
            return None
        ranges = [
            np.arange(math.ceil(lo), math.floor(hi) + 1)
            for lo, hi in map(self.bounds.get, self.free)
        ]
        if not 0 < math.prod(len(r) for r in ranges) <= limit:
            return None
        mesh = np.meshgrid(*ranges, indexing="ij")
        return {name: m.ravel() for name, m in zip(self.free, mesh, strict=True)}

    def around(self, centres: dict, n_each: int, scale: float, rng) -> dict:
        """Gaussian perturbations of each centre, ``scale`` of each range, clipped."""
        k = len(next(iter(centres.values())))
        out = {}
        for name in self.free:
            lo, hi = self.bounds[name]
            c = np.repeat(np.asarray(centres[name], dtype=float), n_each)
            step = scale * (hi - lo)
            if name in INTEGER:
                v = np.round(c + rng.normal(0.0, max(step, 0.6), k * n_each))
                out[name] = np.clip(v, lo, hi).astype(int)
            else:
                out[name] = np.clip(c + rng.normal(0.0, step, k * n_each), lo, hi)
        return out

    def candidates(self, free_values: dict) -> dict:
        """Keyword arrays for :func:`metagen.search.screen.evaluate`."""
        n = len(next(iter(free_values.values())))
        kw = {k: np.full(n, v) for k, v in self.fixed.items() if k not in self.free}
        kw.update(free_values)
        kw["clamps"] = self.extra.get("clamps", True)
        return kw


# --------------------------------------------------------------------------- margins
def _value_margin(pred, t: Target):
    with np.errstate(invalid="ignore"):
        m = 1.0 - np.abs(np.asarray(pred, dtype=float) - t.value) / t.tol
    return np.where(np.isfinite(m), m, -50.0)


OFFSETS = np.concatenate([np.arange(1, 40) * 0.0005, np.arange(4, 21) * 0.005])  # to 0.1


def _sign_margin(sign_at, t: Target, n: int) -> np.ndarray:
    """How far the asked sign holds around the asked pre-compression (margin > 0, 1 at
    ROBUST), or how far away it is (< 0, -1 a ROBUST), from ``sign_at(delta) -> (n,)``."""
    if t.kind == "gn_sign":
        good_here = sign_at(t.at) == t.sign
        held = np.full(n, np.inf)  # distance to the first break, either side
        near = np.full(n, np.inf)  # distance to the nearest point with the asked sign
        for h in OFFSETS:
            for d in (t.at - h, t.at + h):
                if d < 0.0:
                    continue
                ok = sign_at(d) == t.sign
                held = np.where(good_here & ~ok & (held == np.inf), h, held)
                near = np.where(~good_here & ok & (near == np.inf), h, near)
        return np.where(
            good_here,
            np.minimum(held, ROBUST) / ROBUST,
            -np.minimum(near, 0.2) / ROBUST,
        )
    # a positive window: every point inside positive, then how far it extends beyond
    step = 0.0005
    inside = np.arange(t.lo, t.hi + 0.5 * step, step)
    missing = np.zeros(n)
    for d in inside:
        missing += sign_at(d) != 1
    ext = np.full(n, ROBUST)
    for side, sgn in ((t.lo, -1.0), (t.hi, 1.0)):
        for h in OFFSETS[OFFSETS <= ROBUST][::-1]:
            d = side + sgn * h
            if d >= 0.0:
                ext = np.where(sign_at(d) != 1, np.minimum(ext, h - step), ext)
    return np.where(missing == 0, np.maximum(ext, 0.0) / ROBUST, -10.0 * missing / len(inside))


def screen_margins(res, targets: list[Target]) -> np.ndarray:
    """(N, targets) margins of the screen's answers."""
    from .screen import gn_sign_at

    cols = []
    for t in targets:
        if t.kind in ("delta_b", "delta_c"):
            cols.append(_value_margin(getattr(res, t.kind), t))
        elif t.kind == "twist":
            cols.append(_value_margin(res.twist_coefficient, t))
        else:
            cols.append(_sign_margin(lambda d: gn_sign_at(res, d), t, len(res)))
    return np.stack(cols, axis=1)


def _feasible(res, limit: float) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        thick = res.thinnest_mm >= limit
    return res.printable & res.model_ok & thick & (res.layers <= 200)


def _scores(res, targets, limit):
    m = screen_margins(res, targets)
    score = m.min(axis=1) - WARNING_COST * res.warning - EXTRAPOLATION_COST * res.extrapolation
    return np.where(_feasible(res, limit), score, -np.inf), m


def _screen_search(targets, space, printer, limit, rng, n0=2048, rounds=3, elites=24, each=40):
    """Sobol, then Gaussian refinement: (the batch of every candidate, their scores)."""
    from .screen import evaluate

    batches, scores = [], []

    def run(values):
        res = evaluate(**space.candidates(values), printer=printer)
        s, _ = _scores(res, targets, limit)
        batches.append(res)
        scores.append(s)

    every = space.grid(n0)
    if every is not None:  # a finite space no larger than the first sample: all of it, once
        run(every)
        return batches, np.concatenate(scores)
    run(space.sample(n0, rng))
    for r in range(rounds):
        allv = {k: np.concatenate([getattr(b, k) for b in batches]) for k in space.free}
        alls = np.concatenate(scores)
        best = np.argsort(-alls)[:elites]
        best = best[np.isfinite(alls[best])]
        if not len(best):
            break
        run(space.around({k: v[best] for k, v in allv.items()}, each, 0.06 / 2**r, rng))
    return batches, np.concatenate(scores)


def _concat(batches) -> dict:
    from dataclasses import fields as dfields

    names = [f.name for f in dfields(batches[0])]
    return {k: np.concatenate([getattr(b, k) for b in batches]) for k in names}


# --------------------------------------------------------------------------- confirming
def _design_of(space: Space, row: dict) -> Design | None:
    kw = {**space.extra, **space.fixed}
    for name in FREE_NAMES:
        if name in space.free:
            v = row[name]
            kw[name] = int(v) if name in INTEGER else round(float(v), DIGITS[name])
    try:
        return Design(**kw)
    except ParameterError:
        return None


def forward(
    design: Design, targets: list[Target], params=None, sweep: bool = True
) -> tuple[dict, dict]:
    """The spring model's prediction of a design (``metagen predict``'s sweep plus the
    targets' pre-compressions) and each target's margin from it. ``sweep = False`` where
    no target is a G_n sign: the torsions at the sweep's pre-compressions are skipped (the
    margins are the same, the prediction's G_n curve holds delta = 0 only), for the
    candidates a search ranks but may not show (:func:`_complete` fills the sweep in)."""
    from ..model import params_from_design, predict
    from ..model.predict import DEFAULT_DELTAS, ZERO_THRESHOLD

    p = params if params is not None else params_from_design(design)
    extra = [d for t in targets for d in t.deltas() if 0.0 <= d < 1.0]
    if not sweep and not extra:
        deltas = np.zeros(1)
    else:
        deltas = np.unique(np.round(np.concatenate([DEFAULT_DELTAS, extra]), 10))
    pr = predict(p, deltas)
    out = pr.to_dict()
    gn = {round(float(d), 10): g for d, g in zip(pr.deltas, pr.G_n_over_Y, strict=True)}

    def sign_at(d):
        g = gn.get(round(float(d), 10), np.nan)
        if not math.isfinite(g):
            return np.array([9])  # no value: never the asked sign
        return np.array([0 if abs(g) < ZERO_THRESHOLD else (1 if g > 0 else -1)])

    margins = {}
    for t in targets:
        if t.kind in ("delta_b", "delta_c", "twist"):
            key = "twist_coefficient" if t.kind == "twist" else t.kind
            v = out[key]
            m = float(_value_margin(np.nan if v is None else v, t))
            margins[t.key] = {"predicted": v, "margin": m, "met": m >= 0.0}
            if v is None:
                margins[t.key]["reason"] = out["reasons"].get(key, "the model gives no value")
        else:
            m = float(_sign_margin_forward(sign_at, t, deltas))
            here = (
                SIGN_TEXT.get(int(sign_at(t.at)[0]), "none")
                if t.kind == "gn_sign"
                else "+"
                if m >= 0
                else "not + throughout"
            )
            margins[t.key] = {"predicted": here, "margin": m, "met": m >= 0.0}
    return out, margins


def _sign_margin_forward(sign_at, t: Target, deltas: np.ndarray) -> float:
    """The sign margin on the sweep's own points (grid 0.005 plus those of
    :meth:`Target.deltas`): conservative, a break is taken one grid step nearer."""
    grid = 0.5 * ROBUST
    if t.kind == "gn_sign":
        if int(sign_at(t.at)[0]) != t.sign:
            far = [abs(d - t.at) for d in deltas if int(sign_at(d)[0]) == t.sign]
            return -min(min(far, default=0.2), 0.2) / ROBUST
        breaks = [abs(d - t.at) for d in deltas if int(sign_at(d)[0]) != t.sign]
        held = min(min(breaks, default=ROBUST + grid) - grid, ROBUST)
        return max(held, 0.0) / ROBUST
    inside = [d for d in deltas if t.lo - 1e-12 <= d <= t.hi + 1e-12]
    bad = [d for d in inside if int(sign_at(d)[0]) != 1]
    if bad:
        return -10.0 * len(bad) / max(len(inside), 1)
    outside = [d for d in deltas if (t.lo - ROBUST <= d < t.lo) or (t.hi < d <= t.hi + ROBUST)]
    breaks = [min(abs(d - t.lo), abs(d - t.hi)) for d in outside if int(sign_at(d)[0]) != 1]
    held = min(min(breaks, default=ROBUST + grid) - grid, ROBUST)
    return max(held, 0.0) / ROBUST


def _printability(design: Design, printer: PrinterProfile, limit: float) -> dict:
    from ..design import check_fits
    from ..part.printability import ligament_findings

    errors, warnings, found = ligament_findings(design, printer)
    try:
        check_fits(design, printer)
    except ParameterError as exc:
        errors.append(str(exc))
    if found["thinnest_mm"] < limit and limit > printer.ligament_error:
        errors.append(
            f"the thinnest feature is {found['thinnest_mm']:.3f} mm, below --min-ligament "
            f"{limit:g} mm"
        )
    return {
        "printer": printer.name,
        "errors": errors,
        "warnings": warnings,
        "thinnest_mm": found["thinnest_mm"],
        "ligaments": found,
    }


def _verdict(margins: dict, targets: list[Target], pr: dict, far: bool, warns: list) -> str:
    missed = [t for t in targets if not margins[t.key]["met"]]
    if missed:
        parts = []
        for t in missed:
            got = margins[t.key]["predicted"]
            got = "none" if got is None else (f"{got:.4g}" if isinstance(got, float) else got)
            parts.append(f"{t.label} (model: {got})")
        text = "misses " + "; ".join(parts)
    else:
        worst = min(margins.values(), key=lambda m: m["margin"])["margin"]
        text = f"meets every target (smallest margin {worst:.2f})"
    if warns:
        text += f"; {len(warns)} printer warning{'s' if len(warns) > 1 else ''}"
    if far:
        text += "; outside the FE data the surrogate was fitted on (an extrapolation)"
    return text


def _entry(design, targets, printer, limit, screen_row, calibrated=True) -> dict | None:
    from ..model.band import onset_band

    pa = _printability(design, printer, limit)
    if pa["errors"]:
        return None
    from ..model import params_from_design

    try:
        p = params_from_design(design)  # the surrogate as conditioned now (a later round's)
        pr, margins = forward(design, targets, params=p, sweep=False)
    except MetagenError:
        return None
    far = list(p.source["extrapolation"])  # the mapping's own rows, computed once
    score = min(m["margin"] for m in margins.values())
    score -= WARNING_COST * bool(pa["warnings"]) + EXTRAPOLATION_COST * bool(far)
    entry = {
        "design": design.to_dict(),
        "prediction": pr,
        "uncertainty": onset_band(p),
        "margins": margins,
        "verdict": _verdict(margins, targets, pr, bool(far), pa["warnings"]),
        "meets_targets": all(m["met"] for m in margins.values()),
        "score": score,
        "printability": pa,
        "extrapolation": far,
        "screen": {k: screen_row[k] for k in ("delta_b", "delta_c")},
    }
    if not any(0.0 <= d < 1.0 for t in targets for d in t.deltas()):
        entry["_sweep"] = p  # ranked on the onsets; the G_n sweep when it is shown
    if calibrated:
        entry["calibrated"] = _calibrated(design, targets)
    return entry


def _calibrated(design: Design, targets: list[Target]) -> dict:
    """The same design re-predicted with FE-calibrated constants where the cache has them."""
    from ..calibration import params_for

    try:
        p, info = params_for(design, "auto")
    except MetagenError as exc:
        return {"used": None, "reason": str(exc)}
    if info.get("used") != "fe-anchored":
        return {
            "used": None,
            "reason": "no FE calibration of this design is cached: `metagen calibrate` with "
            "its parameters gives one, and a rerun then shows both answers",
        }
    pr, margins = forward(design, targets, params=p)
    return {"used": "fe-anchored", "prediction": pr, "margins": margins}


# --------------------------------------------------------------------------- the search
def search(
    targets: list[Target],
    space: Space,
    printer: PrinterProfile | None = None,
    *,
    min_ligament: float | None = None,
    top: int = 3,
    seed: int = 0,
    confirm: int = 10,
    explain: bool = True,
    verify: str = "fe",
    verify_top: int = 3,
    scheduler: str | None = None,
) -> dict:
    """The best designs for ``targets`` (see the module docstring): the stable JSON of
    ``metagen design``. ``verify``: "fe" (the default) calibrates the best ``max(verify_top,
    top)`` distinct candidates by FE (:mod:`metagen.search.verify`) and only their
    fe-anchored predictions decide; "none" answers from the cheap tier alone, labelled
    unverified, and never with a design outside the FE data."""
    if verify not in VERIFY:
        raise ParameterError("--verify", verify, "one of " + ", ".join(VERIFY))
    t0 = time.perf_counter()
    check_targets(targets)
    printer = printer or PrinterProfile()
    limit = max(printer.ligament_error, min_ligament or 0.0)
    rng = np.random.default_rng(seed)
    entries, evaluated = _propose(targets, space, printer, limit, rng, confirm)
    fe_seconds, fe_binding, rounds = None, None, 0
    if verify == "fe":
        from ..model import surrogate
        from . import verify as fe_verify

        n, pool, fe_seconds = max(verify_top, top), [], 0.0
        batch = entries[:n]
        while True:  # verify; where none meets, condition the surrogate on FE and go again
            rounds += 1
            fe_seconds += fe_verify.verify(batch, targets, scheduler=scheduler)
            for e in batch:
                _as_verified(e, targets)
            pool += batch
            if any(e["meets_targets"] for e in pool) or rounds >= VERIFY_ROUNDS:
                break
            points = fe_verify.fe_points([Design(**e["design"]) for e in pool if e["verified"]])
            if not points:
                break
            with surrogate.conditioned(points):
                more, k = _propose(targets, space, printer, limit, rng, confirm)
            evaluated += k
            known = [e["design"] for e in pool]
            batch = [e for e in more if e["design"] not in known][:n]
            if not batch:
                break
        for e in entries:
            e.setdefault("verified", False)
        pool.sort(key=_rank)
        met = [e for e in pool if e["meets_targets"]]
        shown = met[:top] if met else pool[:1]
        if not met and any(e["cheap_tier"]["meets_targets"] for e in pool):
            fe_binding = {
                "constraint": "fe",
                "text": f"{sum(e['cheap_tier']['meets_targets'] for e in pool)} of the "
                f"{len(pool)} candidates verified meet the targets in the cheap tier but none "
                "under its FE calibration; the nearest verified design "
                + (shown[0]["verdict"] if shown else "is none")
                + "; widen the tolerances or free more variables",
            }
    else:
        for e in entries:
            e["verified"] = False
        inside = [e for e in entries if not e["extrapolation"]]
        met = [e for e in inside if e["meets_targets"]]
        shown = met[:top] if met else inside[:1]
        for e in shown:
            e["calibrated"] = _calibrated(Design(**e["design"]), targets)
    for e in shown:
        _complete(e, targets)
    out = {
        "designs": shown,
        "targets": [t.to_dict() for t in targets],
        "reachable": bool(met),
        "candidates_evaluated": evaluated,
        "confirmed_by_spring_model": len(entries),
        "search": {
            "free": list(space.free),
            "bounds": {k: list(space.bounds[k]) for k in space.free},
            "fixed": {k: v for k, v in space.fixed.items() if k not in space.free},
            "printer": printer.name,
            "ligament_limit_mm": limit,
            "tiers": "the analytic screen (the surrogate's constants) proposes; the spring "
            "model (chain method, the surrogate's constants) confirms; "
            + (
                f"the FE tier verifies the best {max(verify_top, top)} ({fe_verify.LEVEL} mesh, "
                "fe-anchored constants through the spring model) and only it decides"
                if verify == "fe"
                else "unverified: no FE (--verify none); designs outside the FE data are "
                "not returned"
            ),
            "seed": seed,
            "verify": verify,
            "fe_seconds": fe_seconds,
            "fe_rounds": rounds,
        },
        "verified": verify == "fe",
        "binding": fe_binding,
    }
    if not met and explain and fe_binding is None:
        out["binding"] = _binding(targets, space, printer, limit, rng, shown)
        out["candidates_evaluated"] += out["binding"].pop("evaluated")
    out["seconds"] = time.perf_counter() - t0
    cheap = out["seconds"] - (fe_seconds or 0.0)  # the FE verification is not per candidate
    out["seconds_per_candidate"] = cheap / max(out["candidates_evaluated"], 1)
    return out


def _complete(e: dict, targets: list[Target]) -> None:
    """A shown entry's prediction with ``metagen predict``'s whole G_n sweep (a ranked
    entry's holds the onsets alone; the margins and the verdict do not change)."""
    p = e.pop("_sweep", None)
    if p is not None:  # the constants it was ranked with, whatever surrogate made them
        e["prediction"] = forward(Design(**e["design"]), targets, params=p)[0]


VERIFY = ("fe", "none")
# where no verified candidate meets the targets, the surrogate is conditioned on the FE
# calibrations just made and the search proposes again, once: the FE tier's answers correct
# the cheap tier exactly where the search went
VERIFY_ROUNDS = 2


def _rank(e: dict):
    """Met first; then by margin, to a tenth (margins near 1 are equally good); then the
    thicker thinnest feature, which a print error moves the onsets least for."""
    return (not e["meets_targets"], -round(e["score"], 1), -e["printability"]["thinnest_mm"])


def _propose(targets, space, printer, limit, rng, confirm):
    """The screen's best ``confirm`` distinct candidates, confirmed by the spring model,
    ranked (:func:`_rank`); and how many candidates the screen evaluated."""
    batches, scores = _screen_search(targets, space, printer, limit, rng)
    allr = _concat(batches)
    entries, seen = [], set()
    for i in np.argsort(-scores):
        if not np.isfinite(scores[i]) or len(seen) >= confirm:
            break
        row = {k: allr[k][i] for k in allr}
        design = _design_of(space, row)
        if design is None:
            continue
        key = tuple(
            (getattr(design, k) - space.bounds[k][0]) / (space.bounds[k][1] - space.bounds[k][0])
            for k in space.free
        )
        if any(max(abs(x - y) for x, y in zip(key, o, strict=True)) < DISTINCT for o in seen):
            continue  # a near-copy of one already confirmed: show the user alternatives
        seen.add(key)
        screen_row = {
            k: (float(row[k]) if math.isfinite(row[k]) else None) for k in ("delta_b", "delta_c")
        }
        e = _entry(design, targets, printer, limit, screen_row, calibrated=False)
        if e is not None:
            entries.append(e)
    entries.sort(key=_rank)
    return entries, int(scores.size)


def _as_verified(e: dict, targets) -> None:
    """An entry judged by its FE verification: the cheap tier's judgement kept under
    ``cheap_tier``, ``meets_targets``, ``margins``, ``score`` and ``verdict`` the FE's."""
    e["cheap_tier"] = {
        "meets_targets": e["meets_targets"],
        "margins": e["margins"],
        "score": e["score"],
        "verdict": e["verdict"],
    }
    fe = e["fe"]
    if not e["verified"]:
        e["meets_targets"], e["score"] = False, -math.inf
        e["verdict"] = "not verified: the FE tier could not calibrate it (" + fe["error"] + ")"
        e["calibrated"] = {"used": None, "reason": fe["error"]}
        return
    e["meets_targets"], e["margins"] = fe["meets_targets"], fe["margins"]
    e["score"] = fe["score"] - WARNING_COST * bool(e["printability"]["warnings"])
    verdict = _verdict(
        fe["margins"], targets, fe["prediction"], False, e["printability"]["warnings"]
    )
    e["verdict"] = (
        verdict.replace("(model:", "(fe-anchored:") + f"; FE-verified ({fe['level']} mesh)"
    )
    e["calibrated"] = {
        "used": "fe-anchored",
        "level": fe["level"],
        "prediction": fe["prediction"],
        "margins": fe["margins"],
    }


def _binding(targets, space, printer, limit, rng, nearest) -> dict:
    """Which constraint keeps the targets out of reach: the printer's ligament limit, the
    free variables' bounds, or the model itself."""
    evaluated = 0
    labels = ", ".join(t.label for t in targets)
    relaxed = PrinterProfile(
        name=printer.name,
        build_volume=printer.build_volume,
        layer_height=printer.layer_height,
        ligament_error=TOUCH_GAP_MM,
        ligament_warning=max(TOUCH_GAP_MM, printer.ligament_warning),
    )
    batches, scores = _screen_search(targets, space, relaxed, TOUCH_GAP_MM, rng, n0=1024)
    evaluated += scores.size
    best = int(np.argmax(scores))
    if np.isfinite(scores[best]) and scores[best] + WARNING_COST + EXTRAPOLATION_COST >= 0:
        r = _concat(batches)
        at = {k: float(r[k][best]) for k in space.free}
        text = (
            f"{labels} needs a thinnest ligament of {r['thinnest_mm'][best]:.3g} mm ("
            + ", ".join(f"{k} = {v:.4g}" for k, v in at.items())
            + f"), below the printer's {limit:g} mm"
        )
        return {"constraint": "ligament", "text": text, "evaluated": evaluated}
    wide = Space(space.free, {k: WIDE_BOUNDS[k] for k in space.free}, space.fixed, space.extra)
    batches, scores = _screen_search(targets, wide, printer, limit, rng, n0=1024)
    evaluated += scores.size
    best = int(np.argmax(scores))
    if np.isfinite(scores[best]) and scores[best] + WARNING_COST + EXTRAPOLATION_COST >= 0:
        r = _concat(batches)
        outside = [
            f"{k} = {r[k][best]:.4g} (searched {space.bounds[k][0]:g}..{space.bounds[k][1]:g})"
            for k in space.free
            if not space.bounds[k][0] <= r[k][best] <= space.bounds[k][1]
        ]
        text = f"{labels} needs " + ", ".join(outside) + ": outside the searched bounds"
        return {"constraint": "bounds", "text": text, "evaluated": evaluated}
    near = ""
    if nearest:
        d = nearest[0]["design"]
        at_bound = [
            f"{k} at its bound {d[k]:g}"
            for k in space.free
            if min(abs(d[k] - space.bounds[k][0]), abs(d[k] - space.bounds[k][1]))
            <= 0.01 * (space.bounds[k][1] - space.bounds[k][0])
        ]
        near = f"; the nearest design {nearest[0]['verdict']}" + (
            f" ({', '.join(at_bound)})" if at_bound else ""
        )
    text = (
        f"no printable design with free {', '.join(space.free)} reaches {labels} in the model"
        f"{near}; free more variables (--free a,b,c,pitch_z,layers)"
    )
    return {"constraint": "model", "text": text, "evaluated": evaluated}
