"""The spring-network model's constants and how they follow from a design.

The paper's model (Ghorbani et al., "Modeling"): one column of l vertical beams of rest length
a0 in series, beam i tilted by theta_i and strained by e_i, with energy

    E = k_b sum th_i^2 + 1/2 k a0^2 sum e_i^2 + k r^2 sum (|th_i| - th_c)^2 H(|th_i| - th_c)

and theta_c = pi/2 - 2 alpha. n columns make the cylinder. SI units inside the model (m, N,
N m, Pa); lengths come from the design in mm and are converted here, once.

The mapping from a design to (k, k_b, r, alpha) is calibrated so the paper's design returns the
paper's constants exactly; for other designs each constant scales with the geometric quantity
that controls it (see :func:`params_from_design` and docs/model.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from ..design import Design
from ..errors import ParameterError
from ..part.contour import curvature, hinge_gaps, lobe_tip, s_of_u

MM = 1e-3
MAX_MODEL_LAYERS = 200  # beams per column the model is solved and tested for (0.15 s at 200)
BUILD_PREDICTS_UP_TO = MAX_MODEL_LAYERS  # metagen build runs the model up to this many layers
PAPER_K = 1331.0  # N/m, from the paper's pre-buckling compression
PAPER_KB = 8.4e-4  # N m, calibrated to delta_b = 0.012
PAPER_ALPHA = 0.54  # rad
PAPER_R_MM = 4.7  # mm, the arms' distance from the beam's ends (= c in the paper)
PAPER_Y = 3.63e6  # Pa, Elastic resin (bulk compression test)

# The constants the model accepts, SI: {name: (lo, hi, unit)}, both ends included. Many
# orders of magnitude around the paper's (k 1331 N/m, k_b 8.4e-4 N m, r 4.7 mm, Y 3.63 MPa):
# far beyond any printable resin or rubber, but well inside double precision, so that no
# product of them over- or underflows (a denormal k divided by zero; an arm of 1e150 mm
# overflowed the Hessian). The names are ModelParams' fields; a CLI shows them in its units.
MODEL_LIMITS = {
    "k": (1e-6, 1e12, "N/m"),
    "kb": (1e-18, 1e9, "N m"),
    "alpha": (1e-6, math.pi / 4 - 1e-6, "rad"),
    "r": (1e-9, 10.0, "m"),
    "youngs": (1e2, 1e13, "Pa"),
}
# What sets the solver's difficulty is dimensionless: the energy over k a0^2 depends on the
# constants only through these groups (and theta_c = pi/2 - 2 alpha, bounded through alpha).
# {name: (lo, hi, formula, the constants that move it)}. Beyond 2 k_b/(k a0^2) ~ 1e3 (hinges
# far stiffer than the beams are long: no porous column) or r ~ 3 a0 (arms beyond the beam)
# the sheared column loses stability at nearly every step, and each loss costs a descent:
# at the bounds a prediction takes ~3 s, and says where it did not converge.
DIMENSIONLESS_LIMITS = {
    "bending_ratio": (1e-16, 1e4, "2 k_b / (k a0^2)", ("kb", "k")),
    "arm_ratio": (0.0, 25.0, "k r^2 / (k a0^2) = (r / a0)^2", ("r",)),
}


def _number(name, value, unit):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok:
        raise ParameterError(name, value, f"a finite number, in {unit}")


def _positive(name, value, unit, allow_zero=False):
    _number(name, value, unit)
    if value < 0 or (value == 0 and not allow_zero):
        raise ParameterError(
            name, value, f"a finite number {'>= 0' if allow_zero else '> 0'} {unit}"
        )


def _within(name, value):
    """A model constant inside :data:`MODEL_LIMITS` (ParameterError naming the field)."""
    lo, hi, unit = MODEL_LIMITS[name]
    _number(name, value, unit)
    if not lo <= value <= hi:
        raise ParameterError(
            name,
            value,
            f"a value in [{lo:.3g}, {hi:.3g}] {unit}",
            "That range is the model's (metagen.model.params.MODEL_LIMITS): many orders of "
            "magnitude around the paper's constants.",
        )


@dataclass(frozen=True)
class ModelParams:
    """Constants of one column network (SI units). ``source`` says where each came from."""

    n: int = 8
    l: int = 4
    a0: float = 10.025 * MM
    r_outer: float = 12.5 * MM
    r_inner: float = 7.5 * MM
    k: float = PAPER_K
    kb: float = PAPER_KB
    alpha: float = PAPER_ALPHA
    r: float = PAPER_R_MM * MM
    youngs: float = PAPER_Y
    source: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        for name in ("n", "l"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ParameterError(name, v, "a positive integer")
        if self.l > MAX_MODEL_LAYERS:
            raise ParameterError(
                "layers",
                self.l,
                f"at most {MAX_MODEL_LAYERS} for the model",
                f"The model is solved and tested up to {MAX_MODEL_LAYERS} beams per column.",
            )
        _positive("a0", self.a0, "m")
        if not (0.0 < self.r_inner < self.r_outer):
            raise ParameterError("r_inner", self.r_inner, f"a radius in (0, {self.r_outer})")
        a = self.alpha
        if isinstance(a, (int, float)) and not isinstance(a, bool) and not 0 < a < math.pi / 4:
            raise ParameterError(
                "alpha",
                a,
                "an angle in (0, pi/4) rad, so that theta_c = pi/2 - 2 alpha lies in (0, pi/2)",
            )
        for name in ("k", "kb", "alpha", "r", "youngs"):
            _within(name, getattr(self, name))
        self._check_groups()

    def _check_groups(self):
        """The dimensionless groups inside :data:`DIMENSIONLESS_LIMITS`; the error names the
        constant to change (the one the user set, where one was set)."""
        groups = {"bending_ratio": self.bending_ratio, "arm_ratio": (self.r / self.a0) ** 2}
        for key, value in groups.items():
            lo, hi, formula, movers = DIMENSIONLESS_LIMITS[key]
            if lo <= value <= hi:
                continue
            set_by_user = [m for m in movers if self.source.get(m) == "override"]
            name = (set_by_user or list(movers))[0]
            others = " or ".join(m for m in movers if m != name)
            err = ParameterError(
                name,
                getattr(self, name),
                f"a value that keeps {formula} in [{lo:.3g}, {hi:.3g}] (here {value:.3g}, "
                f"with a0 = {self.a0 * 1e3:.4g} mm)",
                f"Change {name}{' (or ' + others + ')' if others else ''}: beyond that range "
                "the column's equilibria are out of the solver's reach in double precision.",
            )
            err.group = key  # which dimensionless group, for the mapping's message
            raise err

    @property
    def theta_c(self) -> float:
        """Contact tilt pi/2 - 2 alpha (rad)."""
        return 0.5 * math.pi - 2.0 * self.alpha

    @property
    def kc(self) -> float:
        """Contact stiffness k r^2 (N m)."""
        return self.k * self.r * self.r

    @property
    def h0(self) -> float:
        return self.l * self.a0

    @property
    def mean_radius(self) -> float:
        return 0.5 * (self.r_outer + self.r_inner)

    @property
    def J(self) -> float:
        """Polar second moment of the shell, pi/2 (R_out^4 - R_in^4), m^4."""
        return 0.5 * math.pi * (self.r_outer**4 - self.r_inner**4)

    @property
    def area(self) -> float:
        """The shell's cross-section pi (R_out^2 - R_in^2), m^2 (for sigma = F / area)."""
        return math.pi * (self.r_outer**2 - self.r_inner**2)

    @property
    def bending_ratio(self) -> float:
        """2 k_b / (k a0^2): the small-tilt buckling strain delta_b(1 - delta_b)."""
        return 2.0 * self.kb / (self.k * self.a0 * self.a0)

    def with_overrides(self, **kw) -> ModelParams:
        """Replace constants (SI), recording them as user overrides."""
        kw = {k: v for k, v in kw.items() if v is not None}
        src = dict(self.source)
        src.update({k: "override" for k in kw})
        return replace(self, source=src, **kw)


