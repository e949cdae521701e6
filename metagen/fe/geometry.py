"""The design's solid in gmsh's OpenCASCADE kernel and its second-order tetrahedral mesh.

The part is built the way :mod:`metagen.part.carve` builds it for the printer, but from the
exact contour: each void is the cone from the axis point at its row's height through the pore
contour drawn in the plane tangent to the outer surface, made here as the ruled solid between
two homothetic closed splines through the contour (one beyond the outer wall, one inside the
bore; homothetic splines about the apex make the ruled surface exactly the cone over the
spline). Rows sit at z = (j + 1/2) pitch_z, j = -1 .. layers; with clamps the two end rows are
half pores whose flat faces are the clamps' faces.

A :class:`Domain` cuts the part by symmetry planes: the planes through the axis at multiples of
pi / pores (even multiples through pores, odd through beams) and the mid-height plane. The
reduced domain of the issue (1/32 of the paper's part) lies between a pore's mid-plane and a
beam's mid-plane, above mid-height.

The mesh size follows the local ligament thickness: at a point, the distance to the nearest
void plus the distance to the nearest *other* void is the width of the ligament it sits in,
so the hinges (0.33 mm in the paper's design) get elements across their width and the bulk
does not. The field is tabulated on a grid and handed to gmsh as a background view.
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..design import OUTER_TRIM_MM, Design
from ..part.contour import contour_xy, curvature, s_of_u, sample_contour
from .errors import MeshingError

_GMSH_LOCK = threading.Lock()  # gmsh is one global state per process
_GMSH_TO_SKFEM = np.array([0, 1, 2, 3, 4, 5, 6, 7, 9, 8])  # tet10: skfem's 8/9 edges swap
SPLINE_TOL_MM = 0.003  # chord tolerance of the points the contour spline interpolates
# gmsh's relative accuracy for the integral of 1 / size along each curve, which places the
# curves' nodes: its default 1e-9 took 0.9-1.6 s of the 1D mesh on the paper's design, now
# 0.2-0.3 s. The nodes move by about 1e-4 of an element; the mesh is another, equally fine
# one, and the constants move by the spread of any remeshing: the paper's design at the
# default level 9740 -> 9638 elements, k_b -0.08 %, delta_b -0.24 % (at most 0.8 % on three
# designs at two levels); eight of the sweep's hardest designs at the coarse level, k_b
# within 0.7 % and delta_b 2.8 % where the same meshing attempt succeeds, up to 7 % and 5 %
# where another does (three now mesh at an earlier attempt, one at a later; the README)
LC_INTEGRATION_PRECISION = 1e-4
REACH_MM = 4.0  # the size field looks this far for the voids that bound a ligament
MIN_LIGAMENT_MM = 0.05  # thinner ligaments are refused: not printable, not meshable sensibly
GEOM_TOL_MM = 1e-3  # a face whose bounding box is this thin in z is a z plane (the bar)


@dataclass(frozen=True)
class Domain:
    """Which piece of the part to mesh: an angular range bounded by symmetry planes and
    optionally only the half above mid-height.

    ``phi_start`` and ``phi_span`` are in units of pi / pores (so 0 is a pore's mid-plane,
    1 the next beam's); ``phi_span = None`` is the whole circumference.
    """

    phi_start: int = 0
    phi_span: int | None = 1
    upper_half: bool = True

    @property
    def name(self) -> str:
        ang = "full ring" if self.phi_span is None else f"{self.phi_span} x pi/n"
        return f"{ang}, {'upper half' if self.upper_half else 'full height'}"

    def copies(self, design: Design) -> int:
        """How many copies of the domain make the part."""
        ang = 1 if self.phi_span is None else (2 * design.pores) // self.phi_span
        return ang * (2 if self.upper_half else 1)

    def validate(self, design: Design) -> None:
        if self.phi_span is not None and (
            self.phi_span < 1 or (2 * design.pores) % self.phi_span != 0
        ):
            raise MeshingError(
                f"domain span {self.phi_span} x pi/n does not tile the ring of {design.pores} "
                "pores; use a divisor of 2 x pores"
            )


REDUCED = Domain(0, 1, True)
FULL = Domain(0, None, False)


@dataclass(frozen=True)
class MeshSize:
    """Mesh-size controls (mm): elements across a ligament (its full width, between the two
    voids that bound it), the size floor and ceiling, the size at the void walls relative to
    their local radius of curvature, and how fast the size grows away from a sharp wall."""

    across: float = 2.0
    h_min: float = 0.24
    h_max: float = 5.0
    curvature: float = 1.6
    grading: float = 0.6

    def scaled(self, f: float) -> MeshSize:
        """A coarser (f > 1) or finer mesh. The hinges set the bending stiffness, so the
        elements across a ligament grow only as 1 / sqrt(f) while every length scales by f:
        at equal dofs that buys more accuracy in k_b and delta_b than scaling all alike."""
        return MeshSize(
            self.across / math.sqrt(f),
            self.h_min * f,
            self.h_max * f,
            self.curvature * f,
            self.grading,
        )


@dataclass
class FEMesh:
    """A second-order tetrahedral mesh with its boundary node sets.

    ``nodes`` (N, 3) mm; ``tets`` (E, 10) in scikit-fem's ElementTetP2 local order (vertices,
    then edges 01 12 02 03 13 23). ``groups`` maps boundary names to node indices: ``top``
    (the upper plate's face), ``bottom`` (the lower plate's, full height only), ``zmid`` (the
    mid-height cut), ``phi0`` / ``phi1`` (the angular cuts). ``phi_planes`` gives each cut's
    angle (rad) and whether it passes through a pore (else a beam).
    """

    nodes: np.ndarray
    tets: np.ndarray
    groups: dict[str, np.ndarray]
    phi_planes: dict[str, tuple[float, bool]]
    domain: Domain
    size: MeshSize
    z_top: float
    z_mid: float
    seconds: float = 0.0
    info: dict = field(default_factory=dict)

    @property
    def n_elements(self) -> int:
        return len(self.tets)

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)


# ------------------------------------------------------------------------ the pore's geometry
def _contour_samples(design: Design) -> np.ndarray:
    """Contour points (tangent plane, x tangential, y axial) for the interpolating spline."""
    u = sample_contour(design.a, design.b, design.c, SPLINE_TOL_MM)
    return contour_xy(u, design.a, design.b, design.c)


def _lams(design: Design, xy: np.ndarray) -> tuple[float, float]:
    """Ray parameters of the void's outer and inner ends (1 = the outer tangent plane), each
    a trim beyond its wall, as in the printer's geometry."""
    R = design.r_outer
    lam_out = 1.0 + OUTER_TRIM_MM / R
    x_max = float(np.abs(xy[:, 0]).max())
    lam_in = (design.r_inner - OUTER_TRIM_MM) / math.hypot(R, x_max)
    return lam_out, lam_in


