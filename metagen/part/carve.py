"""Carving the shell: pure builders that return ``manifold3d.Manifold`` solids.

The part, in the world frame (z along the shell axis, mm): a tube r_inner..r_outer from
``design.z_bottom`` to ``z_bottom + total_height``; rows of ``pores`` voids centred at
z = (j + 1/2) pitch_z for j = -1 .. layers (the two end rows are the paper's half layers);
the O-ring clamps are the tube's solid ends beyond the lattice. Each void is the cone from the
axis point at its row's height through the pore contour drawn in the plane tangent to the
outer surface, trimmed to a frustum just beyond both walls (``extrude`` with ``scale_top``
makes exactly that: all side faces are planes through the apex, so they are exact for the
polygonal contour).

Tessellation comes from one chord tolerance: the cylinders get the fewest segments whose
sagitta is below it, the contour is sampled adaptively
(:func:`metagen.part.contour.sample_contour`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import manifold3d as m3d
import numpy as np

from ..design import OUTER_TRIM_MM, Design
from ..errors import GeometryError
from .contour import contour_xy, sample_contour


def cylinder_segments(radius: float, tol: float, multiple: int = 1) -> int:
    """Fewest segments of an inscribed polygon within ``tol`` of the circle, a multiple of
    ``multiple`` (the pore count, so every pore sees the same facets)."""
    n = math.ceil(math.pi / math.acos(max(-1.0, 1.0 - tol / radius)))
    return max(3, multiple * math.ceil(n / multiple))


@dataclass(frozen=True)
class VoidFrame:
    """Where a void frustum starts and ends along its ray parameter (1 = outer tangent plane)."""

    lam_out: float
    lam_in: float


def _frame(design: Design, contour: np.ndarray) -> VoidFrame:
    R, tol = design.r_outer, design.tolerance
    lam_out = 1.0 + OUTER_TRIM_MM / R
    x_max = float(np.abs(contour[:, 0]).max())
    # every cap point must sit inside the inscribed polygon of the bore
    lam_in = (design.r_inner - tol - OUTER_TRIM_MM) / math.hypot(R, x_max)
    return VoidFrame(lam_out, lam_in)


def cylinder(height: float, radius: float, segments: int) -> m3d.Manifold:
    """A z-axis cylinder of ``segments`` facets from z = 0: the one place that makes them
    (manifold3d 4 names the facet count ``quality``, where 3.x named it
    ``circular_segments``)."""
    return m3d.Manifold.cylinder(height, radius, quality=m3d.CircularQuality(segments=segments))


def _check(solid: m3d.Manifold, what: str) -> m3d.Manifold:
    # manifold3d 4 raises ManifoldError when an errored solid is evaluated; status() reads
    # the error without evaluating, so a lazy failure is caught here either way
    status = solid.status()
    if status != m3d.Error.NoError:
        raise GeometryError(f"the boolean kernel failed while {what}: {status.name}")
    return solid


def pore_polygon(design: Design, half: str | None = None) -> np.ndarray:
    """The pore contour as a polygon in the outer tangent plane (x tangential, y axial), within
    ``tolerance / lam_out`` of the exact curve so the void's outer cap meets the tolerance too.
    ``half`` = "upper" keeps y >= 0 (the bottom half-row), "lower" y <= 0 (the top one)."""
    lam_out = 1.0 + OUTER_TRIM_MM / design.r_outer
    u = sample_contour(design.a, design.b, design.c, design.tolerance / lam_out)
    if half == "upper":
        u = u[u <= math.pi]
    elif half == "lower":
        u = np.concatenate([u[u >= math.pi], [0.0]])
    pts = contour_xy(u, design.a, design.b, design.c)
    if half is not None:  # the cut line y = 0 is exact: clean the round-off of sin(pi)
        pts[np.abs(pts[:, 1]) < 1e-12, 1] = 0.0
    return pts


def loft(polygon: np.ndarray, z0: float, z1: float, scale1: float = 1.0) -> m3d.Manifold:
    """Solid between a CCW polygon at z0 and its copy scaled by ``scale1`` about the z axis at
    z1 (a prism for 1, a frustum of the cone through the origin otherwise). Vertices are
    used exactly as given; the caps come from manifold's polygon triangulator."""
    k = len(polygon)
    caps = np.asarray(m3d.triangulate([polygon]), dtype=np.int64)
    verts = np.vstack(
        [
            np.column_stack([polygon, np.full(k, z0)]),
            np.column_stack([polygon * scale1, np.full(k, z1)]),
        ]
    )
    i = np.arange(k)
    j = (i + 1) % k
    sides = np.vstack([np.column_stack([i, j, j + k]), np.column_stack([i, j + k, i + k])])
    tris = np.vstack([caps[:, ::-1], caps + k, sides]).astype(np.uint64)
    return _check(m3d.Manifold(m3d.Mesh64(verts, tris)), "lofting a polygon")


