"""The pore contour s(u) and the analytic ligaments of the carved lattice (numpy only).

The paper's contour is s(u) = c[(1-(a+b)) + a cos 4u + b cos 8u] in the plane tangent to the
outer surface at the pore's centre (x tangential, y axial). The void is the cone from the axis
point at the pore's centre height through that contour. A contour point (x, y) therefore lands
on the cylinder of radius rho at

    arc  X = rho * (phi_k + atan(x / R)),   height  Z = z_j + y * rho / sqrt(R^2 + x^2),

with R = r_outer. The cylinder is developable, so distances in (X, Z) are the true distances
along that surface: the ligaments below are measured there. Pores of one row share an apex, so
their ligaments scale exactly with rho; pores of one column do not.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi


def bracket_min(a: float, b: float) -> tuple[float, float]:
    """Minimum over u of s(u)/c and the u where it sits (closed form in t = cos 4u)."""
    # s/c = 1 - a - 2b + a t + 2b t^2 with t = cos 4u in [-1, 1]
    f = lambda t: 1.0 - a - 2.0 * b + a * t + 2.0 * b * t * t  # noqa: E731
    cands = [-1.0, 1.0]
    if b != 0.0:
        t0 = -a / (4.0 * b)
        if -1.0 < t0 < 1.0:
            cands.append(t0)
    t = min(cands, key=f)
    return f(t), math.acos(max(-1.0, min(1.0, t))) / 4.0


def s_of_u(u, a: float, b: float, c: float):
    """Polar radius of the pore contour (mm)."""
    return c * ((1.0 - (a + b)) + a * np.cos(4.0 * u) + b * np.cos(8.0 * u))


def _ds(u, a, b, c):
    return c * (-4.0 * a * np.sin(4.0 * u) - 8.0 * b * np.sin(8.0 * u))


def _dds(u, a, b, c):
    return c * (-16.0 * a * np.cos(4.0 * u) - 64.0 * b * np.cos(8.0 * u))


def curvature(u, a: float, b: float, c: float):
    """Curvature (1/mm) of the polar curve s(u)."""
    s, d, dd = s_of_u(u, a, b, c), _ds(u, a, b, c), _dds(u, a, b, c)
    return np.abs(s * s + 2.0 * d * d - s * dd) / (s * s + d * d) ** 1.5


def contour_xy(u, a: float, b: float, c: float) -> np.ndarray:
    """Contour points (x tangential, y axial), shape (len(u), 2)."""
    s = s_of_u(u, a, b, c)
    return np.column_stack([s * np.cos(u), s * np.sin(u)])


def _chord_deviation(u0, u1, a, b, c, probes: int = 9) -> np.ndarray:
    """Largest distance of the exact arc from its chord, per segment [u0, u1]."""
    t = np.linspace(0.0, 1.0, probes + 2)[1:-1]
    uu = u0[:, None] + (u1 - u0)[:, None] * t[None, :]
    p0, p1 = contour_xy(u0, a, b, c), contour_xy(u1, a, b, c)
    q = contour_xy(uu.ravel(), a, b, c).reshape(len(u0), probes, 2)
    d = p1 - p0
    n = np.column_stack([-d[:, 1], d[:, 0]]) / np.linalg.norm(d, axis=1)[:, None]
    return np.abs(np.einsum("kpj,kj->kp", q - p0[:, None, :], n)).max(axis=1)


def sample_contour(a: float, b: float, c: float, tol: float) -> np.ndarray:
    """Polar angles u in [0, 2*pi) whose polygon stays within ``tol`` (mm) of the contour.

    Vertices lie on the curve and are spaced so that every chord's sagitta is about ``tol``:
    the density is |r'| sqrt(kappa / 8 tol), equidistributed over one eighth of the contour
    (the contour has the dihedral symmetry of the square), then any chord still above ``tol``
    (near inflections, where the sagitta estimate is poor) is bisected. The eighth is mirrored
    so the polygon keeps the contour's symmetry. The vertex set includes u = k*pi/4, so the
    axis points (and the cut line y = 0 of the half-pores) are vertices.
    """
    grid = np.linspace(0.0, math.pi / 4.0, 2049)
    speed = np.hypot(s_of_u(grid, a, b, c), _ds(grid, a, b, c))
    dens = speed * np.sqrt(curvature(grid, a, b, c) / (8.0 * tol))
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (dens[1:] + dens[:-1]) * np.diff(grid))])
    m = max(2, math.ceil(cum[-1]))
    u = np.interp(np.linspace(0.0, cum[-1], m + 1), cum, grid)
    u[0], u[-1] = 0.0, math.pi / 4.0
    for _ in range(30):
        bad = _chord_deviation(u[:-1], u[1:], a, b, c) > tol
        if not bad.any():
            break
        mids = 0.5 * (u[:-1][bad] + u[1:][bad])
        u = np.sort(np.concatenate([u, mids]))
    eighth = u[:-1]  # [0, pi/4)
    quarter = np.concatenate([eighth, math.pi / 2.0 - u[::-1][:-1]])  # [0, pi/2)
    return np.concatenate([quarter + k * math.pi / 2.0 for k in range(4)])


# --------------------------------------------------------------------------- ligaments


def surface_points(
    u, a, b, c, r_outer: float, rho: float, phi: float = 0.0, z0: float = 0.0
) -> np.ndarray:
    """Unrolled (arc, height) coordinates on the cylinder of radius ``rho`` of contour points."""
    x, y = contour_xy(u, a, b, c).T
    return np.column_stack(
        [rho * (phi + np.arctan2(x, r_outer)), z0 + y * rho / np.hypot(r_outer, x)]
    )


def _min_distance(f, g, n: int = 256, rounds: int = 5) -> tuple[float, float, float]:
    """Minimum distance between the curves f(u) and g(v), u, v in [0, 2 pi): (d, u*, v*)."""
    u = np.linspace(0.0, TWO_PI, n, endpoint=False)
    P, Q = f(u), g(u)
    d2 = ((P[:, None, :] - Q[None, :, :]) ** 2).sum(-1)
    i, j = np.unravel_index(np.argmin(d2), d2.shape)
    ub, vb, h = u[i], u[j], TWO_PI / n
    for _ in range(rounds):
        uu = ub + np.linspace(-2 * h, 2 * h, 41)
        vv = vb + np.linspace(-2 * h, 2 * h, 41)
        P, Q = f(uu), g(vv)
        d2 = ((P[:, None, :] - Q[None, :, :]) ** 2).sum(-1)
        i, j = np.unravel_index(np.argmin(d2), d2.shape)
        ub, vb, h = uu[i], vv[j], h / 10.0
    return math.sqrt(d2[i, j]), ub % TWO_PI, vb % TWO_PI


def _argmax(f, lo: float, hi: float, n: int = 257, rounds: int = 4) -> float:
    """Maximum of a smooth 1-D function on [lo, hi] by grid search and grid refinement."""
    return _argmax_at(f, lo, hi, n, rounds)[0]


def _argmax_at(f, lo: float, hi: float, n: int = 257, rounds: int = 4) -> tuple[float, float]:
    """(maximum, where) of a smooth 1-D function on [lo, hi], as :func:`_argmax`."""
    u = np.linspace(lo, hi, n)
    for _ in range(rounds):
        v = f(u)
        k = int(np.argmax(v))
        h = u[1] - u[0]
        u = np.linspace(max(lo, u[k] - h), min(hi, u[k] + h), 33)
    v = f(u)
    k = int(np.argmax(v))
    return float(v[k]), float(u[k])


def lobe_tip(a: float, b: float, c: float) -> float:
    """The contour parameter u where the lobe comes closest to the vertical beam's mid-line
    (max of x = s cos u on [0, pi/4]): the hinge's notch."""
    return _argmax_at(lambda u: s_of_u(u, a, b, c) * np.cos(u), 0.0, math.pi / 4.0)[1]