def _void_points(design: Design, xy: np.ndarray, lam, phi: float, z: float) -> np.ndarray:
    """World points lam (R n + x t) + (z + lam y) e_z of the pore at angle ``phi``."""
    lam = np.asarray(lam, dtype=float)
    c, s = math.cos(phi), math.sin(phi)
    x, y = xy[:, 0], xy[:, 1]
    R = design.r_outer
    lx = np.multiply.outer(lam, x)
    ly = np.multiply.outer(lam, y)
    X = lam[..., None] * R * c - lx * s
    Y = lam[..., None] * R * s + lx * c
    Z = z + ly
    return np.stack([X, Y, Z], axis=-1)


# --------------------------------------------------------------------------- the size field
def _pores_near(design: Design, domain: Domain) -> list[tuple[float, float, int]]:
    """(phi, z, row index) of every pore that reaches the domain or its neighbourhood."""
    n, out = design.pores, []
    rows = design.row_heights
    z_lo = design.h0 / 2.0 if domain.upper_half else -math.inf
    for j, z in enumerate(rows):
        if z + design.pitch_z < z_lo:
            continue
        if domain.phi_span is None:
            ks = range(n)
        else:
            a0 = domain.phi_start * math.pi / n
            a1 = a0 + domain.phi_span * math.pi / n
            step = 2.0 * math.pi / n
            ks = range(math.floor(a0 / step) - 1, math.ceil(a1 / step) + 2)
        for k in ks:
            out.append((2.0 * math.pi * k / n, z, j))
    return out