def _void_local(design: Design, polygon: np.ndarray, frame: VoidFrame) -> m3d.Manifold:
    """The void frustum with the outer cap in z = 0, running along +z toward the axis."""
    depth = (frame.lam_out - frame.lam_in) * design.r_outer
    return loft(polygon * frame.lam_out, 0.0, depth, frame.lam_in / frame.lam_out)


def _placement(design: Design, frame: VoidFrame, phi: float, z: float) -> list[list[float]]:
    """3x4 affine map of the local void frame to the pore at angle ``phi``, height ``z``.

    local x -> -t (tangential), y -> +z (axial), z -> -n (inward): right-handed.
    """
    c, s = math.cos(phi), math.sin(phi)
    d = frame.lam_out * design.r_outer
    return [[s, 0.0, -c, d * c], [-c, 0.0, -s, d * s], [0.0, 1.0, 0.0, z]]


def pore_voids(design: Design, *, half_rows: bool) -> list[m3d.Manifold]:
    """Every void of the lattice, disjoint (the design guarantees the pores do not touch).

    With ``half_rows`` the end rows use half contours cut exactly on the lattice's end planes
    (their flat faces then lie inside the clamps, never on another face); without, full
    contours, which the tube's ends cut.
    """
    full = pore_polygon(design)
    frame = _frame(design, full)
    shapes = {"full": _void_local(design, full, frame)}
    if half_rows:
        shapes["upper"] = _void_local(design, pore_polygon(design, "upper"), frame)
        shapes["lower"] = _void_local(design, pore_polygon(design, "lower"), frame)
    rows = design.row_heights
    voids = []
    for j, z in enumerate(rows):
        kind = "full"
        if half_rows and j == 0:
            kind = "upper"
        elif half_rows and j == len(rows) - 1:
            kind = "lower"
        for k in range(design.pores):
            phi = 2.0 * math.pi * k / design.pores
            voids.append(shapes[kind].transform(_placement(design, frame, phi, z)))
    return voids


def tube(design: Design, z0: float, height: float) -> m3d.Manifold:
    """The shell r_inner..r_outer from z0 to z0 + height, tessellated from the tolerance."""
    tol, n = design.tolerance, design.pores
    outer = cylinder(height, design.r_outer, cylinder_segments(design.r_outer, tol, n))
    bore = cylinder(height + 2.0, design.r_inner, cylinder_segments(design.r_inner, tol, n))
    shell = outer - bore.translate((0.0, 0.0, -1.0))
    return _check(shell.translate((0.0, 0.0, z0)), "making the shell")


def build_part_batch(design: Design) -> m3d.Manifold:
    """The part from one boolean: the tube with its clamps minus every void at once."""
    body = tube(design, design.z_bottom, design.total_height)
    voids = pore_voids(design, half_rows=design.clamps)
    part = m3d.Manifold.batch_boolean([body, *voids], m3d.OpType.Subtract)
    return _finish(design, part)


# ----------------------------------------------------------------- the symmetric builder
_SNAP_MM = 1e-7  # far below float32 resolution (~1e-6 mm at 12.5 mm) and any real edge


