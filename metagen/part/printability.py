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

from ..design import Design, PrinterProfile
from .walls import DEFAULT_LIMITS, CheckLimits, MeshTooLargeError, thinnest_wall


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
    """Topology and measures of a trimesh mesh, bodies and cavities included.

    Computed from the faces and vertices alone (one sort of the edges, no trimesh caches), with
    trimesh's definitions: an edge is shared when exactly two faces use it, the mesh is
    watertight when every edge is, consistently wound when every shared edge runs opposite ways
    in its two faces, and faces sharing an edge form one connected component. An open
    component is a body (a sheet is material, if not a printable one); a closed one is a body
    when its signed volume is positive, a cavity (a shell wound inward) when negative.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    verts = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
    nf, nv = len(faces), len(verts)
    used = np.zeros(nv, dtype=bool)
    used[faces] = True
    with np.errstate(all="ignore"):  # non-finite vertices give non-finite measures, silently
        tri = verts[faces]
        cross = np.cross(tri[:, 1], tri[:, 2])
        signed = np.einsum("ij,ij->i", tri[:, 0], cross) / 6.0
        area = float(
            np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
            / 2.0
        )
    del tri, cross
    # every face's three directed edges, grouped by their undirected key
    e = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    key = np.minimum(e[:, 0], e[:, 1]) * max(nv, 1) + np.maximum(e[:, 0], e[:, 1])
    order = np.argsort(key, kind="stable")
    sk = key[order]
    del key
    new = np.ones(len(sk), dtype=bool)
    new[1:] = sk[1:] != sk[:-1]
    del sk
    starts = np.flatnonzero(new)
    counts = np.diff(np.append(starts, len(order)))
    n_edges = len(starts)
    pair = starts[counts == 2]  # the shared edges, by their first place in `order`
    first, second = order[pair], order[pair + 1]
    watertight = nf > 0 and bool((counts == 2).all())
    winding = nf > 0 and bool((e[first, 1] == e[second, 0]).all())
    # faces joined across shared edges; a face alone is its own component
    adj = coo_matrix((np.ones(len(pair), dtype=np.int8), (first // 3, second // 3)), shape=(nf, nf))
    n_comp, labels = connected_components(adj, directed=False)
    # a component is closed when each of its edges is used twice within it; shared edges are,
    # so only the edges used once or more than twice can open one
    odd = np.flatnonzero(counts != 2)
    closed = np.ones(n_comp, dtype=bool)
    if len(odd):
        c = counts[odd]
        pos = np.repeat(starts[odd], c) + (np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c))
        lab = labels[order[pos] // 3]
        k, uses = np.unique(np.repeat(odd, c) * n_comp + lab, return_counts=True)
        closed[(k % n_comp)[uses != 2]] = False
    body_vol = np.bincount(labels, weights=signed, minlength=n_comp)
    cavity = closed & (body_vol < 0)
    bodies = int(n_comp - cavity.sum())
    cavities = int(cavity.sum())
    euler = int(used.sum()) - n_edges + nf
    genus = (2 * max(bodies, 1) - euler) // 2 if cavities == 0 else -1
    if used.any():
        lo, hi = verts[used].min(axis=0), verts[used].max(axis=0)
    else:
        lo = hi = np.zeros(3)
    return MeshStats(
        triangles=nf,
        vertices=nv,
        volume_mm3=float(signed.sum()),
        surface_area_mm2=area,
        bodies=bodies,
        cavities=cavities,
        euler_number=euler,
        genus=int(genus),
        watertight=watertight,
        winding_consistent=winding,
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


def _paper_hinge_mm() -> float:
    """The thinnest ligament of the paper's printed part (0.327 mm, at the bore)."""
    return Design().thinnest_ligament


def ligament_findings(design: Design, printer: PrinterProfile) -> tuple[list, list, dict]:
    """Errors and warnings from every thin feature the design has: the analytic ligaments
    (circumferential and axial, both walls), the shell wall r_outer - r_inner and the clamps'
    height; each is the width a slicer sees at its thinnest."""
    errors, warnings, found = [], [], {}
    features = []
    for surface, lig in (("outer", design.ligaments_outer), ("inner", design.ligaments_inner)):
        for kind in ("circumferential", "axial"):
            w = getattr(lig, f"{kind}_hinge")
            found[f"{kind}_{surface}_mm"] = w
            features.append((f"the thinnest {kind} ligament at the {surface} surface", w, True))
    shell = design.r_outer - design.r_inner
    found["shell_wall_mm"] = shell
    features.append(("the shell wall (r_outer - r_inner)", shell, False))
    if design.clamps:
        found["clamp_height_mm"] = design.clamp_height
        features.append(("the O-ring clamps' height", design.clamp_height, False))
    paper = _paper_hinge_mm()
    for what, w, is_ligament in features:
        text = f"{what} is {w:.3f} mm"
        if w < printer.ligament_error:
            errors.append(f"{text}, below the printer's minimum {printer.ligament_error:g} mm")
        elif w < printer.ligament_warning:
            if is_ligament and w >= paper - 1e-9:
                hint = f" (the paper's {paper:.3f} mm hinges printed; check it)"
            else:
                hint = f" (thinner than the {paper:.3f} mm the paper printed: a test print first)"
            warnings.append(f"{text}, below the recommended {printer.ligament_warning:g} mm{hint}")
    found["thinnest_mm"] = min(w for _, w, _ in features)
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


def check_file(
    mesh, printer: PrinterProfile, progress=None, limits: CheckLimits = DEFAULT_LIMITS
) -> Printability:
    """The verdict for any mesh about to be printed (ours or not): the mesh checks plus the
    thinnest wall measured on the mesh against the profile's ligament limits.

    ``progress(done, total)`` is passed on to ``thinnest_wall``. A mesh past ``limits``, or one
    that runs out of memory, raises ``MeshTooLargeError`` (exit 1), never a partial verdict.
    """
    triangles = len(mesh.faces)
    if triangles > limits.triangles:
        raise MeshTooLargeError.exceeded("triangles", triangles, limits.triangles)
    try:
        # the wall search first: it refuses a mesh too large before the topology is computed
        wall = thinnest_wall(mesh, limits=limits, progress=progress)
        stats = mesh_stats(mesh)
    except MemoryError:
        raise MeshTooLargeError(
            f"the mesh is too large to check: its {triangles:,} triangles ran out of memory"
            f" (the limit is {limits.triangles:,} triangles of ordinary size)."
            " Export it with fewer triangles, or check it in parts."
        ) from None
    errors, warnings, checks = check_mesh(stats, printer)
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
    checks.update(
        thinnest_wall_mm=w,
        thinnest_wall_at=wall["at"],
        thinnest_wall_rays=wall["rays"],
        mesh=stats.to_dict(),
    )
    return Printability(printer.name, tuple(errors), tuple(warnings), checks)