def size_field(design: Design, domain: Domain, size: MeshSize, box, carve: bool = True) -> tuple:
    """The mesh size (mm) on a regular grid covering ``box`` = (lo, hi): ligament width /
    ``across``, at most ``curvature`` x (distance to the void + its radius of curvature)
    near the voids, graded, clipped to [h_min, h_max]. Returns (axes, values)."""
    from scipy.spatial import cKDTree  # only when meshing: a cache hit never loads it

    lo, hi = np.asarray(box[0], float), np.asarray(box[1], float)
    step = max(size.h_min, 0.25)
    ext = hi - lo
    cells = int(np.prod(np.ceil(ext / step)))
    if cells > 1_500_000:  # a coarser table for big domains: the field is smooth
        step *= (cells / 1_500_000) ** (1.0 / 3.0)
    axes = [np.linspace(lo[i], hi[i], max(2, int(math.ceil(ext[i] / step)) + 1)) for i in range(3)]
    G3 = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    G = G3.reshape(-1, 3)

    u = sample_contour(design.a, design.b, design.c, 0.003)  # dense where it curves
    xy = contour_xy(u, design.a, design.b, design.c)
    rad = 1.0 / np.maximum(curvature(u, design.a, design.b, design.c), 1e-9)
    lam_out, lam_in = _lams(design, xy)
    lam = np.linspace(lam_in, lam_out, 25)  # 0.25 mm apart: distances good to ~0.02 mm
    # wider ligaments get (nearly) h_max anyway; the bound keeps the k-d tree queries cheap
    reach = min(size.across * size.h_max, REACH_MM)

    def within(P: np.ndarray) -> tuple[slice, ...]:
        """The block of grid points inside P's bounding box grown by ``reach``: the others
        are farther than ``reach`` from every point of P."""
        lo_p, hi_p = P.min(0) - reach, P.max(0) + reach
        return tuple(
            slice(np.searchsorted(a, lo_p[i], "left"), np.searchsorted(a, hi_p[i], "right"))
            for i, a in enumerate(axes)
        )

    top = design.lattice_height - 0.5 * design.pitch_z
    bot = -0.5 * design.pitch_z
    dists, sharp_p, sharp_h = [], [], []
    for phi, z, _j in _pores_near(design, domain) if carve else []:
        P = _void_points(design, xy, lam, phi, z)  # (lam, u, 3)
        # the cone's curvature across its rulings scales with the distance from the apex
        r = np.broadcast_to(rad[None, :] * lam[:, None], P.shape[:2])
        P, r = P.reshape(-1, 3), r.reshape(-1)
        keep = (P[:, 2] <= top + 1e-9) & (P[:, 2] >= bot - 1e-9) if design.clamps else slice(None)
        P, r = P[keep], r[keep]
        if len(P) == 0 or np.any(P.min(0) > hi + reach) or np.any(P.max(0) < lo - reach):
            continue
        # the bound keeps far points cheap (a k-d tree of a surface is slow far from it);
        # grid points outside the pore's box grown by the bound are not queried at all
        near = within(P)
        dist = np.full(G3.shape[:3], np.inf)
        dist[near] = (
            cKDTree(P)
            .query(G3[near].reshape(-1, 3), workers=1, distance_upper_bound=reach)[0]
            .reshape(dist[near].shape)
        )
        dists.append(dist.ravel())
        sharp = size.curvature * r < size.h_max
        sharp_p.append(P[sharp])
        sharp_h.append(size.curvature * r[sharp])
    if not dists:  # no void near: the plain tube, or pores far from the box
        return axes, np.full([len(a) for a in axes], size.h_max)
    D = np.sort(np.stack(dists), axis=0)
    d1 = np.minimum(D[0], reach)
    d2 = np.minimum(D[1], reach) if len(D) > 1 else np.full_like(d1, reach)
    # (d1 + d2) is the width of the ligament between the nearest two voids; far from a
    # second void it is large and the bulk stays coarse. It is Lipschitz, so it grades.
    h = (d1 + d2) / size.across
    # curved walls: h <= curvature x (local radius) + grading x (distance), the lower
    # envelope over the wall's sharp points (the material's teeth between the lobes)
    Ps, Hs = np.vstack(sharp_p), np.concatenate(sharp_h)
    if len(Ps):
        k = min(24, len(Ps))
        # beyond h_max / grading the envelope is above h_max: no need to look further
        far = size.h_max / max(size.grading, 1e-9)
        dd, ii = cKDTree(Ps).query(G, k=k, workers=1, distance_upper_bound=far)
        ii = np.minimum(ii, len(Ps) - 1)
        h = np.minimum(h, np.min(Hs[ii] + size.grading * dd, axis=1))
    h = np.clip(h, size.h_min, size.h_max)
    return axes, h.reshape([len(a) for a in axes])


def _add_grid_view(gmsh, axes, values) -> int:
    """A list-based scalar hexahedron view of the tabulated size (gmsh's PostView field)."""
    ax, ay, az = axes
    nx, ny, nz = len(ax) - 1, len(ay) - 1, len(az) - 1
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    i, j, k = i.ravel(), j.ravel(), k.ravel()
    corners = [(a, b, c) for c in (0, 1) for a, b in ((0, 0), (1, 0), (1, 1), (0, 1))]
    X = np.stack([ax[i + a] for a, _, _ in corners], axis=1)
    Y = np.stack([ay[j + b] for _, b, _ in corners], axis=1)
    Z = np.stack([az[k + c] for _, _, c in corners], axis=1)
    V = np.stack([values[i + a, j + b, k + c] for a, b, c in corners], axis=1)
    data = np.hstack([X, Y, Z, V]).ravel()
    view = gmsh.view.add("size")
    gmsh.view.addListData(view, "SH", len(i), data)
    return view


# ----------------------------------------------------------------------------- the solid
def _wedge_shell(occ, design: Design, z0: float, z1: float, domain: Domain) -> int:
    """The tube r_inner..r_outer from z0 to z1, cut to the domain's angular range."""
    h = z1 - z0
    if domain.phi_span is None:
        outer = occ.addCylinder(0, 0, z0, 0, 0, h, design.r_outer)
    else:
        ang = domain.phi_span * math.pi / design.pores
        outer = occ.addCylinder(0, 0, z0, 0, 0, h, design.r_outer, angle=ang)
        if domain.phi_start:
            occ.rotate([(3, outer)], 0, 0, 0, 0, 0, 1, domain.phi_start * math.pi / design.pores)
    bore = occ.addCylinder(0, 0, z0 - 1.0, 0, 0, h + 2.0, design.r_inner)
    out, _ = occ.cut([(3, outer)], [(3, bore)])
    return out[0][1]


def _overlaps(design: Design, domain: Domain, phi: float, half: float) -> bool:
    """Whether the pore at ``phi`` (angular half-width ``half``) reaches the domain's range."""
    if domain.phi_span is None:
        return True
    a0 = domain.phi_start * math.pi / design.pores
    a1 = a0 + domain.phi_span * math.pi / design.pores
    return phi + half > a0 and phi - half < a1


WALLS = ("one", "eighths")  # the void's wall: one periodic spline surface, or eight patches


def _pieces(xy: np.ndarray) -> list[list[int]]:
    """Sample indices of the contour's eighths, each closed by the next one's first point:
    the pieces between the mirror lines u = k pi/4 (every sample set of
    :func:`~metagen.part.contour.sample_contour` has a vertex on each)."""
    u = np.mod(np.arctan2(xy[:, 1], xy[:, 0]), 2.0 * math.pi)
    k = u / (math.pi / 4.0)
    cuts = np.flatnonzero(np.abs(k - np.round(k)) < 1e-9)
    n = len(xy)
    return [list(range(i, j + 1)) for i, j in zip(cuts, [*cuts[1:], n], strict=True)]


