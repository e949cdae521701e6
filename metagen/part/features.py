"""A design's geometric measures, computed once: the record the model's constants follow
from (the fitted mapping and the surrogate read these, never the contour one measure at a
time), with its array form for the batch screen and the maps.

Pure numpy on the contour's mathematics (:mod:`metagen.part.contour`); every room may
import it. The measures (per unit Young's modulus where they are stiffnesses):

- ``compliance``: the beams' axial compliance, the integral of dz / A(z) over one pitch of
  one column (1/mm), A the material of one sector between the walls;
- ``bending``: the hinge ligaments' w^3 measure (mm^3), from the vertical beam's hinge
  width at the outer surface;
- ``notch``: the notch-hinge measure t^2.5 / sqrt(R_n) with the depth integral (mm^3);
  it follows the contour's curvature at the lobe's tip, which switches lobes, so it steps;
  the fitted laws used it, the surrogate does not;
- ``closing``: the throat over the lobe, min s / max s (how far the pore can close);
- ``hinge_mm``: the vertical beam's hinge width at the outer surface (mm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .contour import curvature, hinge_gaps, lobe_tip, s_of_u

CHUNK = 96  # designs per block of the compliance grid (121 x 161 points each)


def compliance_rows(a, b, c, pores, r_outer, r_inner, pitch_z) -> np.ndarray:
    """The beams' axial compliance (see the module docstring) of N designs. The sampling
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
    """The notch-hinge measure from the outer vertical hinge's width
    ``t`` and the lobe's tip ``u`` (floats or arrays)."""
    curv = curvature(u, a, b, c)
    r_n = 1.0 / np.maximum(curv, 1e-12)
    ro, ri = r_outer, r_inner
    return t**2.5 / np.sqrt(r_n) * (ro**3 - ri**3) / (3.0 * ro * ro)


def closing_rows(a, b, c) -> np.ndarray:
    """The throat over the lobe, min s / max s, of N designs."""
    u = np.linspace(0.0, math.pi / 4.0, 2001)[None, :]
    s = s_of_u(u, a[:, None], b[:, None], c[:, None])
    return s.min(axis=1) / s.max(axis=1)


def bending_measure(w_out, r_outer, r_inner, pitch_z):
    """The hinges' w^3 measure from the outer vertical hinge's
    width (floats or arrays)."""
    return (w_out / r_outer) ** 3 * (r_outer**4 - r_inner**4) / 4.0 / pitch_z


def feature_rows(a, b, c, pores, r_outer, r_inner, pitch_z, hinge_mm, tip) -> dict:
    """The measures of N designs (arrays) from their outer vertical hinge widths and lobe
    tips (the batch computes both vectorised; :meth:`Features.of` from the contour)."""
    return {
        "compliance": compliance_rows(a, b, c, pores, r_outer, r_inner, pitch_z),
        "bending": bending_measure(hinge_mm, r_outer, r_inner, pitch_z),
        "notch": notch_measure(hinge_mm, tip, a, b, c, r_outer, r_inner),
        "closing": closing_rows(a, b, c),
        "hinge_mm": np.asarray(hinge_mm, dtype=float),
    }


@dataclass(frozen=True)
class Features:
    """One design's geometric measures (see the module docstring), with the design fields
    the constants also depend on directly."""

    a: float
    b: float
    c: float
    pitch_z: float
    pores: int
    layers: int
    r_outer: float
    r_inner: float
    compliance: float
    bending: float
    notch: float
    closing: float
    hinge_mm: float

    @classmethod
    def of(cls, design) -> Features:
        """The record of a :class:`~metagen.design.Design` (the batch's arithmetic on one row,
        so the two agree to round-off)."""
        d = design
        t = hinge_gaps(d.a, d.b, d.c, d.pores, d.r_outer, d.pitch_z, d.r_outer)[0]
        u = lobe_tip(d.a, d.b, d.c)
        one = [np.array([v], dtype=float) for v in (d.a, d.b, d.c, d.pores, d.r_outer, d.r_inner)]
        rows = feature_rows(*one, np.array([d.pitch_z]), np.array([t]), np.array([u]))
        return cls(
            a=d.a,
            b=d.b,
            c=d.c,
            pitch_z=d.pitch_z,
            pores=d.pores,
            layers=d.layers,
            r_outer=d.r_outer,
            r_inner=d.r_inner,
            **{k: float(v[0]) for k, v in rows.items()},
        )

    def arrays(self) -> dict:
        """The record as length-1 arrays (the batch's form)."""
        return {k: np.array([v]) for k, v in self.__dict__.items()}


TEETH_SAMPLES = 4000  # points of the quarter contour the teeth are found on (as the FE data)


def toothed_rows(a, b, c, r_outer, samples: int = TEETH_SAMPLES) -> np.ndarray:
    """Whether each contour has teeth, the innermost points on either side of the lobe
    strictly between the lobe's tip and the beams' middles, on the unrolled outer surface:
    the contact arms the model's self-contact needs. Without them the walls meet only as
    the pore closes flat, which the spring model does not describe
    (:func:`metagen.fe.contact.contact_geometry` measures the arms where they exist)."""
    a, b, c, R = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (a, b, c, r_outer))
    a, b, c, R = np.broadcast_arrays(a, b, c, R)
    u = np.linspace(0.0, 0.5 * math.pi, samples)
    cos4, cos8, cu, su = np.cos(4.0 * u), np.cos(8.0 * u), np.cos(u), np.sin(u)
    nq = int((u <= 0.25 * math.pi).sum())
    out = np.zeros(len(a), dtype=bool)
    for lo in range(0, len(a), 512):
        sl = slice(lo, lo + 512)
        A, B, C, RR = (v[sl, None] for v in (a, b, c, R))
        s = C * ((1.0 - (A + B)) + A * cos4 + B * cos8)  # s_of_u on the fixed grid
        x, y = s * cu, s * su
        i_h = np.argmax(x, axis=1)  # the surface's arc R atan(x / R) peaks where x does
        rad2 = (RR * np.arctan(x / RR)) ** 2 + (y * RR) ** 2 / (RR * RR + x * x)
        ia = np.argmin(rad2[:, :nq], axis=1)
        ib = nq + np.argmin(rad2[:, nq:], axis=1)
        out[sl] = (ia > 0) & (ia < i_h) & (i_h < ib) & (ib < samples - 1)
    return out
