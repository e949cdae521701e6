"""The spring model's contact constants from the pore contour (numpy only).

The model's beam carries arms at a distance r from each end, spread by +-alpha from the beam's
axis; they touch when the beam's tilt reaches theta_c = pi/2 - 2 alpha. On the part, the arms
are the contour's teeth: in one quadrant of a pore the vertical beam's wall (from the beam's
middle, u = 0, up to its hinge) faces the node's and the horizontal beam's wall (from the hinge
up to u = pi/2), and between the teeth the diagonal lobe opens toward the node. When the
vertical beam turns about its hinge (its thinnest section, where the lobes of the two pores
beside it come closest) as a rigid body, its tooth sweeps toward the horizontal beam's tooth;
theta_c is the smallest turn at which the two walls meet, r the contact point's distance from
the hinge. The walls within half the teeth's distance of the hinge (the lobe's tip, which
bends with the hinge rather than turning with the beam) are left out. Everything is measured
on the unrolled outer surface, where a pore's neighbour in the ring is exactly its mirror
image and the beam's mid-line is the line X = R pi / n.

This per-design form, on 4000 points with the facing wall interpolated exactly, is the
reference: the FE data's theta_c and r were measured with it, and the cheap tier's
vectorised construction (:func:`metagen.part.features.contact_rows`, a tabulated wall and a
strided moving wall, 250x faster a design) is tested against it, so the two are kept apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..design import Design
from ..part.contour import surface_points
from ..part.features import toothed_rows
from .errors import FEError


@dataclass(frozen=True)
class ContactGeometry:
    """theta_c (rad), alpha = (pi/2 - theta_c) / 2 (rad), the arm r (mm) from the hinge to
    the contact point, the hinge and contact points (X, Z on the unrolled outer surface, mm,
    the pore's centre at the origin) and the gap (mm) the walls close."""

    theta_c: float
    alpha: float
    arm_radius_mm: float
    hinge: tuple[float, float]
    contact: tuple[float, float]
    gap_mm: float


def _rotate(P: np.ndarray, centre: np.ndarray, theta: float) -> np.ndarray:
    """Turn points clockwise by ``theta`` about ``centre`` (the beam's foot swings into the
    pore, closing the quadrant between the vertical and the horizontal beam)."""
    c, s = math.cos(theta), math.sin(theta)
    d = P - centre
    return centre + np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])


def _min_dist(A: np.ndarray, B: np.ndarray) -> tuple[float, int, int]:
    d2 = ((A[:, None, :] - B[None, :, :]) ** 2).sum(-1)
    i, j = np.unravel_index(int(np.argmin(d2)), d2.shape)
    return math.sqrt(float(d2[i, j])), int(i), int(j)


def _crossed(moving: np.ndarray, fixed: np.ndarray) -> bool:
    """Whether the moving polyline has entered the material beyond the fixed wall: any of its
    points lies on the far side of the fixed wall, seen from the pore's centre."""
    ang_f = np.arctan2(fixed[:, 1], fixed[:, 0])
    rad_f = np.hypot(fixed[:, 0], fixed[:, 1])
    ang_m = np.arctan2(moving[:, 1], moving[:, 0])
    rad_m = np.hypot(moving[:, 0], moving[:, 1])
    inside = (ang_m >= ang_f.min()) & (ang_m <= ang_f.max())
    if not inside.any():
        return False
    # the fixed wall as a function of angle about the centre (it is star-shaped there)
    o = np.argsort(ang_f)
    wall = np.interp(ang_m[inside], ang_f[o], rad_f[o])
    return bool(np.any(rad_m[inside] > wall))


def contact_geometry(design: Design, samples: int = 4000) -> ContactGeometry:
    """theta_c, alpha and r from the design's contour (see the module's docstring).

    Raises :class:`FEError` when the walls never meet below a right angle of tilt."""
    a, b, c, R = design.a, design.b, design.c, design.r_outer
    u = np.linspace(0.0, 0.5 * math.pi, samples)
    P = surface_points(u, a, b, c, R, R)  # (X, Z) on the outer surface, pore centre at 0
    i_h = int(np.argmax(P[:, 0]))  # the lobe's closest approach to the beam's mid-line
    hinge = np.array([R * math.pi / design.pores, P[i_h, 1]])
    # the teeth: the contour's innermost points on either side of the lobe; the walls near
    # the hinge (the lobe's tip, bent with the hinge, not turned rigidly) are left out
    rad = np.hypot(P[:, 0], P[:, 1])
    q = u <= 0.25 * math.pi
    ia, ib = np.flatnonzero(q)[np.argmin(rad[q])], np.flatnonzero(~q)[np.argmin(rad[~q])]
    if not toothed_rows(a, b, c, R)[0]:  # the batch's test, on its grid
        raise FEError(
            f"the contour (a = {a:g}, b = {b:g}) has no teeth between its lobes and the beams' "
            "middles, so there are no contact arms to measure; theta_c and r are the model's "
            "constants for toothed pores only"
        )
    tip_a, tip_b = P[ia], P[ib]
    near = 0.5 * min(np.hypot(*(tip_a - hinge)), np.hypot(*(tip_b - hinge)))
    far = np.hypot(P[:, 0] - hinge[0], P[:, 1] - hinge[1]) > near
    idx = np.arange(len(P))
    moving, fixed = P[(idx <= i_h) & far], P[(idx > i_h) & far]
    gap0 = _min_dist(moving, fixed)[0]
    lo, hi = 0.0, 0.5 * math.pi
    if not _crossed(_rotate(moving, hinge, hi), fixed):
        raise FEError(
            "the pore's walls do not meet for any tilt below pi/2: no contact angle for this "
            "contour"
        )
    for _ in range(60):  # bisection on first contact
        mid = 0.5 * (lo + hi)
        if _crossed(_rotate(moving, hinge, mid), fixed):
            hi = mid
        else:
            lo = mid
    theta = hi
    M = _rotate(moving, hinge, theta)
    _, i, _j = _min_dist(M, fixed)
    point = M[i]
    arm = float(np.hypot(*(point - hinge)))
    return ContactGeometry(
        theta_c=theta,
        alpha=0.5 * (0.5 * math.pi - theta),
        arm_radius_mm=arm,
        hinge=(float(hinge[0]), float(hinge[1])),
        contact=(float(point[0]), float(point[1])),
        gap_mm=gap0,
    )