# --------------------------------------------------------------------------- the mapping
CHUNK = 96  # designs per block of the compliance grid (121 x 161 points each)


def _axial_compliance(design: Design) -> float:
    """Integral of dz / A(z) over one pitch of one column (1/mm): the column's axial
    compliance per unit Young's modulus. A(z) is the material of one sector (angle 2 pi/n)
    between the walls at height z: the integral over rho of rho times the sector's angle
    minus the pore's. Through the cone the pore's section at (rho, z) depends on z / rho
    only, so its angular width is tabulated once over zeta = z / rho and interpolated."""
    d = design
    one = [np.array([v], dtype=float) for v in (d.a, d.b, d.c, d.pores, d.r_outer, d.r_inner)]
    return float(compliance_rows(*one, np.array([d.pitch_z], dtype=float))[0])


def _hinge_bending(design: Design) -> float:
    """Integral over the wall of w_h(rho)^3 (mm^4) divided by the pitch (mm): the hinge
    ligaments' bending stiffness per unit Young's modulus (I = t w^3 / 12, hinge length ~
    pitch). w_h scales with the radius for the vertical beams (one apex per ring)."""
    w_out = hinge_gaps(
        design.a, design.b, design.c, design.pores, design.r_outer, design.pitch_z, design.r_outer
    )[0]
    return bending_measure(w_out, design.r_outer, design.r_inner, design.pitch_z)