def _void_solid(occ, design: Design, xy: np.ndarray, phi: float, z: float, walls="one") -> int:
    """The void of the pore at ``phi``, ``z``: the ruled solid between its contour's outer
    and inner images. Its wall is one periodic spline surface (``walls = "one"``), or eight
    patches split at the contour's mirror lines (``"eighths"``), where gmsh's surface mesher
    cannot mesh the periodic one (a flower-shaped pore's: see :data:`ATTEMPTS`)."""
    if walls not in WALLS:
        raise ValueError(f"walls must be one of {WALLS}, not {walls!r}")
    lam_out, lam_in = _lams(design, xy)
    n, wires = len(xy), []
    for lam in (lam_out, lam_in):
        P = _void_points(design, xy, np.array(lam), phi, z)
        tags = [occ.addPoint(*p) for p in P]
        if walls == "one":
            curves = [occ.addSpline(tags + [tags[0]])]
        else:
            curves = [occ.addSpline([tags[i % n] for i in piece]) for piece in _pieces(xy)]
        wires.append(occ.addCurveLoop(curves))
    vol = occ.addThruSections(wires, makeSolid=True, makeRuled=True)
    return [t for d, t in vol if d == 3][0]


def _build_solid(
    gmsh, design: Design, domain: Domain, carve: bool = True, walls: str = "one"
) -> tuple[int, float, float, float]:
    """The domain's solid (the plain tube when not ``carve``; the voids' walls as
    ``walls``, see :func:`_void_solid`); returns (volume tag, z_lo, z_top, z_mid)."""
    occ = gmsh.model.occ
    p = design.pitch_z
    lat_lo, lat_hi = -0.5 * p, design.lattice_height - 0.5 * p
    z_mid = 0.5 * design.h0
    z_top = lat_hi + (design.clamp_height if design.clamps else 0.0)
    z_bot = lat_lo - (design.clamp_height if design.clamps else 0.0)
    z_lo = z_mid if domain.upper_half else z_bot
    lattice = _wedge_shell(occ, design, max(z_lo, lat_lo), lat_hi, domain)
    xy = _contour_samples(design)
    voids = []
    reach = float(np.abs(xy[:, 1]).max()) * _lams(design, xy)[0]
    half = math.atan2(float(np.abs(xy[:, 0]).max()), design.r_outer) + 1e-3  # angular extent
    for phi, z, _j in _pores_near(design, domain) if carve else []:
        if z + reach < z_lo or z - reach > lat_hi or not _overlaps(design, domain, phi, half):
            continue  # a void the domain does not reach costs the boolean time
        voids.append((3, _void_solid(occ, design, xy, phi, z, walls)))
    if voids:
        carved, _ = occ.cut([(3, lattice)], voids)
        parts = [d for d in carved if d[0] == 3]
    else:
        parts = [(3, lattice)]
    if design.clamps:
        parts.append((3, _wedge_shell(occ, design, lat_hi, z_top, domain)))
        if not domain.upper_half:
            parts.append((3, _wedge_shell(occ, design, z_bot, lat_lo, domain)))
    if len(parts) > 1:
        fused, _ = occ.fuse(parts[:1], parts[1:])
        parts = [d for d in fused if d[0] == 3]
    occ.synchronize()
    if len(parts) != 1:
        raise MeshingError(
            f"the carved domain ({domain.name}) came out as {len(parts)} solids, not one: "
            "pores cut a ligament through"
        )
    return parts[0][1], z_lo, z_top, z_mid


def _classify(gmsh, design: Design, domain: Domain, vol: int, z_lo, z_top):
    """Surface tags of each boundary group and the angular cuts' angles."""
    groups: dict[str, list[int]] = {"top": [], "bottom": [], "zmid": [], "phi0": [], "phi1": []}
    planes = {}
    n = design.pores
    if domain.phi_span is not None:
        for key, m in (("phi0", domain.phi_start), ("phi1", domain.phi_start + domain.phi_span)):
            planes[key] = (m * math.pi / n, m % 2 == 0)
    for _d, s in gmsh.model.getBoundary([(3, vol)], oriented=False):
        # planes by their normal and centre (OCC's bounding boxes carry a tolerance)
        if gmsh.model.getType(2, s) != "Plane":
            continue
        c = np.array(gmsh.model.occ.getCenterOfMass(2, s))
        nrm = np.array(gmsh.model.getNormal(s, [0.5, 0.5]))
        if abs(abs(nrm[2]) - 1.0) < 1e-9:
            if abs(c[2] - z_top) < 1e-6:
                groups["top"].append(s)
            elif abs(c[2] - z_lo) < 1e-6:
                groups["zmid" if domain.upper_half else "bottom"].append(s)
            continue
        for key, (ang, _pore) in planes.items():
            pn = np.array([-math.sin(ang), math.cos(ang), 0.0])
            on = abs(np.dot(c, pn)) < 1e-6 and np.dot(c[:2], pn[[1, 0]] * [1, -1]) > 0
            if on and abs(abs(np.dot(nrm, pn)) - 1.0) < 1e-9:
                groups[key].append(s)
    need = ["top", "zmid" if domain.upper_half else "bottom", *planes]
    missing = [k for k in need if not groups[k]]
    if missing:
        raise MeshingError(
            f"the carved domain ({domain.name}) has no {', '.join(missing)} face: a pore or the "
            "boolean took it away, so its boundary conditions cannot be set"
        )
    return groups, planes


