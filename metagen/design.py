"""The design and the printer profile: frozen, validated at construction (numpy only).

A :class:`Design` that exists is a part that can be built: every field is checked in
``__post_init__`` and a bad one raises :class:`~metagen.errors.ParameterError` naming the field,
its value and the valid range. Derived quantities (pitches, heights, ligaments) are properties.
Sweeps use ``dataclasses.replace(design, layers=6)``.

All lengths are in mm. Names follow the paper: h0 is the effective height (layers * pitch_z),
R the mean radius, J the shell's polar second moment of area.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from functools import cached_property

from .errors import ParameterError
from .part.contour import Ligaments, bracket_min, hinge_gaps, ligaments_at, void_volume

MAX_LAYERS = 500  # bounded memory: ~10^7 triangles at the tolerance floor
MAX_PORES = 64
TOLERANCE_MIN_MM = 0.001  # 1/100 of the Form 2's 0.1 mm resolution; finer is noise in float32 STL
TOLERANCE_MAX_MM = 0.5
TOUCH_GAP_MM = 0.05  # pores closer than this at the outer surface count as touching
S_MIN_FRACTION = 0.01  # s(u) must stay above this fraction of c everywhere
OUTER_TRIM_MM = 0.05  # how far the void frusta reach beyond the outer wall
MIN_FEATURE_MM = 0.05  # a clamp or shell wall thinner than this is no solid at all
PAPER = dict(a=-0.21, b=0.28, c=4.7)


def _number(name: str, value, *, integer: bool = False):
    """Reject bools, strings, NaN and inf; never coerce silently."""
    ok = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok:
        kind = "an integer" if integer else "a number"
        raise ParameterError(name, value, kind)
    if not integer and not math.isfinite(value):
        raise ParameterError(name, value, "a finite number")
    return value


def _in_range(name, value, lo, hi, *, lo_open=False, hi_open=False, unit=""):
    lo_ok = value > lo if lo_open else value >= lo
    hi_ok = value < hi if hi_open else value <= hi
    if not (lo_ok and hi_ok):
        left, right = "(" if lo_open else "[", ")" if hi_open else "]"
        raise ParameterError(name, value, f"a value in {left}{lo:g}, {hi:g}{right}{unit}")


@dataclass(frozen=True)
class Design:
    """The carved cylindrical shell (Ghorbani et al., Fig. 5), lengths in mm.

    ``min_beam``, when set, fixes c so that the vertical beams' mid-width at the outer surface
    is ``min_beam``; c is then derived and any c passed in is replaced.
    """

    layers: int = 4
    a: float = PAPER["a"]
    b: float = PAPER["b"]
    c: float = PAPER["c"]
    pores: int = 8
    r_outer: float = 12.5
    r_inner: float = 7.5
    pitch_z: float = 10.025
    clamp_height: float = 3.0
    clamps: bool = True
    tolerance: float = 0.05  # mm; see README "Speed against accuracy" for why
    min_beam: float | None = None

    def __post_init__(self):
        _in_range("layers", _number("layers", self.layers, integer=True), 1, MAX_LAYERS)
        _in_range("pores", _number("pores", self.pores, integer=True), 3, MAX_PORES)
        for name in ("a", "b"):
            _in_range(name, _number(name, getattr(self, name)), -1.0, 1.0)
        _in_range(
            "r_outer", _number("r_outer", self.r_outer), 0.0, 1000.0, lo_open=True, unit=" mm"
        )
        _number("r_inner", self.r_inner)
        _in_range(
            "r_inner",
            self.r_inner,
            0.0,
            self.r_outer - MIN_FEATURE_MM,
            lo_open=True,
            unit=f" mm (a shell wall of at least {MIN_FEATURE_MM:g} mm below r_outer)",
        )
        _in_range(
            "pitch_z", _number("pitch_z", self.pitch_z), 0.0, 1000.0, lo_open=True, unit=" mm"
        )
        if not isinstance(self.clamps, bool):
            raise ParameterError("clamps", self.clamps, "true or false")
        _number("clamp_height", self.clamp_height)
        if self.clamps:
            _in_range(
                "clamp_height",
                self.clamp_height,
                MIN_FEATURE_MM,
                1000.0,
                unit=" mm (clamps are on)",
            )
        else:
            _in_range("clamp_height", self.clamp_height, 0.0, 1000.0, unit=" mm")
        _in_range(
            "tolerance",
            _number("tolerance", self.tolerance),
            TOLERANCE_MIN_MM,
            TOLERANCE_MAX_MM,
            unit=" mm",
        )
        smin, u_at = bracket_min(self.a, self.b)
        if smin <= S_MIN_FRACTION:
            raise ParameterError(
                "a, b",
                (self.a, self.b),
                f"a pair with min s(u)/c = 1-a-2b + a t + 2b t^2 (t = cos 4u in [-1, 1]) above "
                f"{S_MIN_FRACTION:g}",
                f"Here s(u)/c reaches {smin:.4g} at u = {u_at:.4g} rad; move a and b toward 0.",
            )
        if self.min_beam is not None:
            _number("min_beam", self.min_beam)
            top = self.r_outer * 2.0 * math.pi / self.pores
            _in_range(
                "min_beam",
                self.min_beam,
                0.0,
                top,
                lo_open=True,
                hi_open=True,
                unit=" mm (below the circumferential pitch 2 pi r_outer / pores)",
            )
            half = 0.5 * (2.0 * math.pi / self.pores - self.min_beam / self.r_outer)
            object.__setattr__(self, "c", self.r_outer * math.tan(half))
        _in_range("c", _number("c", self.c), 0.0, 1000.0, lo_open=True, unit=" mm")
        gap = self._gap(self.c)
        if gap < TOUCH_GAP_MM:
            c_max = self._c_max()
            by_c = self.min_beam is None
            raise ParameterError(
                "c" if by_c else "min_beam",
                self.c if by_c else self.min_beam,
                f"c in (0, {c_max:.4g}) mm, so that the pores do not touch (a = {self.a:g}, "
                f"b = {self.b:g}, pores = {self.pores}, pitch_z = {self.pitch_z:g} mm)",
                f"{'' if by_c else f'It gives c = {self.c:.4g} mm. '}The thinnest ligament "
                f"would be {gap:.3g} mm; pores closer than {TOUCH_GAP_MM:g} mm count as touching.",
            )

    # ------------------------------------------------------------------ derived quantities
    def _ligaments(self, rho: float, c: float | None = None) -> Ligaments:
        return ligaments_at(
            self.a, self.b, self.c if c is None else c, self.pores, self.r_outer, self.pitch_z, rho
        )

    def _gap(self, c: float) -> float:
        """Smallest beam width at the outer surface, where pores come closest (mm)."""
        return min(
            hinge_gaps(self.a, self.b, c, self.pores, self.r_outer, self.pitch_z, self.r_outer)
        )

    def _c_max(self) -> float:
        """Largest c whose pores keep TOUCH_GAP_MM apart (bisection, for error messages)."""
        lo, hi = 0.0, self.c
        while self._gap(hi) >= TOUCH_GAP_MM:  # bracket the limit from above first
            lo, hi = hi, 1.5 * hi
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self._gap(mid) >= TOUCH_GAP_MM else (lo, mid)
        return lo

    @property
    def h0(self) -> float:
        """Effective height, layers * pitch_z (the paper's 40.1 mm)."""
        return self.layers * self.pitch_z

    @property
    def pitch_t(self) -> float:
        """Circumferential pitch at the outer surface, 2 pi r_outer / pores."""
        return 2.0 * math.pi * self.r_outer / self.pores

    @property
    def lattice_height(self) -> float:
        """The carved lattice with its half layers: (layers + 1) * pitch_z."""
        return (self.layers + 1) * self.pitch_z

    @property
    def total_height(self) -> float:
        return self.lattice_height + (2.0 * self.clamp_height if self.clamps else 0.0)

    @property
    def z_bottom(self) -> float:
        """Lowest point of the part; the lattice starts half a pitch below z = 0."""
        return -0.5 * self.pitch_z - (self.clamp_height if self.clamps else 0.0)

    @property
    def row_heights(self) -> list[float]:
        """Pore centre heights, half rows included: (j + 1/2) pitch_z, j = -1 .. layers."""
        return [(j + 0.5) * self.pitch_z for j in range(-1, self.layers + 1)]

    @property
    def mean_radius(self) -> float:
        """R = (r_outer + r_inner) / 2."""
        return 0.5 * (self.r_outer + self.r_inner)

    @property
    def polar_moment(self) -> float:
        """J = pi/2 (r_outer^4 - r_inner^4), mm^4."""
        return 0.5 * math.pi * (self.r_outer**4 - self.r_inner**4)

    @property
    def expected_genus(self) -> int:
        """1 for the tube plus one per through-hole: pores * (layers + 2) with clamps."""
        return 1 + self.pores * (self.layers + (2 if self.clamps else 0))

    @property
    def volume_exact(self) -> float:
        """The exact solid's volume (mm^3): the tube minus pores * (layers + 1) voids (the
        two half rows make one more), each integrated from the contour."""
        tube = math.pi * (self.r_outer**2 - self.r_inner**2) * self.total_height
        void = void_volume(self.a, self.b, self.c, self.r_outer, self.r_inner)
        return tube - self.pores * (self.layers + 1) * void

    @cached_property
    def ligaments_outer(self) -> Ligaments:
        return self._ligaments(self.r_outer)

    @cached_property
    def ligaments_inner(self) -> Ligaments:
        return self._ligaments(self.r_inner)

    @property
    def thinnest_ligament(self) -> float:
        return min(self.ligaments_outer.thinnest, self.ligaments_inner.thinnest)

    def to_dict(self) -> dict:
        """The design's own fields (what a template may set)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def derived(self) -> dict:
        """Every derived quantity, for reports."""
        return {
            "c": self.c,
            "pitch_t": self.pitch_t,
            "pitch_z": self.pitch_z,
            "h0": self.h0,
            "lattice_height": self.lattice_height,
            "total_height": self.total_height,
            "mean_radius": self.mean_radius,
            "polar_moment_mm4": self.polar_moment,
            "expected_genus": self.expected_genus,
            "volume_exact_mm3": self.volume_exact,
            "ligaments_outer": asdict(self.ligaments_outer),
            "ligaments_inner": asdict(self.ligaments_inner),
            "thinnest_ligament": self.thinnest_ligament,
        }


@dataclass(frozen=True)
class PrinterProfile:
    """What the printer takes. Defaults: Formlabs Form 2 with Elastic resin (editable)."""

    name: str = "Formlabs Form 2, Elastic resin"
    build_volume: tuple[float, float, float] = (145.0, 145.0, 175.0)
    layer_height: float = 0.1
    ligament_error: float = 0.2
    ligament_warning: float = 0.4
    notes: str = field(default="", compare=False)

    def __post_init__(self):
        if not isinstance(self.name, str):
            raise ParameterError("printer.name", self.name, "a string")
        bv = self.build_volume
        if not isinstance(bv, (tuple, list)) or len(bv) != 3:
            raise ParameterError("printer.build_volume", bv, "three lengths [x, y, z] in mm")
        for v in bv:
            _in_range(
                "printer.build_volume",
                _number("printer.build_volume", v),
                0.0,
                1e4,
                lo_open=True,
                unit=" mm",
            )
        object.__setattr__(self, "build_volume", tuple(float(v) for v in bv))
        for name in ("layer_height", "ligament_error", "ligament_warning"):
            _in_range(
                f"printer.{name}",
                _number(f"printer.{name}", getattr(self, name)),
                0.0,
                100.0,
                lo_open=True,
                unit=" mm",
            )
        if self.ligament_warning < self.ligament_error:
            raise ParameterError(
                "printer.ligament_warning",
                self.ligament_warning,
                f"a value >= ligament_error ({self.ligament_error:g} mm)",
            )

    def fits(self, extent: tuple[float, float, float]) -> bool:
        """Whether a box of this extent fits in some axis-aligned orientation."""
        return all(e <= b for e, b in zip(sorted(extent), sorted(self.build_volume), strict=True))


FORM2_ELASTIC = PrinterProfile()


def check_fits(design: Design, printer: PrinterProfile) -> None:
    """Raise ParameterError when the part cannot fit the printer in any orientation.

    Cheap (from the design's own extent), so it runs before any geometry is made.
    """
    diameter, height = 2.0 * design.r_outer, design.total_height
    small, mid, big = sorted(printer.build_volume)
    if printer.fits((diameter, diameter, height)):
        return
    if diameter > mid:
        raise ParameterError(
            "r_outer",
            design.r_outer,
            f"at most {mid / 2:g} mm so the {diameter:g} mm diameter fits {printer.name}'s "
            f"build volume {' x '.join(f'{b:g}' for b in printer.build_volume)} mm",
        )
    ends = 2.0 * design.clamp_height if design.clamps else 0.0
    max_layers = math.floor((big - ends) / design.pitch_z) - 1
    raise ParameterError(
        "layers",
        design.layers,
        f"at most {max_layers} layers, so the part ({height:.1f} mm tall) fits {printer.name}'s "
        f"largest build dimension {big:g} mm",
        "Use --force to build it anyway (for a different printer, or to split it).",
    )