def _notch_hinge(design: Design) -> float:
    """A notch (flexure) hinge's rotational stiffness per unit Young's modulus, up to a
    constant: t^2.5 / sqrt(R_n) (Paros and Weisbord) for the vertical beam's hinge of width t
    at the outer surface and notch radius R_n (the contour's radius of curvature at the
    lobe's tip), both scaling with the radius across the wall, whose depth integral gives
    (r_o^3 - r_i^3) / (3 r_o^2)."""
    t = hinge_gaps(
        design.a, design.b, design.c, design.pores, design.r_outer, design.pitch_z, design.r_outer
    )[0]
    u = lobe_tip(design.a, design.b, design.c)
    return float(notch_measure(t, u, design.a, design.b, design.c, design.r_outer, design.r_inner))


def _closing_ratio(design: Design) -> float:
    """How far the pore can close before its walls touch: the narrowest throat of the contour
    over its widest lobe, min s / max s."""
    return float(closing_rows(*(np.array([v]) for v in (design.a, design.b, design.c)))[0])


def compliance_rows(a, b, c, pores, r_outer, r_inner, pitch_z) -> np.ndarray:
    """The beams' axial compliance (:func:`_axial_compliance`) of N designs. The sampling
    grid depends on the pore count, the radii and the pitch only, so candidates sharing those
    share its angles and cosines, and each costs a few multiply-adds a grid point (the
    operations of :func:`metagen.part.contour.s_of_u`)."""
    out = np.empty(len(a))
    key = np.stack([pores, r_outer, r_inner, pitch_z], axis=1)
    groups, inverse = np.unique(key, axis=0, return_inverse=True)
    for gi, (n, R, ri, p) in enumerate(groups):
        members = np.flatnonzero(inverse.ravel() == gi)
        n = int(n)
        psi = np.linspace(-math.pi / n, math.pi / n, 121)[:, None]
        zeta = np.linspace(-0.5 * p / ri, 0.5 * p / ri, 161)[None, :]
        x = R * np.tan(psi)
        y = zeta * np.hypot(R, x)
        radius, u = np.hypot(x, y), np.arctan2(y, x)
        cos4, cos8 = np.cos(4.0 * u), np.cos(8.0 * u)
        rho = np.linspace(ri, R, 17)[:, None]
        z = np.linspace(-0.5 * p, 0.5 * p, 161)[None, :]
        # the sector's angle at (rho, z) is the tabulated one at zeta = z / rho: the linear
        # interpolation's indices and weights are the same for every member of the group
        t = (z / rho - zeta[0, 0]) / (zeta[0, 1] - zeta[0, 0])
        i0 = np.clip(np.floor(t).astype(np.intp), 0, zeta.shape[1] - 2)
        w = t - i0
        for lo in range(0, len(members), CHUNK):
            m = members[lo : lo + CHUNK]
            A, B, C = (v[m, None, None] for v in (a, b, c))
            inside = radius < C * ((1.0 - (A + B)) + A * cos4 + B * cos8)
            material = (~inside).mean(axis=1) * (2.0 * math.pi / n)
            ang = material[:, i0] * (1.0 - w) + material[:, i0 + 1] * w  # (members, rho, z)
            area = np.trapezoid(ang * rho, rho[:, 0], axis=1)
            out[m] = np.trapezoid(1.0 / np.maximum(area, 1e-9), z[0], axis=1)
    return out