@contextlib.contextmanager
def _session():
    """One gmsh model, quiet and single-threaded (the machine is shared), always finalized."""
    import gmsh

    with _GMSH_LOCK:
        gmsh.initialize(interruptible=False)
        try:
            gmsh.option.setNumber("General.Terminal", 0)
            gmsh.option.setNumber("General.NumThreads", 1)
            gmsh.model.add("metagen-fe")
            yield gmsh
        finally:
            gmsh.finalize()


# Where gmsh fails on a valid design, its surface mesh of the pore walls is at fault:
# - at a deep notch (b = 0.36 with a = -0.18, say) a wall's facets cut through the segments
#   of the wall facing it: "a segment and a facet intersect" (HXT: "HXT 3D mesh failed");
# - on flower-shaped pores (b 0.35 to 0.42) the surface mesher stalls on the wall's one
#   periodic spline surface, or says "Impossible to mesh periodic surface" (17 of the 255
#   designs of the sweep over the search domain failed every attempt on that surface).
# Each attempt below runs in a fresh session (a model whose 3D mesh failed once meshes to
# nothing afterwards). The wall split into eight patches at the contour's mirror lines
# (:func:`_void_solid`) meshed the notch design and 13 of the 17 at their first size, three
# at 0.6-0.85 and the last at 0.35 (a = -0.015, b = 0.404: its teeth end in tips 7 um in
# radius), so it comes second; gmsh's Delaunay, which recovers the boundary its own way,
# then the walls' size per radius of curvature scaled down (finer only, so no accuracy is
# given up). A design that meshes at the first attempt meshes exactly as before.
ATTEMPTS = (
    (1.0, 10, "HXT", "one"),
    (1.0, 10, "HXT", "eighths"),
    (1.0, 1, "Delaunay", "one"),
    (1.0, 1, "Delaunay", "eighths"),
    *((f, 10, "HXT", "eighths") for f in (0.85, 0.7, 0.6, 0.5, 0.42, 0.35)),
)  # (wall size factor, Algorithm3D, name, walls), in order


def _attempt(name: str, factor: float, walls: str) -> str:
    """An attempt's name in reports: "HXT with the walls' size x0.85", "... in eighths"."""
    where = " in eighths, size" if walls == "eighths" else "' size"
    return f"{name} with the walls{where} x{factor:g}"


class _MesherFailed(MeshingError):
    """gmsh's mesher (not the geometry kernel) gave up: another attempt may succeed."""


def _generate(gmsh, size: MeshSize, algorithm_3d: int = 10) -> None:
    """Mesh the model in 3D; :class:`_MesherFailed` with gmsh's reason if it fails or
    produces no tetrahedra."""
    try:
        _generate_with(gmsh, size, algorithm_3d)
        if not len(gmsh.model.mesh.getElementsByType(11)[0]):  # 10-node tetrahedra
            raise RuntimeError("no tetrahedra")
    except Exception as exc:  # gmsh raises plain Exceptions carrying its log line
        raise _MesherFailed(str(exc)) from exc


def _mesh_once(design, domain, size: MeshSize, carve: bool, algorithm_3d: int, walls="one"):
    """One gmsh session: the solid, its boundary groups, the size field, the mesh.
    Returns (raw mesh, planes, z_top, z_mid)."""
    with _session() as gmsh:
        try:
            vol, z_lo, z_top, z_mid = _build_solid(gmsh, design, domain, carve, walls)
        except MeshingError:
            raise
        except Exception as exc:
            raise MeshingError(
                f"gmsh's OpenCASCADE kernel could not build the part: {exc}"
            ) from exc
        groups_s, planes = _classify(gmsh, design, domain, vol, z_lo, z_top)
        lo, hi = np.array(gmsh.model.getBoundingBox(3, vol)).reshape(2, 3)
        axes, vals = size_field(design, domain, size, (lo - 0.3, hi + 0.3), carve)
        view = _add_grid_view(gmsh, axes, vals)
        fld = gmsh.model.mesh.field.add("PostView")
        gmsh.model.mesh.field.setNumber(fld, "ViewTag", view)
        gmsh.model.mesh.field.setAsBackgroundMesh(fld)
        _generate(gmsh, size, algorithm_3d)
        return _extract(gmsh, vol, groups_s), planes, z_top, z_mid


# gmsh's mesher can run on for minutes on a hard model (the sweep over the search domain met
# two: the surface mesher of a near-touching wall), and nothing in its API interrupts it
# from another thread. So each attempt runs in a forked child with a time limit; an
# attempt past it is killed and counts as a failed attempt (the next one gets its turn).
# A normal attempt takes 2-15 s here at the coarse and default levels (4 layers); the limit
# grows with the layers and with the element count a finer level asks for. A gmsh abort in
# the child cannot take the caller down.
MESH_TIME_LIMIT_S = 60.0