def hinge_gaps(a, b, c, pores: int, r_outer: float, pitch_z: float, rho: float):
    """Smallest widths (mm) of the vertical and of the horizontal beams on radius ``rho``.

    Exact and cheap: a pore's neighbour in its ring is its mirror image across the plane at
    half the angular pitch, and its neighbour in its column its mirror image across the plane
    half a pitch up; the smallest distance between a set and its mirror image is twice its
    smallest distance to the mirror, so each width follows from the pore's extent alone:
    2 rho (pi/n - max atan(x/R)) and pitch_z - 2 max(y rho / sqrt(R^2 + x^2)).
    """
    # x(u) peaks in [-pi/4, pi/4] and y/sqrt(R^2+x^2) in [pi/4, 3 pi/4] (dihedral symmetry)
    x_max = _argmax(lambda u: s_of_u(u, a, b, c) * np.cos(u), 0.0, math.pi / 4.0)

    def z_rel(u):
        x, y = contour_xy(u, a, b, c).T
        return y / np.hypot(r_outer, x)

    z_max = rho * _argmax(z_rel, math.pi / 4.0, math.pi / 2.0)
    circ = 2.0 * rho * (math.pi / pores - math.atan2(x_max, r_outer))
    return circ, pitch_z - 2.0 * z_max