def notch_measure(t, u, a, b, c, r_outer, r_inner):
    """The notch-hinge measure of :func:`_notch_hinge` from the outer vertical hinge's width
    ``t`` and the lobe's tip ``u`` (floats or arrays)."""
    curv = curvature(u, a, b, c)
    r_n = 1.0 / np.maximum(curv, 1e-12)
    ro, ri = r_outer, r_inner
    return t**2.5 / np.sqrt(r_n) * (ro**3 - ri**3) / (3.0 * ro * ro)


def closing_rows(a, b, c) -> np.ndarray:
    """The throat over the lobe (:func:`_closing_ratio`) of N designs."""
    u = np.linspace(0.0, math.pi / 4.0, 2001)[None, :]
    s = s_of_u(u, a[:, None], b[:, None], c[:, None])
    return s.min(axis=1) / s.max(axis=1)


def bending_measure(w_out, r_outer, r_inner, pitch_z):
    """The hinges' w^3 measure of :func:`_hinge_bending` from the outer vertical hinge's
    width (floats or arrays)."""
    return (w_out / r_outer) ** 3 * (r_outer**4 - r_inner**4) / 4.0 / pitch_z


_PAPER_GEOMETRY: dict = {}


@lru_cache(maxsize=1)
def _paper_design() -> Design:
    return Design()


SHAPE_FIELDS = ("a", "b", "c", "pores", "r_outer", "r_inner", "pitch_z")  # what maps to k, kb


def _paper_geometry() -> dict:
    if not _PAPER_GEOMETRY:
        d = Design()
        _PAPER_GEOMETRY.update(
            design=d,
            compliance=_axial_compliance(d),
            bending=_hinge_bending(d),
            notch=_notch_hinge(d),
            closing=_closing_ratio(d),
        )
    return _PAPER_GEOMETRY


CALIBRATION_TOLERANCE = {"pores": 0.0, "r_outer": 0.1, "r_inner": 0.1}  # relative, paper's


def extrapolation(design: Design) -> list[str]:
    """How this design departs from where the mapping was fitted: a, b, c and pitch_z
    outside :data:`MAPPING_FIT_RANGE` (the FE designs' spread), the pore count and radii
    beyond the stated tolerances of the paper's (all the fitted designs had the paper's).
    Layers and Y enter the model directly and are not extrapolations."""
    ref = _paper_design()
    far = []
    for key, (lo, hi) in MAPPING_FIT_RANGE.items():
        v = getattr(design, key)
        if not lo - 1e-12 <= v <= hi + 1e-12:
            far.append(f"{key} = {v:g} (fitted {lo:g} to {hi:g})")
    for key, tol in CALIBRATION_TOLERANCE.items():
        v, r = getattr(design, key), getattr(ref, key)
        if abs(v / r - 1.0) > tol + 1e-12:
            far.append(f"{key} = {v:g} (paper {r:g})")
    return far