def sector_polygon(design: Design) -> np.ndarray:
    """The annular sector |theta| <= pi/pores between the two walls (CCW), its arcs on the
    same angle grid as the full tube's inscribed polygons."""
    n, tol, half = design.pores, design.tolerance, math.pi / design.pores
    arcs = []
    for r, rev in ((design.r_outer, False), (design.r_inner, True)):
        per = cylinder_segments(r, tol, n) // n
        th = -half + (2.0 * half / per) * np.arange(per + 1)
        arc = np.column_stack([r * np.cos(th), r * np.sin(th)])
        arcs.append(arc[::-1] if rev else arc)
    return np.vstack(arcs)


def _mesh_arrays(solid: m3d.Manifold) -> tuple[np.ndarray, np.ndarray]:
    mesh = solid.to_mesh64()
    return np.asarray(mesh.vert_properties)[:, :3].copy(), np.asarray(mesh.tri_verts).astype(
        np.int64
    )


def _drop_faces(verts, tris, design: Design, z_planes) -> np.ndarray:
    """Triangles of a cell minus those on its sector sides and on the given z planes (the
    faces it shares with its neighbours)."""
    half = math.pi / design.pores
    on = np.zeros(len(tris), dtype=bool)
    for sign in (-1.0, 1.0):
        nrm = np.array([-math.sin(sign * half), math.cos(sign * half), 0.0])
        on |= (np.abs(verts @ nrm) < _SNAP_MM)[tris].all(axis=1)
    for z in z_planes:
        on |= (np.abs(verts[:, 2] - z) < _SNAP_MM)[tris].all(axis=1)
    return tris[~on]


def _snap(verts: np.ndarray, design: Design, levels: np.ndarray):
    """Put every vertex that cells share exactly where its neighbours put theirs: z on the
    slab levels, (x, y) on the walls' angle grid. Returns the vertices and a mask of those
    snapped, the only ones that can be shared."""
    v = verts.copy()
    k = np.clip(np.searchsorted(levels, v[:, 2]), 1, len(levels) - 1)
    near = np.where(
        np.abs(v[:, 2] - levels[k - 1]) < np.abs(v[:, 2] - levels[k]), levels[k - 1], levels[k]
    )
    hit = np.abs(v[:, 2] - near) < _SNAP_MM
    v[hit, 2] = near[hit]
    snapped = hit
    r = np.hypot(v[:, 0], v[:, 1])
    th = np.arctan2(v[:, 1], v[:, 0])
    half = math.pi / design.pores
    for radius in (design.r_outer, design.r_inner):
        per = cylinder_segments(radius, design.tolerance, design.pores) // design.pores
        step = 2.0 * half / per
        i = np.rint((th + half) / step)
        grid = -half + step * np.mod(i, per * design.pores)
        dth = np.angle(np.exp(1j * (th - grid)))
        hit = (np.abs(r - radius) < _SNAP_MM) & (np.abs(dth) * radius < _SNAP_MM)
        v[hit, 0] = radius * np.cos(grid[hit])
        v[hit, 1] = radius * np.sin(grid[hit])
        snapped |= hit
    return v, snapped


def _weld(verts: np.ndarray, tris: np.ndarray, design: Design, levels: np.ndarray):
    """Merge the vertices that neighbouring cells share (exactly equal after snapping)."""
    v, shared = _snap(verts, design, levels)
    own = np.flatnonzero(~shared)
    uniq, inverse = np.unique(v[shared], axis=0, return_inverse=True)
    index = np.empty(len(v), dtype=np.int64)
    index[own] = np.arange(len(own))
    index[shared] = len(own) + inverse.reshape(-1)
    return np.vstack([v[own], uniq]), index[tris]


