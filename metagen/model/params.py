"""The spring-network model's constants and how they follow from a design.

The paper's model (Ghorbani et al., "Modeling"): one column of l vertical beams of rest length
a0 in series, beam i tilted by theta_i and strained by e_i, with energy

    E = k_b sum th_i^2 + 1/2 k a0^2 sum e_i^2 + k r^2 sum (|th_i| - th_c)^2 H(|th_i| - th_c)

and theta_c = pi/2 - 2 alpha. n columns make the cylinder. SI units inside the model (m, N,
N m, Pa); lengths come from the design in mm and are converted here, once.

The mapping from a design to (k, k_b, r, alpha) returns the paper's constants exactly for the
paper's design; for other designs k and k_b scale by the surrogate's ratio to it (Gaussian
processes on FE data) and r and alpha by the contour's own contact geometry's (see
:func:`params_from_design` and docs/model.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from ..design import Design
from ..errors import ParameterError
from ..part.features import CONTACT, CONTACT_SAMPLES, Features, contact_rows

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
_PAPER_GEOMETRY: dict = {}


@lru_cache(maxsize=1)
def _paper_design() -> Design:
    return Design()


SHAPE_FIELDS = ("a", "b", "c", "pores", "r_outer", "r_inner", "pitch_z")  # what maps to k, kb


def _paper_geometry() -> dict:
    if not _PAPER_GEOMETRY:
        d = Design()
        f = Features.of(d)
        _PAPER_GEOMETRY.update(
            design=d,
            features=f,
            compliance=f.compliance,
            bending=f.bending,
            notch=f.notch,
            closing=f.closing,
            contact={
                k: float(v[0]) for k, v in contact_rows(d.a, d.b, d.c, d.pores, d.r_outer).items()
            },
        )
    return _PAPER_GEOMETRY


# the cheap tier's contact construction (CONTACT_SAMPLES moving-wall points) against the FE
# tier's (4000 points), on the 73 swept designs with a contact angle: theta_c within 2e-5 rad
# (relative: median 4e-6, worst 3e-4), the arm within 0.56 % (median 0.03 %); as log sds
CONTACT_SD_ABS_RAD = 2e-5
CONTACT_SD_REL = 2e-4
CONTACT_SD_ARM = 3.5e-3


def contact_sd(theta_c: np.ndarray) -> np.ndarray:
    """The log-ratio sd of the cheap tier's theta_c: its sampling of the contour."""
    return np.hypot(CONTACT_SD_REL, CONTACT_SD_ABS_RAD / np.asarray(theta_c, dtype=float))


CALIBRATION_TOLERANCE = {"r_outer": 0.1, "r_inner": 0.1}  # relative: the FE data's radii


def constant_rows(g: dict, f: dict) -> dict:
    """The mapped constants of N designs (arrays): k and k_b from the surrogate
    (:mod:`metagen.model.surrogate`), alpha and r from the contour's contact geometry
    (:func:`metagen.part.features.contact_rows`) (SI, at the paper's Y; both stiffnesses
    scale with Y), each log-ratio's sd (``sd_k`` ...), whether the contour has contact arms
    whose walls meet (``toothed``) and whether it has teeth at all (``teeth``), k_b's sd
    over its prior's (``domain_sd``) and the first reason each design lies outside the FE
    data ('' inside).

    ``g``: arrays of a, b, c, pores, layers, pitch_z, r_outer, r_inner; ``f``: their
    geometric measures (:func:`metagen.part.features.feature_rows`; the batch computes them
    vectorised). The one place the mapping is computed: the per-design path
    (:func:`params_from_design`) calls it with its record's length-1 arrays."""
    from .surrogate import OUTSIDE_SD, Z90, inputs, load

    sur = load()
    paper = _paper_geometry()
    d0 = paper["design"]
    f = {**f, **{k: np.asarray(g[k], dtype=float) for k in FEATURE_FIELDS}}
    X = inputs(f, paper["features"].__dict__)
    pred = sur.predict(X)
    at_paper = np.ones(len(X), dtype=bool)
    for k in SHAPE_FIELDS + ("layers",):
        at_paper &= np.asarray(g[k]) == getattr(d0, k)
    ratio = {n: np.where(at_paper, 1.0, np.exp(m)) for n, (m, _) in pred.items()}
    # theta_c and r are the contour's own geometry, the FE tier's construction (no process:
    # a Gaussian process of it was off by a factor 760 where teeth nearly touch)
    geo, c0 = CONTACT(g["a"], g["b"], g["c"], g["pores"], g["r_outer"]), paper["contact"]
    meets = np.isfinite(geo["theta_c"])
    theta_ratio = np.where(at_paper | ~meets, 1.0, np.nan_to_num(geo["theta_c"] / c0["theta_c"]))
    arm_ratio = np.where(at_paper | ~meets, 1.0, np.nan_to_num(geo["arm_mm"] / c0["arm_mm"]))
    theta_c = (0.5 * math.pi - 2.0 * PAPER_ALPHA) * theta_ratio
    # within the model's range: a tilt below 2e-6 rad (teeth that all but touch) is taken as
    # 2e-6, contact at the onset either way
    alpha = np.clip(
        0.5 * (0.5 * math.pi - np.minimum(theta_c, 0.5 * math.pi - 1e-3)),
        *MODEL_LIMITS["alpha"][:2],
    )
    # no teeth, or walls that never meet: no self-contact the model can place (alpha at its
    # floor)
    alpha = np.where(meets, alpha, MODEL_LIMITS["alpha"][0])
    out = {
        "k": PAPER_K * ratio["k"],
        "kb": PAPER_KB * ratio["kb"],
        "alpha": alpha,
        "r": PAPER_R_MM * MM * arm_ratio,
        "toothed": meets,  # contact arms whose walls meet (the model's self-contact)
        "teeth": geo["toothed"],
        "domain_sd": sur.domain_sd(X),
        "at_paper": at_paper,
    }
    # the process's sd and the FE data's own mesh error (a print is the converged part;
    # surrogate_fit.mesh_term)
    mesh = sur.info.get("mesh_sd", {})
    for n, (_, sd) in pred.items():
        out[f"sd_{n}"] = np.where(at_paper, 0.0, np.hypot(sd, mesh.get(n, 0.0)))
    out["sd_theta_c"] = np.where(
        at_paper | ~meets, 0.0, contact_sd(np.where(meets, geo["theta_c"], 1.0))
    )
    out["sd_r"] = np.where(at_paper | ~meets, 0.0, CONTACT_SD_ARM)
    far = np.full(len(X), "", dtype=object)
    for key, tol in CALIBRATION_TOLERANCE.items():
        v, r = np.asarray(g[key], dtype=float), getattr(d0, key)
        sel = (far == "") & (np.abs(v / r - 1.0) > tol + 1e-12)
        far[sel] = [f"{key} = {x:g} (the FE data has the paper's {r:g})" for x in v[sel]]
    sel = (far == "") & (out["domain_sd"] > OUTSIDE_SD)
    far[sel] = [
        f"outside the FE data: k_b known only to a factor {math.exp(Z90 * s):.2f} "
        f"(90 %; {s / sur.processes['kb'].prior_sd():.0%} of the prior's sd)"
        for s in out["sd_kb"][sel]
    ]
    out["outside"] = far
    return out