@dataclass(frozen=True)
class Ligaments:
    """Ligament widths (mm) on one cylindrical surface, measured along that surface.

    ``circumferential_*``: the vertical beams, between neighbouring pores of one ring (their
    width runs around the circumference); ``axial_*``: the horizontal beams, between pores of
    one column (their width runs along the axis). ``*_mid`` is the width at the beam's middle
    (between the pores' u = 0 or u = pi/2 points), ``*_hinge`` the smallest width anywhere
    along the beam, which the contour's diagonal lobes set near the nodes. ``diagonal`` is the
    smallest gap between diagonal neighbours (across a node).
    """

    radius: float
    circumferential_mid: float
    circumferential_hinge: float
    axial_mid: float
    axial_hinge: float
    diagonal: float

    @property
    def thinnest(self) -> float:
        return min(self.circumferential_hinge, self.axial_hinge, self.diagonal)


def ligaments_at(
    a: float, b: float, c: float, pores: int, r_outer: float, pitch_z: float, rho: float
) -> Ligaments:
    """Analytic ligaments on the cylinder of radius ``rho`` (exact contour, no mesh)."""
    dphi = TWO_PI / pores

    def pore(phi, z0):
        return lambda u: surface_points(u, a, b, c, r_outer, rho, phi, z0)

    circ, axial = hinge_gaps(a, b, c, pores, r_outer, pitch_z, rho)
    diag = _min_distance(pore(0.0, 0.0), pore(dphi, pitch_z))[0]
    circ_mid = rho * (dphi - 2.0 * math.atan2(c, r_outer))
    axial_mid = pitch_z - 2.0 * c * rho / r_outer
    return Ligaments(rho, circ_mid, circ, axial_mid, axial, diag)


@functools.cache
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights, made once a process: numpy finds the 400 nodes
    as a companion matrix's eigenvalues, 0.05 s a call (a calibration made four)."""
    x, w = np.polynomial.legendre.leggauss(n)
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


def void_volume(a, b, c, r_outer: float, r_inner: float) -> float:
    """Volume (mm^3) of one full pore's void between the walls, integrated from the contour.

    A point of the void is lam (R n + x t) + (z_j + lam y) z for (x, y) inside the contour and
    lam along the ray; the Jacobian is R lam^2, so the void between the two cylinders is the
    integral over the contour of R (r_o^3 - r_i^3) / (3 (R^2 + x^2)^(3/2)), R = r_o.
    Gauss-Legendre in polar coordinates about the pore's centre (converged to ~1e-12).
    """
    R = r_outer
    gu, wu = _gauss_legendre(400)
    gr, wr = _gauss_legendre(60)
    u = math.pi * (gu + 1.0)
    s = s_of_u(u, a, b, c)
    rho = 0.5 * (gr[None, :] + 1.0) * s[:, None]
    x = rho * np.cos(u)[:, None]
    f = R * (r_outer**3 - r_inner**3) / (3.0 * (R * R + x * x) ** 1.5) * rho
    inner = (f * wr[None, :]).sum(axis=1) * 0.5 * s
    return float((inner * wu).sum() * math.pi)