def mesh_time_limit(design, size: MeshSize) -> float:
    """Seconds one meshing attempt of ``design`` at ``size`` may take (see above)."""
    finer = (MeshSize().h_max / size.h_max) ** 3
    return MESH_TIME_LIMIT_S * max(1.0, design.layers / 4.0) * max(1.0, finer)


def _quiet(fn):
    """``fn()`` with this process's stdout and stderr on the null device (call it in a
    forked child only): gmsh's 3D meshers print their failures ("Found two overlapping
    facets", "PLC Error: ...") straight to the C streams, whatever General.Terminal says.
    The reason reaches the user in the exception, once, as part of the attempt's report."""
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    os.dup2(null, 2)
    return fn()


def _mesh_limited(design, domain, size, carve, algorithm_3d, limit=None, walls="one"):
    """:func:`_mesh_once` in a forked child (:class:`~metagen.fe.forked.Forked`), killed
    after ``limit`` seconds (:func:`mesh_time_limit`): :class:`_MesherFailed` then, as for
    a failed attempt."""
    from .forked import Forked

    limit = mesh_time_limit(design, size) if limit is None else limit
    status, payload = Forked(
        lambda: _quiet(lambda: _mesh_once(design, domain, size, carve, algorithm_3d, walls))
    ).result(limit)
    if status == "ok":
        return payload
    if status == "timeout":
        raise _MesherFailed(f"gmsh did not finish within {limit:g} s")
    if status == "died":
        raise _MesherFailed("gmsh stopped the meshing process")
    if isinstance(payload, MeshingError):
        raise payload
    raise MeshingError(f"meshing failed: {type(payload).__name__}: {payload}")


def _generate_with(gmsh, size: MeshSize, algorithm_3d: int) -> None:
    for key, val in (
        ("Mesh.MeshSizeExtendFromBoundary", 0),
        ("Mesh.MeshSizeFromPoints", 0),
        ("Mesh.MeshSizeFromCurvature", 0),
        ("Mesh.MeshSizeMax", size.h_max),
        ("Mesh.MeshSizeMin", size.h_min),
        ("Mesh.Algorithm", 6),
        ("Mesh.Algorithm3D", algorithm_3d),
        ("Mesh.MaxNumThreads3D", 1),
        ("Mesh.ElementOrder", 2),
        # straight second-order elements: the mid-edge nodes on the walls are moved onto the
        # exact surfaces afterwards (_curve_walls), which is faster and more exact than gmsh
        # projecting them onto the splines; gmsh's high-order optimiser can abort the process
        # on a hard case, so folded curved elements are straightened by _untangle instead
        ("Mesh.SecondOrderLinear", 1),
        ("Mesh.HighOrderOptimize", 0),
        ("Mesh.Optimize", 1),
        ("Mesh.LcIntegrationPrecision", LC_INTEGRATION_PRECISION),
    ):
        gmsh.option.setNumber(key, val)
    gmsh.model.mesh.generate(3)


def _finish(raw, what: str, walls: list | None):
    nodes, tets, groups = raw
    if len(tets) == 0:
        raise MeshingError(f"gmsh produced no tetrahedra for {what}")
    if walls:
        nodes = _curve_walls(nodes, tets, walls)
    nodes, straightened = _untangle(nodes, tets)
    return nodes, tets, groups, {"straightened": straightened}


def mesh_design(
    design: Design,
    domain: Domain = REDUCED,
    size: MeshSize | None = None,
    curved: bool = True,
    carve: bool = True,
) -> FEMesh:
    """Build the domain's solid with gmsh's OpenCASCADE kernel and mesh it with 10-node
    tetrahedra (mid-edge nodes on the exact surfaces when ``curved``). ``carve = False``
    meshes the plain tube of the same size (the closed-form checks).

    Raises :class:`MeshingError` with gmsh's reason when the kernel or the mesher fails.
    """
    size = size or MeshSize()
    domain.validate(design)
    what = f"{domain.name} of the design"
    if carve:
        thin = design.thinnest_ligament
        if thin < MIN_LIGAMENT_MM:
            raise MeshingError(
                f"the design's thinnest ligament is {thin:.3g} mm (at the bore), below the "
                f"{MIN_LIGAMENT_MM:g} mm the FE tier meshes (and far below what the printer "
                "resolves): make the pores smaller (c) or the wall thinner"
            )
        # hinges thinner than the level's floor still get `across` elements
        size = replace(size, h_min=min(size.h_min, thin / size.across))
    t0 = time.perf_counter()
    failures, timed_out = [], set()  # the wall representations whose mesher ran on
    # a plain tube has no voids: only the 3D algorithms to try
    tries = ATTEMPTS if carve else [t for t in ATTEMPTS if t[0] == 1.0 and t[3] == "one"]
    for factor, code, name, walls in tries:
        label = _attempt(name, factor, walls)
        if walls in timed_out and factor < 1.0:  # finer walls only take longer
            failures.append(f"{label}: not tried (timed out)")
            continue
        trial = replace(size, curvature=size.curvature * factor)
        try:
            raw, planes, z_top, z_mid = _mesh_limited(
                design, domain, trial, carve, code, walls=walls
            )
        except _MesherFailed as exc:
            if "did not finish within" in str(exc):
                timed_out.add(walls)
            failures.append(f"{label}: {exc}")
            continue
        size, algorithm = trial, name
        break
    else:
        raise MeshingError(f"gmsh could not mesh {what}: " + "; ".join(failures))
    nodes, tets, groups, info = _finish(
        raw, what, _walls(design, domain, carve) if curved else None
    )
    info.update(algorithm_3d=algorithm, wall_size_repair=factor, wall_surfaces=walls)
    info["attempts_failed"] = failures
    return FEMesh(
        nodes,
        tets,
        groups,
        planes,
        domain,
        size,
        z_top,
        z_mid,
        seconds=time.perf_counter() - t0,
        info=info,
    )


