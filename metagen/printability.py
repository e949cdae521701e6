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
