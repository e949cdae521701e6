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
from .errors import MetagenError, ParameterError
from .part.printability import MeshStats, Printability, assess, mesh_stats

STRATEGY_NAMES = ("symmetric", "batch", "naive")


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
    """A built part: the mesh exactly as it is written (float32 mm in the print frame, its
    vertices welded by position as a slicer reads them), its checks and timings.

    The print frame: the part's base on the build plate at z = 0, its axis along z through
    x = y = 0. A point of the design frame (pore rows at z = (j + 1/2) pitch_z) sits at
    ``z + z_offset_mm`` in the file.
    """

    design: Design
    printer: PrinterProfile
    vertices: np.ndarray
    faces: np.ndarray
    stats: MeshStats
    printability: Printability
    timings_s: dict
    strategy: str
    z_offset_mm: float = 0.0

    def frame(self) -> dict:
        """The file's coordinate frame, for the report."""
        return {
            "origin": "base of the part at z = 0 on the build plate; axis along z at x = y = 0",
            "z_offset_mm": self.z_offset_mm,
            "design_frame": "pore rows at z = (j + 1/2) pitch_z, j = -1 .. layers; add "
            "z_offset_mm for the file's z",
        }


def weld(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices with identical float32 positions, as every STL reader does (an STL
    stores each triangle's corners by value): what is checked is then what is printed."""
    v32 = np.ascontiguousarray(vertices, dtype=np.float32)
    uniq, inverse = np.unique(v32, axis=0, return_inverse=True)
    if len(uniq) == len(v32):
        return v32, faces
    # keep the first-seen order, so equal inputs give equal bytes whatever the welding
    first = np.full(len(uniq), len(v32), dtype=np.int64)
    np.minimum.at(first, inverse.ravel(), np.arange(len(v32)))
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return uniq[order], rank[inverse.ravel()][faces]


def build(
    design: Design,
    printer: PrinterProfile = FORM2_ELASTIC,
    *,
    force: bool = False,
    strategy: str = "symmetric",
) -> BuildResult:
    """Carve the part, export its mesh to arrays, check it.

    Raises ParameterError if it cannot fit the printer and PrintabilityError if it would not
    print, unless ``force``; GeometryError if the kernel fails. The ``naive`` strategy is
    the benchmark's baseline. Under manifold3d 3.x it failed wherever float rounding put a
    half pore's equator edges exactly in the plane where a clamp is unioned (the paper's
    cell at 2, 16 and 17 layers: half pores left open, genus off); manifold3d 4 unions
    those coplanar faces soundly, and every strategy gives the right genus at 1-20 layers.
    """
    from .io.meshfiles import as_trimesh
    from .part.carve import STRATEGIES

    if strategy not in STRATEGY_NAMES:
        raise ParameterError("strategy", strategy, "one of " + ", ".join(STRATEGY_NAMES))
    if not force:
        check_fits(design, printer)
    t0 = time.perf_counter()
    solid = STRATEGIES[strategy](design)
    t1 = time.perf_counter()
    mesh = solid.to_mesh()
    placed = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3].copy()
    z_offset = -float(placed[:, 2].min())  # design.z_bottom to float32 rounding
    placed[:, 2] += z_offset  # the base exactly on the build plate
    vertices, faces = weld(placed, np.asarray(mesh.tri_verts, dtype=np.int64))
    t2 = time.perf_counter()
    stats = mesh_stats(as_trimesh(vertices, faces))
    verdict = assess(design, stats, printer)
    t3 = time.perf_counter()
    if verdict.errors and not force:
        raise PrintabilityError(verdict)
    timings = {"geometry": t1 - t0, "mesh": t2 - t1, "checks": t3 - t2}
    return BuildResult(
        design, printer, vertices, faces, stats, verdict, timings, strategy, z_offset
    )