# The fitted mapping. Each constant is the paper's times exp(sum beta_i x_i), x_i the design's
# geometric features relative to the paper's design (so the paper's design gets the paper's
# constants exactly): x_compliance = ln(C_paper / C) (the beams' axial compliance),
# x_bending = ln(B / B_paper) (the hinge ligaments' w^3 measure), x_closing = ln(q / q_paper)
# (the throat over the lobe), x_notch = ln(N / N_paper) (the notch-hinge measure t^2.5 /
# sqrt(R_n), :func:`_notch_hinge`), x_pitch = ln(pitch_z / 10.025 mm), x_a = a - a_paper (a
# clipped to the fitted range: the exponential is not extended beyond the data). The
# exponents are least squares, in logs, to the fe-anchored constants (the paper's constant x
# FE(design) / FE(paper's design)) of the 31 FE-calibrated designs of docs/fe_sweep.csv;
# `python docs/fit_mapping.py` refits them and prints MAPPING_LAWS and MAPPING_ERROR,
# measured on the 16 designs of docs/fe_sweep_holdout.csv, which the fit never saw (k_b's
# form was chosen among about a dozen candidates on the leave-one-out and held-out errors,
# so its held-out figure is slightly optimistic; its leave-one-out one agrees).
MAPPING_LAWS = {
    "k": {"compliance": 0.8477, "bending": 0.1297, "closing": 0.5737},
    "kb": {"notch": 0.951, "a": 2.049, "pitch": 2.3442},
    "theta_c": {"closing": 1.7518},
    "r": {"closing": -0.6292},
}
MAPPING_FIT_RANGE = {
    "a": (-0.28, -0.12),
    "b": (0.2, 0.34),
    "c": (4.3, 4.95),
    "pitch_z": (9.0, 11.5),
}
# Held-out error, as a factor: max(mapped / FE, FE / mapped) - 1, median and worst over the
# designs of docs/fe_sweep_holdout.csv (theta_c and r: the toothed ones, which have contact arms).
MAPPING_ERROR = {
    "k": {"median": 0.048, "max": 0.233, "designs": 16},
    "kb": {"median": 0.143, "max": 2.102, "designs": 16},
    "theta_c": {"median": 0.028, "max": 0.063, "designs": 7},
    "r": {"median": 0.033, "max": 0.091, "designs": 7},
}
MAPPING_LAW_TEXT = {
    "k": "fitted to FE: (1 / axial compliance)^0.85 x hinge bending^0.13 x (throat / lobe)^0.57",
    "kb": "fitted to FE: notch hinge (t^2.5 / sqrt(R_n))^0.95 x pitch^2.34 x "
    "exp(2.05 (a - a_paper))",
    "theta_c": "fitted to FE: (throat / lobe)^1.75",
    "r": "fitted to FE: c x (throat / lobe)^-0.63",
}


def mapping_features(design: Design) -> dict[str, float]:
    """The geometric features the fitted mapping uses, relative to the paper's design (all
    zero there)."""
    paper = _paper_geometry()
    lo, hi = MAPPING_FIT_RANGE["a"]
    return {
        "compliance": math.log(paper["compliance"] / _axial_compliance(design)),
        "bending": math.log(_hinge_bending(design) / paper["bending"]),
        "closing": math.log(_closing_ratio(design) / paper["closing"]),
        "a": min(max(design.a, lo), hi) - paper["design"].a,
        "notch": math.log(_notch_hinge(design) / paper["notch"]),
        "pitch": math.log(design.pitch_z / paper["design"].pitch_z),
    }


def mapped_ratios(features: dict) -> dict:
    """Each mapped constant over the paper's, from :func:`mapping_features` (floats, or
    arrays of them for :mod:`metagen.search.screen`)."""
    return {
        name: np.exp(sum(beta * features[x] for x, beta in law.items()))
        for name, law in MAPPING_LAWS.items()
    }