def mesh_bar(radius: float, length: float, h: float, curved: bool = True) -> FEMesh:
    """A solid circular bar 0 <= z <= length, uniform element size ``h`` (the buckling
    check against Euler-Timoshenko); groups ``bottom`` and ``top``, no symmetry cuts."""
    t0 = time.perf_counter()
    size = MeshSize(across=1.0, h_min=h, h_max=h)
    with _session() as gmsh:
        vol = gmsh.model.occ.addCylinder(0, 0, 0, 0, 0, length, radius)
        gmsh.model.occ.synchronize()
        surf: dict[str, list[int]] = {"top": [], "bottom": []}
        for _d, s in gmsh.model.getBoundary([(3, vol)], oriented=False):
            z0, z1 = gmsh.model.getBoundingBox(2, s)[2::3]
            if abs(z1 - z0) < GEOM_TOL_MM:
                surf["top" if z0 > 0.5 * length else "bottom"].append(s)
        try:
            _generate(gmsh, size)
        except _MesherFailed as exc:
            raise MeshingError(f"gmsh could not mesh the bar: {exc}") from exc
        raw = _extract(gmsh, vol, surf)
    nodes, tets, groups, info = _finish(raw, "the bar", [_Cylinder(radius)] if curved else None)
    return FEMesh(
        nodes,
        tets,
        groups,
        {},
        Domain(0, None, False),
        size,
        length,
        0.5 * length,
        seconds=time.perf_counter() - t0,
        info=info,
    )


_EDGES = np.array([[0, 1], [1, 2], [0, 2], [0, 3], [1, 3], [2, 3]])  # skfem's local edges 4..9
# each face's vertices and its mid-edge nodes (skfem's local numbering)
_FACES = [
    ((0, 1, 2), (4, 5, 6)),
    ((0, 1, 3), (4, 8, 7)),
    ((0, 2, 3), (6, 9, 7)),
    ((1, 2, 3), (5, 9, 8)),
]
ON_WALL_MM = 0.01  # a vertex this close to an exact wall is on it (the splines are within 2 um)


class _Cylinder:
    """The wall r = radius about the z axis."""

    def __init__(self, radius: float):
        self.radius = radius

    def distance(self, P: np.ndarray) -> np.ndarray:
        return np.abs(np.hypot(P[:, 0], P[:, 1]) - self.radius)

    def project(self, P: np.ndarray) -> np.ndarray:
        r = np.hypot(P[:, 0], P[:, 1])
        out = P.copy()
        out[:, :2] *= (self.radius / r)[:, None]
        return out


class _PoreWall:
    """The cone of one pore: lam (R n + x t) + (z + lam y) e_z over the exact contour. A point
    keeps its ray parameter lam and its polar angle u about the pore's centre in the plane
    lam; projecting sets its polar radius to s(u) (which keeps the pore's own mirror planes)."""

    def __init__(self, design: Design, phi: float, z: float):
        self.d, self.z = design, z
        self.n = np.array([math.cos(phi), math.sin(phi), 0.0])
        self.t = np.array([-math.sin(phi), math.cos(phi), 0.0])

    def _local(self, P):
        lam = (P @ self.n) / self.d.r_outer
        x, y = (P @ self.t) / lam, (P[:, 2] - self.z) / lam
        return lam, x, y

    def distance(self, P: np.ndarray) -> np.ndarray:
        lam, x, y = self._local(P)
        s = s_of_u(np.arctan2(y, x), self.d.a, self.d.b, self.d.c)
        return np.abs(np.hypot(x, y) - s) * np.abs(lam)

    def project(self, P: np.ndarray) -> np.ndarray:
        lam, x, y = self._local(P)
        u = np.arctan2(y, x)
        s = s_of_u(u, self.d.a, self.d.b, self.d.c)
        x, y = s * np.cos(u), s * np.sin(u)
        R = self.d.r_outer
        return (
            (lam * R)[:, None] * self.n
            + (lam * x)[:, None] * self.t
            + np.column_stack([np.zeros_like(lam), np.zeros_like(lam), self.z + lam * y])
        )


def _walls(design: Design, domain: Domain, carve: bool) -> list:
    walls: list = [_Cylinder(design.r_outer), _Cylinder(design.r_inner)]
    if carve:
        xy = _contour_samples(design)
        half = math.atan2(float(np.abs(xy[:, 0]).max()), design.r_outer) + 1e-3
        for phi, z, _j in _pores_near(design, domain):
            if _overlaps(design, domain, phi, half):
                walls.append(_PoreWall(design, phi, z))
    return walls


