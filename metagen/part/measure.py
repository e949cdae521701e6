"""Measurements on a built mesh against the exact part (numpy only): how far the facets
stray from the exact surfaces, and the hinge ligaments as the mesh has them.

Facets are classed by their normal: radial outward on the outer wall, radial inward on the
bore, axial on the clamps' ends, anything else a pore wall. Samples are every facet's
vertices, edge midpoints and centroid (a chord's largest deviation is at its midpoint).
"""

from __future__ import annotations

import math

import numpy as np

from ..design import Design
from .contour import _ds, s_of_u


def _samples(tri: np.ndarray) -> np.ndarray:
    """(T, 7, 3): corners, edge midpoints, centroid of each triangle."""
    mids = 0.5 * (tri + tri[:, [1, 2, 0]])
    return np.concatenate([tri, mids, tri.mean(axis=1, keepdims=True)], axis=1)


def classify(vertices: np.ndarray, faces: np.ndarray, design: Design):
    """Masks (outer, bore, ends, walls) over the faces: a wall facet has a vertical normal
    and all three corners within the tolerance of its radius (the inscribed polygon)."""
    tri = vertices[faces].astype(np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    r = np.hypot(tri[..., 0], tri[..., 1])
    band = design.tolerance + 1e-5
    c = tri.mean(axis=1)
    radial = c[:, :2] / np.maximum(np.linalg.norm(c[:, :2], axis=1, keepdims=True), 1e-300)
    dot = np.einsum("ij,ij->i", n[:, :2], radial)
    vertical = np.abs(n[:, 2]) < 1e-3  # float32 slivers tilt by ~1e-5
    ends = np.abs(n[:, 2]) > 1.0 - 1e-9
    outer = vertical & (dot > 0.5) & (np.abs(r - design.r_outer) <= band).all(axis=1)
    bore = vertical & (dot < -0.5) & (np.abs(r - design.r_inner) <= band).all(axis=1)
    return outer, bore, ends, ~(outer | bore | ends)


def max_deviation(vertices: np.ndarray, faces: np.ndarray, design: Design) -> dict:
    """Largest distance (mm) of sampled mesh points from the exact cylinders and pore walls.

    A wall sample is carried along its ray to the outer tangent plane of its pore (the pore
    whose centre angle and row are nearest), where its distance to the exact contour is
    |rho - s(u)| s / sqrt(s^2 + s'^2) (the normal distance, to first order), then scaled back
    by the ray parameter to the sample's own radius.
    """
    tri = vertices[faces].astype(np.float64)
    outer, bore, _, walls = classify(vertices, faces, design)
    out = {}
    for name, mask, radius in (("outer", outer, design.r_outer), ("bore", bore, design.r_inner)):
        pts = _samples(tri[mask]).reshape(-1, 3)
        out[name] = (
            float(np.abs(np.hypot(pts[:, 0], pts[:, 1]) - radius).max()) if len(pts) else 0.0
        )
    pts = _samples(tri[walls]).reshape(-1, 3)
    n, R, p = design.pores, design.r_outer, design.pitch_z
    ang = np.arctan2(pts[:, 1], pts[:, 0])
    k = np.rint(ang / (2 * math.pi / n))
    phi = k * 2 * math.pi / n
    j = np.rint(pts[:, 2] / p - 0.5)
    zc = (j + 0.5) * p
    # in the pore's frame: radial distance along its axis and tangential offset
    radial = pts[:, 0] * np.cos(phi) + pts[:, 1] * np.sin(phi)
    tang = -pts[:, 0] * np.sin(phi) + pts[:, 1] * np.cos(phi)
    lam = radial / R
    x, y = tang / lam, (pts[:, 2] - zc) / lam
    rho, u = np.hypot(x, y), np.arctan2(y, x)
    s = s_of_u(u, design.a, design.b, design.c)
    ds = _ds(u, design.a, design.b, design.c)
    dev = np.abs(rho - s) * s / np.hypot(s, ds) * lam
    # only samples inside the shell count (the frusta's caps and ends lie outside it)
    r_pt = np.hypot(pts[:, 0], pts[:, 1])
    inside = (r_pt <= design.r_outer + 1e-6) & (r_pt >= design.r_inner - 1e-6)
    lo, hi = -0.5 * p, design.h0 + 0.5 * p
    inside &= (pts[:, 2] >= lo - 1e-6) & (pts[:, 2] <= hi + 1e-6)
    out["walls"] = float(dev[inside].max()) if inside.any() else 0.0
    out["max"] = max(out.values())
    return out


def hinge_ligaments(vertices: np.ndarray, faces: np.ndarray, design: Design) -> dict:
    """The thinnest vertical-beam ligament at each wall as the mesh has it (mm): the least
    distance, in unrolled (arc, z) coordinates, between the outlines of two neighbouring
    pores of a middle row, vertex to segment."""
    v = vertices.astype(np.float64)
    r = np.hypot(v[:, 0], v[:, 1])
    theta = np.arctan2(v[:, 1], v[:, 0])
    _, _, _, walls = classify(vertices, faces, design)
    f = faces[walls]
    edges = np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    z0 = (design.layers // 2 + 0.5) * design.pitch_z if design.layers > 1 else 0.5 * design.pitch_z
    dphi = 2 * math.pi / design.pores
    out = {}
    for name, radius in (("outer", design.r_outer), ("inner", design.r_inner)):
        on = np.abs(r - radius) < design.tolerance + 1e-4
        e = edges[on[edges].all(axis=1)]
        uv = np.column_stack([radius * theta, v[:, 2]])

        def pore(phi, e=e):
            near = (np.abs(np.angle(np.exp(1j * (theta - phi)))) < dphi / 2) & (
                np.abs(v[:, 2] - z0) < design.pitch_z / 2
            )
            return e[near[e].all(axis=1)]

        ea, eb = pore(0.0), pore(dphi)
        if not len(ea) or not len(eb):
            out[name] = math.nan
            continue
        pa = uv[np.unique(ea)]
        a, b = uv[eb[:, 0]], uv[eb[:, 1]]
        # unroll B next to A across the angle wrap
        ab = b - a
        t = np.clip(((pa[:, None] - a[None]) * ab[None]).sum(-1) / (ab * ab).sum(-1)[None], 0, 1)
        q = a[None] + t[..., None] * ab[None]
        out[name] = float(np.linalg.norm(pa[:, None] - q, axis=-1).min())
    return out