def mapped_constants(ratios: dict, c_mm, youngs) -> dict:
    """k, k_b, alpha and r (SI) from :func:`mapped_ratios` (floats or arrays)."""
    theta_c = (0.5 * math.pi - 2.0 * PAPER_ALPHA) * ratios["theta_c"]
    return {
        "k": PAPER_K * (youngs / PAPER_Y) * ratios["k"],
        "kb": PAPER_KB * (youngs / PAPER_Y) * ratios["kb"],
        "alpha": 0.5 * (0.5 * math.pi - np.minimum(theta_c, 0.5 * math.pi - 1e-3)),
        "r": c_mm * MM * ratios["r"],
    }


def params_from_design(design: Design, youngs: float | None = None) -> ModelParams:
    """The model for a design: n, l, a0 and the radii taken directly; k, k_b, r, alpha from
    the fitted mapping (:data:`MAPPING_LAWS`: power laws in the beams' axial compliance, the
    hinges' notch and bending measures, the pitch and the throat ratio, fitted to FE
    calibrations of 31 designs; held-out error in :data:`MAPPING_ERROR`). k and k_b scale
    with Y.

    Exact at the paper's design by construction; a design outside the fitted range is
    labelled an extrapolation by :func:`extrapolation`.
    """
    y = PAPER_Y if youngs is None else youngs
    _within("youngs", y)
    ref = _paper_design()
    mapped = any(getattr(design, f) != getattr(ref, f) for f in SHAPE_FIELDS)
    if mapped:
        ratios = mapped_ratios(mapping_features(design))
    else:
        ratios = dict.fromkeys(MAPPING_LAWS, 1.0)  # the calibration point itself: exact
    values = {k: float(v) for k, v in mapped_constants(ratios, design.c, y).items()}
    far = extrapolation(design)
    src = {
        "k": MAPPING_LAW_TEXT["k"] if mapped else "paper",
        "kb": MAPPING_LAW_TEXT["kb"] if mapped else "paper",
        "alpha": MAPPING_LAW_TEXT["theta_c"] if mapped else "paper",
        "r": MAPPING_LAW_TEXT["r"] if mapped else "paper",
        "youngs": "paper" if youngs is None else "override",
        "extrapolation": far,
    }
    if mapped:
        src["mapping_error"] = {
            name: f"within a factor {1 + e['median']:.2f} of FE (median), {1 + e['max']:.2f} "
            f"(worst) on {e['designs']} designs held out of the fit"
            for name, e in MAPPING_ERROR.items()
        }
    try:
        return ModelParams(
            n=design.pores,
            l=design.layers,
            a0=design.pitch_z * MM,
            r_outer=design.r_outer * MM,
            r_inner=design.r_inner * MM,
            youngs=y,
            source=src,
            **values,
        )
    except ParameterError as exc:
        raise _mapping_error(exc, values, y, youngs is not None) from exc


def _mapping_error(exc: ParameterError, values: dict, y: float, y_given: bool) -> ParameterError:
    """A mapped constant outside the model's range: say that the mapping put it there (and
    name Y where the user's Y alone moved k or k_b out: both scale with it)."""
    name = exc.name
    if name not in values:
        return exc
    lo, hi, unit = MODEL_LIMITS.get(name, (None, None, ""))
    at_paper_y = values[name] * PAPER_Y / y if name in ("k", "kb") else values[name]
    group = getattr(exc, "group", None)
    if y_given and group is None and lo is not None and lo <= at_paper_y <= hi:
        return ParameterError(
            "youngs",
            y,
            f"a Young's modulus for which the mapped {name} = {values[name]:.3g} {unit} stays "
            f"in [{lo:.3g}, {hi:.3g}] {unit} (k and k_b scale with Y)",
        )
    return ParameterError(
        name,
        values[name],
        f"{exc.expected}; the mapping from this design's geometry left the model's range",
        "The design is valid, but the model has no constants for it; set the constant by "
        "hand to use the model anyway.",
    )