FEATURE_FIELDS = ("a", "b", "c", "pitch_z", "pores", "layers")


def surrogate_inputs(design: Design) -> np.ndarray:
    """The surrogate's inputs (one row) for ``design``."""
    from .surrogate import inputs

    f = Features.of(design).arrays()
    return inputs(f, _paper_geometry()["features"].__dict__)[0]


def surrogate_text(name: str, sd: float) -> str:
    from .surrogate import Z90, load

    info = load().info
    n, level = info["designs"][name], info["anchor"]["level"]
    return (
        f"surrogate: Gaussian process on {n} {level}-mesh FE designs (metagen bench fe-sweep), "
        f"90 % band x/ {math.exp(Z90 * sd):.3f}"
    )


def contact_text(name: str, sd: float) -> str:
    from .surrogate import Z90

    what = "tilt at first contact" if name == "theta_c" else "arm at first contact"
    return (
        f"contour geometry: the walls' {what} as the beam turns rigidly about its hinge (the "
        f"FE tier's construction, its moving wall on {CONTACT_SAMPLES} points), scaled by the "
        f"paper's design's, 90 % band x/ {math.exp(Z90 * sd):.3f}"
    )


def params_from_design(design: Design, youngs: float | None = None) -> ModelParams:
    """The model for a design: n, l, a0 and the radii taken directly; k and k_b from the
    surrogate (:func:`constant_rows`: Gaussian processes over the design's geometric
    measures, fitted to default-mesh FE calibrations over the whole search domain), alpha and
    r from the contour's contact geometry (the FE tier's construction), each with its sd in
    ``source["uncertainty_sd"]`` (of the log-ratio). k and k_b scale with Y. A contour
    without teeth, or with teeth whose walls never meet, has no contact arms: alpha is the
    model's floor, so the column reaches no self-contact, and the source says why.

    Exact at the paper's design by construction (its constants are the paper's); a design
    outside the FE data is labelled an extrapolation, with the reason, in
    ``source["extrapolation"]`` (radii beyond the stated tolerances of the paper's, which
    every FE design had, or k_b's predictive sd above
    :data:`~metagen.model.surrogate.OUTSIDE_SD` of its prior's, far from every FE point; Y
    enters the model directly and is not an extrapolation).
    """
    y = PAPER_Y if youngs is None else youngs
    _within("youngs", y)
    f = Features.of(design).arrays()
    rows = constant_rows(f, f)
    mapped = not bool(rows["at_paper"][0])
    values = {
        k: float(rows[k][0]) * (y / PAPER_Y if k in ("k", "kb") else 1.0)
        for k in ("k", "kb", "alpha", "r")
    }
    why = str(rows["outside"][0])
    sd = {n: float(rows[f"sd_{n}"][0]) for n in ("k", "kb", "theta_c", "r")}
    src = {
        "k": surrogate_text("k", sd["k"]) if mapped else "paper",
        "kb": surrogate_text("kb", sd["kb"]) if mapped else "paper",
        "alpha": contact_text("theta_c", sd["theta_c"]) if mapped else "paper",
        "r": contact_text("r", sd["r"]) if mapped else "paper",
        "youngs": "paper" if youngs is None else "override",
        "extrapolation": [why] if why else [],
    }
    if mapped:
        src["uncertainty_sd"] = sd
    if not bool(rows["toothed"][0]):
        src["alpha"] = src["r"] = NO_MEETING if bool(rows["teeth"][0]) else NO_TEETH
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


NO_MEETING = (
    "contour geometry: none, its teeth's walls do not meet for any tilt of the beam below a "
    "right angle, so no contact arms; alpha is the model's floor and the column reaches no "
    "self-contact it can place"
)
NO_TEETH = (
    "contour geometry: none, the contour has no teeth between its lobes and the beams' middles, so "
    "no contact arms; alpha is the model's floor and the column reaches no self-contact it "
    "can place"
)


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