def _curve_walls(nodes: np.ndarray, tets: np.ndarray, walls: list, rounds: int = 4):
    """Move the mid-edge nodes of the boundary faces onto the exact curved walls.

    A boundary face lies on the wall that holds its three vertices; a mid-edge node goes onto
    every wall its boundary faces lie on (two at an edge where a pore meets a cylinder: then
    alternate projections, which converge there as the walls cross at a clear angle). Planes
    need nothing: a chord of a plane stays in it, and both projections keep the planes of
    the cut (pore mid-planes and the half pores' flat faces included)."""
    fv = np.vstack([tets[:, list(v)] for v, _m in _FACES])
    fm = np.vstack([tets[:, list(m)] for _v, m in _FACES])
    _, inv, cnt = np.unique(np.sort(fv, axis=1), axis=0, return_inverse=True, return_counts=True)
    bnd = cnt[inv.ravel()] == 1
    fv, fm = fv[bnd], fm[bnd]
    verts = np.unique(fv)
    on = np.zeros((len(walls), len(nodes)), dtype=bool)
    for k, w in enumerate(walls):
        on[k, verts] = w.distance(nodes[verts]) < ON_WALL_MM
    face_on = on[:, fv].all(axis=2)  # (walls, faces)
    # a mid node's walls: the union over its boundary faces
    mid_walls = np.zeros((len(walls), len(nodes)), dtype=bool)
    for k in range(len(walls)):
        if face_on[k].any():
            mid_walls[k, np.unique(fm[face_on[k]])] = True
    out = nodes.copy()
    moving = np.flatnonzero(mid_walls.any(axis=0))
    for _ in range(rounds):
        for k, w in enumerate(walls):
            idx = moving[mid_walls[k, moving]]
            if len(idx):
                out[idx] = w.project(out[idx])
    return out


def min_jacobian_ratio(nodes: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Per element, the smallest Jacobian determinant over the vertices, edge midpoints and
    quadrature points of the quadratic map, over the straight element's."""
    from skfem import ElementTetP2

    from .elasticity import reference_gradients

    pts = np.vstack([ElementTetP2.doflocs, [[0.25, 0.25, 0.25]]])
    el = ElementTetP2()
    dN = np.stack([np.asarray(el.lbasis(pts.T, i)[1]).T for i in range(10)], axis=1)
    dq, _ = reference_gradients(2)
    dN = np.concatenate([dN, dq], axis=0)
    X = nodes[tets]
    # J[e, q] = X[e]^T dN[q] by a batched product, its determinant written out: 0.04 s on
    # the default mesh against 0.11-0.16 s for einsum and numpy's LU determinant (same to 3e-16)
    J = np.swapaxes(X, 1, 2)[:, None] @ dN[None]
    det = (
        J[..., 0, 0] * (J[..., 1, 1] * J[..., 2, 2] - J[..., 1, 2] * J[..., 2, 1])
        - J[..., 0, 1] * (J[..., 1, 0] * J[..., 2, 2] - J[..., 1, 2] * J[..., 2, 0])
        + J[..., 0, 2] * (J[..., 1, 0] * J[..., 2, 1] - J[..., 1, 1] * J[..., 2, 0])
    )
    v = X[:, :4]
    lin = np.einsum("ei,ei->e", np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), v[:, 3] - v[:, 0])
    return det.min(axis=1) / lin


def _untangle(nodes: np.ndarray, tets: np.ndarray, floor: float = 0.2, rounds: int = 8):
    """Straighten the edges of curved elements whose Jacobian goes below ``floor`` of the
    straight element's (gmsh curves the mid-edge nodes onto the surface; in a thin ligament
    or on a sharp lobe that can fold an element). Returns the nodes and how many elements
    were straightened. A straight element with a negative volume is an error."""
    nodes = nodes.copy()
    v = nodes[tets[:, :4]]
    lin = np.einsum("ei,ei->e", np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), v[:, 3] - v[:, 0])
    if np.any(lin <= 0.0):
        raise MeshingError(f"gmsh produced {int(np.sum(lin <= 0))} inverted tetrahedra")
    done = np.zeros(len(tets), dtype=bool)
    for _ in range(rounds):
        bad = min_jacobian_ratio(nodes, tets) < floor
        if not bad.any():
            return nodes, int(done.sum())
        done |= bad
        mids = tets[bad][:, 4:]
        ends = tets[bad][:, _EDGES]  # (b, 6, 2)
        nodes[mids.ravel()] = 0.5 * (nodes[ends[..., 0]] + nodes[ends[..., 1]]).reshape(-1, 3)
    raise MeshingError("curved elements stay folded after straightening; mesh finer")


def _extract(gmsh, vol: int, groups_s: dict[str, list[int]]):
    tags, coords, _ = gmsh.model.mesh.getNodes()
    coords = np.asarray(coords).reshape(-1, 3)
    etags, enodes = gmsh.model.mesh.getElementsByType(11, vol)
    enodes = np.asarray(enodes, dtype=np.int64).reshape(-1, 10)
    lookup = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
    lookup[tags] = np.arange(len(tags))
    conn = lookup[enodes]
    used = np.unique(conn)
    remap = np.full(len(tags), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    tets = remap[conn][:, _GMSH_TO_SKFEM]
    nodes = coords[used]
    groups = {}
    for key, surfs in groups_s.items():
        idx = []
        for s in surfs:
            ntags, _, _ = gmsh.model.mesh.getNodes(2, s, includeBoundary=True)
            idx.append(remap[lookup[np.asarray(ntags, dtype=np.int64)]])
        groups[key] = np.unique(np.concatenate(idx)) if idx else np.zeros(0, dtype=np.int64)
    return nodes, tets, groups