def build_part(design: Design) -> m3d.Manifold:
    """The finished part, the project's way: carve the three distinct unit cells once and
    assemble the lattice from their symmetry copies.

    A unit cell is one sector |theta| <= pi/pores of one row of the shell, minus its pore. The
    pores never reach the sector's sides (the beams' mid-planes) nor the row's top and bottom
    (the horizontal beams' mid-planes), so the cells' faces there are plain polygons that
    neighbouring cells share exactly. Three booleans (a middle cell, the bottom end cell with
    its half pore and clamp; the top one is its mirror image) therefore carve the whole part,
    whatever its size; the copies are rotated and stacked, their shared faces dropped, their
    shared vertices welded, and manifold checks the result is one closed 2-manifold.
    """
    n, p, lay = design.pores, design.pitch_z, design.layers
    poly = sector_polygon(design)
    full = pore_polygon(design)
    frame = _frame(design, full)

    def carve(z0, z1, polygon, z_void):
        void = _void_local(design, polygon, frame).transform(_placement(design, frame, 0.0, z_void))
        return _check(loft(poly, z0, z1) - void, "carving a unit cell")

    end_poly = pore_polygon(design, "upper")
    if not design.clamps:
        end_poly = _notch_polygon(design, end_poly)
    mid_v, mid_t = _mesh_arrays(carve(0.0, p, full, 0.5 * p))
    bot_v, bot_t = _mesh_arrays(carve(design.z_bottom, 0.0, end_poly, -0.5 * p))
    mid_t = _drop_faces(mid_v, mid_t, design, (0.0, p))
    bot_t = _drop_faces(bot_v, bot_t, design, (0.0,))
    top_v = bot_v * np.array([1.0, 1.0, -1.0]) + np.array([0.0, 0.0, design.h0])
    top_t = bot_t[:, ::-1]  # the mirror image turns the winding inside out: turn it back

    cells = [(bot_v, bot_t)] + [(mid_v + [0.0, 0.0, j * p], mid_t) for j in range(lay)]
    cells.append((top_v, top_t))
    rot = [
        np.array(
            [[math.cos(t), -math.sin(t), 0.0], [math.sin(t), math.cos(t), 0.0], [0.0, 0.0, 1.0]]
        )
        for t in 2.0 * math.pi * np.arange(n) / n
    ]
    vs, ts, base = [], [], 0
    for v, t in cells:
        for R in rot:
            vs.append(v @ R.T)
            ts.append(t + base)
            base += len(v)
    levels = np.array(
        [design.z_bottom, *(j * p for j in range(lay + 1)), design.z_bottom + design.total_height]
    )
    verts, tris = _weld(np.vstack(vs), np.vstack(ts), design, levels)
    part = m3d.Manifold(m3d.Mesh64(verts, tris.astype(np.uint64)))
    if part.status() != m3d.Error.NoError:
        raise GeometryError(f"assembling the unit cells failed: {part.status().name}")
    return _finish(design, part)


def _notch_polygon(design: Design, upper: np.ndarray) -> np.ndarray:
    """The end pores without clamps: the upper half contour extended below its cut line, so
    the void pierces the end face cleanly instead of touching it along an edge. (Anything
    below the cut line lies below the part's end, so its shape there does not matter.)"""
    cut = -0.25 * design.c
    first = np.array([[upper[0, 0], cut]])  # u = 0, the first vertex, is on y = 0
    last = np.array([[upper[-1, 0], cut]])  # u = pi, the last one
    return np.vstack([first, upper, last])


def build_part_naive(design: Design) -> m3d.Manifold:
    """The same part the naive way, as a baseline for the benchmark: every full pore its own
    frustum, unioned one by one, subtracted from the bare lattice shell, clamps unioned."""
    voids = pore_voids(design, half_rows=False)
    union = voids[0]
    for v in voids[1:]:  # evaluated eagerly, as a non-lazy CSG kernel would
        union = _check(union + v, "uniting pores")
    z_lat = -0.5 * design.pitch_z
    part = tube(design, z_lat, design.lattice_height) - union
    if design.clamps:
        ch = design.clamp_height
        part = part + tube(design, z_lat - ch, ch) + tube(design, z_lat + design.lattice_height, ch)
    return _finish(design, part)


def _finish(design: Design, part: m3d.Manifold) -> m3d.Manifold:
    _check(part, "carving the pores")
    if part.is_empty():
        raise GeometryError("carving left an empty solid; the design removes all material")
    genus = part.genus()
    if genus != design.expected_genus:
        raise GeometryError(
            f"the carved part has genus {genus}, expected {design.expected_genus} "
            f"(1 + pores x {'(layers + 2)' if design.clamps else 'layers'}): pores merged or a "
            "boolean went wrong"
        )
    return part


STRATEGIES = {"symmetric": build_part, "batch": build_part_batch, "naive": build_part_naive}
