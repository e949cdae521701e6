"""The public API: build a part and judge it, without touching files.

>>> from metagen.api import build
>>> result = build(Design())            # doctest: +SKIP
>>> result.stats.genus, result.printability.verdict
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .design import FORM2_ELASTIC, Design, PrinterProfile, check_fits
from .errors import MetagenError
from .printability import MeshStats, Printability, assess, mesh_stats


class PrintabilityError(MetagenError):
    """The part would not print (a ligament below the printer's minimum, ...)."""

    exit_code = 2

    def __init__(self, printability: Printability):
        self.printability = printability
        reasons = "; ".join(printability.errors)
        super().__init__(
            f"the part will not print on {printability.printer}: {reasons}. "
            "Change the design, or pass --force to write it anyway."
        )


@dataclass(frozen=True)
class BuildResult:
    """A built part: the exported mesh (float32 mm, as written), its checks and timings."""

    design: Design
    printer: PrinterProfile
    vertices: np.ndarray
    faces: np.ndarray
    stats: MeshStats
    printability: Printability
    timings_s: dict
    strategy: str


def build(
    design: Design,
    printer: PrinterProfile = FORM2_ELASTIC,
    *,
    force: bool = False,
    strategy: str = "symmetric",
) -> BuildResult:
    """Carve the part, export its mesh to arrays, check it.

    Raises ParameterError if it cannot fit the printer and PrintabilityError if it would not
    print, unless ``force``; GeometryError if the kernel fails.
    """
    from . import geometry
    from .io.meshfiles import as_trimesh

    if not force:
        check_fits(design, printer)
    t0 = time.perf_counter()
    solid = geometry.STRATEGIES[strategy](design)
    t1 = time.perf_counter()
    mesh = solid.to_mesh()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float32)[:, :3].copy()
    faces = np.asarray(mesh.tri_verts, dtype=np.int64)
    t2 = time.perf_counter()
    stats = mesh_stats(as_trimesh(vertices, faces))
    verdict = assess(design, stats, printer)
    t3 = time.perf_counter()
    if verdict.errors and not force:
        raise PrintabilityError(verdict)
    timings = {"geometry": t1 - t0, "mesh": t2 - t1, "checks": t3 - t2}
    return BuildResult(design, printer, vertices, faces, stats, verdict, timings, strategy)
