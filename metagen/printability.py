"""Will it print? Checks of a mesh against a printer profile (numpy, trimesh, design).

Mesh checks run on the mesh exactly as exported (float32 positions, ``process=False``):
watertight, consistently wound, one body, no enclosed cavity (a closed inner shell would trap
resin), fits the build volume. The ligament check compares the design's analytic ligaments
(both kinds, both surfaces) with the profile's limits: error below ``ligament_error``, warning
below ``ligament_warning``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .design import Design, PrinterProfile


@dataclass(frozen=True)
class MeshStats:
    triangles: int
    vertices: int
    volume_mm3: float
    surface_area_mm2: float
    bodies: int
    cavities: int
    euler_number: int
    genus: int
    watertight: bool
    winding_consistent: bool
    bbox_min: tuple[float, float, float]
    bbox_max: tuple[float, float, float]

    @property
    def extent(self) -> tuple[float, float, float]:
        return tuple(float(b - a) for a, b in zip(self.bbox_min, self.bbox_max, strict=True))

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["bbox_min"], d["bbox_max"] = list(self.bbox_min), list(self.bbox_max)
        d["extent"] = list(self.extent)
        d["resin_ml"] = self.volume_mm3 / 1000.0
        return d


def mesh_stats(mesh) -> MeshStats:
    """Topology and measures of a trimesh mesh, bodies and cavities included."""
    from trimesh.graph import connected_components

    labels = np.zeros(len(mesh.faces), dtype=np.int64)
    comps = connected_components(mesh.face_adjacency, nodes=np.arange(len(mesh.faces)))
    for i, comp in enumerate(comps):
        labels[comp] = i
    # signed volume of each body: a closed shell wound inward (negative) is a cavity
    tri = mesh.triangles.astype(np.float64)
    signed = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
    body_vol = np.bincount(labels, weights=signed, minlength=len(comps))
    bodies = int((body_vol > 0).sum())
    cavities = int((body_vol < 0).sum())
    euler = int(mesh.euler_number)
    genus = (2 * max(bodies, 1) - euler) // 2 if cavities == 0 else -1
    lo, hi = mesh.bounds
    return MeshStats(
        triangles=len(mesh.faces),
        vertices=len(mesh.vertices),
        volume_mm3=float(signed.sum()),
        surface_area_mm2=float(mesh.area),
        bodies=bodies,
        cavities=cavities,
        euler_number=euler,
        genus=int(genus),
        watertight=bool(mesh.is_watertight),
        winding_consistent=bool(mesh.is_winding_consistent),
        bbox_min=tuple(float(x) for x in lo),
        bbox_max=tuple(float(x) for x in hi),
    )


@dataclass(frozen=True)
class Printability:
    """The verdict: ``errors`` stop a build (unless forced), ``warnings`` are recorded."""

    printer: str
    errors: tuple[str, ...] = field(default_factory=tuple)
    warnings: tuple[str, ...] = field(default_factory=tuple)
    checks: dict = field(default_factory=dict)

    @property
    def verdict(self) -> str:
        return "error" if self.errors else "warning" if self.warnings else "ok"

    @property
    def printable(self) -> bool:
        return not self.errors

    def to_dict(self) -> dict:
        return {
            "printer": self.printer,
            "verdict": self.verdict,
            "printable": self.printable,
            "errors": list(self.errors),
            "warnings": list(self.warnings),
            "checks": self.checks,
        }


def check_mesh(stats: MeshStats, printer: PrinterProfile) -> tuple[list, list, dict]:
    """Errors, warnings and the raw checks that concern the mesh alone."""
    errors, warnings = [], []
    if not stats.watertight:
        errors.append("the mesh is not watertight (open edges): the slicer cannot fill it")
    if not stats.winding_consistent:
        errors.append("the triangles are not consistently wound: normals flip across edges")
    if stats.bodies != 1:
        errors.append(f"the mesh has {stats.bodies} bodies, expected one connected solid")
    if stats.cavities:
        errors.append(
            f"{stats.cavities} enclosed cavit{'y' if stats.cavities == 1 else 'ies'}"
            " would trap liquid resin"
        )
    fits = printer.fits(stats.extent)
    if not fits:
        ext = " x ".join(f"{e:.1f}" for e in stats.extent)
        bv = " x ".join(f"{b:g}" for b in printer.build_volume)
        errors.append(f"the part ({ext} mm) does not fit the build volume ({bv} mm)")
    checks = {
        "watertight": stats.watertight,
        "winding_consistent": stats.winding_consistent,
        "bodies": stats.bodies,
        "enclosed_cavities": stats.cavities,
        "fits_build_volume": fits,
        "build_volume_mm": list(printer.build_volume),
        "resin_ml": stats.volume_mm3 / 1000.0,
    }
    return errors, warnings, checks


def ligament_findings(design: Design, printer: PrinterProfile) -> tuple[list, list, dict]:
    """Errors and warnings from the analytic ligaments, circumferential and axial, both walls."""
    errors, warnings, found = [], [], {}
    for surface, lig in (("outer", design.ligaments_outer), ("inner", design.ligaments_inner)):
        for kind in ("circumferential", "axial"):
            w = getattr(lig, f"{kind}_hinge")
            found[f"{kind}_{surface}_mm"] = w
            what = f"the thinnest {kind} ligament at the {surface} surface is {w:.3f} mm"
            if w < printer.ligament_error:
                errors.append(f"{what}, below the printer's minimum {printer.ligament_error:g} mm")
            elif w < printer.ligament_warning:
                warnings.append(
                    f"{what}, below the recommended {printer.ligament_warning:g} mm"
                    " (it may print, as the paper's 0.33 mm hinges did; check it)"
                )
    found["thinnest_mm"] = design.thinnest_ligament
    found["error_below_mm"] = printer.ligament_error
    found["warning_below_mm"] = printer.ligament_warning
    return errors, warnings, found


def assess(design: Design, stats: MeshStats, printer: PrinterProfile) -> Printability:
    """The full verdict for a built part."""
    e1, w1, mesh_checks = check_mesh(stats, printer)
    e2, w2, lig = ligament_findings(design, printer)
    if stats.genus != design.expected_genus:
        e1.append(f"the mesh has genus {stats.genus}, the design expects {design.expected_genus}")
    checks = {**mesh_checks, "genus": stats.genus, "ligaments": lig}
    return Printability(printer.name, tuple(e1 + e2), tuple(w1 + w2), checks)


def _barycentric_points(tri: np.ndarray, spacing: float):
    """Points on each triangle about ``spacing`` apart, rows along its longest edge (so a
    long sliver costs what its area costs): (points, owner index)."""
    e = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2)
    longest = np.argmax(e, axis=1)
    roll = (np.arange(3)[None, :] + longest[:, None]) % 3
    t = np.take_along_axis(tri, roll[:, :, None], axis=1)
    base = t[:, 1] - t[:, 0]
    length = np.linalg.norm(base, axis=1)
    height = np.linalg.norm(np.cross(base, t[:, 2] - t[:, 0]), axis=1) / np.maximum(length, 1e-300)
    n_a = np.ceil(length / spacing).astype(np.int64) + 1
    n_b = np.ceil(height / spacing).astype(np.int64) + 1
    counts = n_a * n_b
    owner = np.repeat(np.arange(len(t)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    a = (local % n_a[owner]) / np.maximum(n_a[owner] - 1, 1)
    b = (local // n_a[owner]) / np.maximum(n_b[owner] - 1, 1)
    p0, p1, p2 = t[owner, 0], t[owner, 1], t[owner, 2]
    pts = (1 - b)[:, None] * ((1 - a)[:, None] * p0 + a[:, None] * p1) + b[:, None] * p2
    return pts, owner


def _exit_distance(o, d, tri):
    """Moller-Trumbore: distance along d from o to each paired triangle (inf if missed)."""
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    pvec = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    good = np.abs(det) > 1e-14
    inv = np.where(good, 1.0 / np.where(good, det, 1.0), 0.0)
    tvec = o - v0
    u = np.einsum("ij,ij->i", tvec, pvec) * inv
    qvec = np.cross(tvec, e1)
    v = np.einsum("ij,ij->i", d, qvec) * inv
    t = np.einsum("ij,ij->i", e2, qvec) * inv
    hit = good & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
    return np.where(hit, t, np.inf)


def thinnest_wall(
    mesh, search_mm: float = 1.0, opposite: float = 0.5, fine_mm: float = 0.05
) -> dict:
    """The thinnest wall measured on the mesh itself, by rays cast inward from its surface.

    A ray leaves the material through the far side of its wall; only facets facing roughly
    the other way (normals more than 120 degrees apart, ``opposite`` = 0.5) count as that far
    side, since at a convex edge a ray from a small facet would otherwise "exit" through its
    neighbour a hair away. First every facet's centroid casts a ray against the facets near it
    (a k-d tree of points on every facet, so long slivers are found near any of their points);
    then the facets within 1.5x of the thinnest wall so found cast again from points
    ``fine_mm`` apart over them, where the thinnest spot is (a hinge sits at a facet's edge,
    not at its centroid). Walls thicker than ``search_mm`` are reported as such.
    """
    from scipy.spatial import cKDTree

    tri = np.asarray(mesh.triangles, dtype=np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(n, axis=1)
    ok = area2 > 1e-12
    n[ok] /= area2[ok, None]
    cen = tri.mean(axis=1)
    spacing = 0.5 * search_mm
    proxies, owner = _barycentric_points(tri, spacing)
    near = cKDTree(cen).query_ball_tree(cKDTree(proxies), search_mm + spacing)
    lens = np.fromiter((len(x) for x in near), dtype=np.int64, count=len(near))
    none = {
        "thinnest_mm": float("inf"),
        "at": None,
        "rays": int(ok.sum()),
        "searched_mm": search_mm,
    }
    if not lens.sum():
        return none
    src = np.repeat(np.arange(len(tri)), lens)
    dst = owner[np.fromiter((q for x in near for q in x), dtype=np.int64, count=int(lens.sum()))]
    pair = np.unique(src * len(tri) + dst)
    src, dst = pair // len(tri), pair % len(tri)
    keep = ok[src] & ok[dst] & (np.einsum("ij,ij->i", n[src], n[dst]) < -opposite)
    src, dst = src[keep], dst[keep]
    t = _exit_distance(cen[src], -n[src], tri[dst])
    if not np.isfinite(t).any() or t.min() > search_mm:
        return none
    # refine where it matters: the facets within 1.5x of the thinnest centroid wall
    thin = np.unique(src[t <= min(search_mm, 1.5 * t.min())])
    # the second pass: dense origins on the thin facets, each against its facet's candidates
    pts, own = _barycentric_points(tri[thin], fine_mm)
    own = thin[own]
    order = np.argsort(src, kind="stable")
    src_s, dst_s = src[order], dst[order]
    first = np.searchsorted(src_s, own)
    count = np.searchsorted(src_s, own, side="right") - first
    rep = np.repeat(np.arange(len(own)), count)
    idx = np.repeat(first, count) + (
        np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    )
    t2 = _exit_distance(pts[rep], -n[own[rep]], tri[dst_s[idx]])
    i = int(np.argmin(t2))
    if not np.isfinite(t2[i]):
        return none
    return {
        "thinnest_mm": float(t2[i]),
        "at": [float(x) for x in pts[rep[i]]],
        "rays": int(ok.sum()) + len(pts),
        "searched_mm": search_mm,
    }


def check_file(mesh, printer: PrinterProfile) -> Printability:
    """The verdict for any mesh about to be printed (ours or not): the mesh checks plus the
    thinnest wall measured on the mesh against the profile's ligament limits."""
    stats = mesh_stats(mesh)
    errors, warnings, checks = check_mesh(stats, printer)
    wall = thinnest_wall(mesh)
    w = wall["thinnest_mm"]
    if w < printer.ligament_error:
        errors.append(
            f"the thinnest wall measured on the mesh is {w:.3f} mm, below the "
            f"printer's minimum {printer.ligament_error:g} mm"
        )
    elif w < printer.ligament_warning:
        warnings.append(
            f"the thinnest wall measured on the mesh is {w:.3f} mm, below the "
            f"recommended {printer.ligament_warning:g} mm"
        )
    checks.update(thinnest_wall_mm=w, thinnest_wall_at=wall["at"], mesh=stats.to_dict())
    return Printability(printer.name, tuple(errors), tuple(warnings), checks)
