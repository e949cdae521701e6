"""Closed-form checks of the mesher, the elements and the solvers (for tests and benchmarks).

- A plain tube (the design's tube, no pores) on the same reduced domain, mesher and elements:
  with frictionless plates the axial stiffness is Y A / H, with clamped plates the torsional
  stiffness G J / H, G = Y / (2 (1 + nu)), H the plate-to-plate height. Both exact fields are
  quadratic at most, so P2 holds them and what is left is the geometry's error.
- A clamped-clamped solid bar against Euler-Timoshenko: P = P_E / (1 + P_E / (kappa G A)),
  P_E = 4 pi^2 Y I / L^2, kappa = 6 (1 + nu) / (7 + 6 nu) (Cowper's circle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..design import Design
from .elasticity import RESIN, Assembler, Material
from .geometry import REDUCED, MeshSize, mesh_bar, mesh_design
from .solve import Constrained, Frames, buckling, compression, torsion


@dataclass(frozen=True)
class TubeCheck:
    """FE and exact plate-to-plate stiffnesses of the plain tube (N/mm, N mm/rad)."""

    axial: float
    axial_exact: float
    torsion: float
    torsion_exact: float
    elements: int
    dofs: int

    @property
    def axial_error(self) -> float:
        return self.axial / self.axial_exact - 1.0

    @property
    def torsion_error(self) -> float:
        return self.torsion / self.torsion_exact - 1.0


def tube_check(design: Design, h: float, material: Material = RESIN) -> TubeCheck:
    """The plain tube of ``design`` (its clamps and lattice height, no pores) on the reduced
    domain at element size ``h``."""
    mesh = mesh_design(design, REDUCED, MeshSize(h_min=h, h_max=h), carve=False)
    K = Assembler(mesh.nodes, mesh.tets).stiffness(material)
    n_ang, n_vert = REDUCED.copies(design) // 2, 2
    H = design.total_height
    dz, th = 0.5 * H, 0.5
    frames = Frames(mesh, K)
    u = Constrained(frames, compression(dz, plates="frictionless")).solve()
    axial = float(u @ (K @ u)) / dz * n_ang / (dz * n_vert)
    ut = Constrained(frames, torsion(th)).solve()
    tors = float(ut @ (K @ ut)) / th * n_ang / (th * n_vert)
    area = math.pi * (design.r_outer**2 - design.r_inner**2)
    return TubeCheck(
        axial=axial,
        axial_exact=material.youngs * area / H,
        torsion=tors,
        torsion_exact=material.mu * design.polar_moment / H,
        elements=mesh.n_elements,
        dofs=3 * mesh.n_nodes,
    )


@dataclass(frozen=True)
class BarCheck:
    """FE and Euler-Timoshenko critical loads (N) of a clamped-clamped bar."""

    load: float
    load_exact: float
    euler: float
    elements: int
    dofs: int

    @property
    def error(self) -> float:
        return self.load / self.load_exact - 1.0


def euler_check(
    radius: float = 1.0, length: float = 30.0, h: float = 0.5, material: Material = RESIN
) -> BarCheck:
    """Linear buckling of a solid bar, both ends clamped, compressed by its upper plate."""
    mesh = mesh_bar(radius, length, h)
    asm = Assembler(mesh.nodes, mesh.tets)
    K = asm.stiffness(material)
    frames = Frames(mesh, K)
    con = Constrained(frames, compression(1.0))
    u = con.solve()
    force = float(u @ (K @ u))  # reaction at unit plate displacement
    # the modes have the plates' constraints with zero values: the same free dofs and factor
    lam, _ = buckling(con, frames.rotate(asm.geometric(u, material, bsr=True)), 2)
    Y, nu = material.youngs, material.poisson
    area, inertia = math.pi * radius**2, math.pi * radius**4 / 4.0
    pe = 4.0 * math.pi**2 * Y * inertia / length**2
    kappa = 6.0 * (1.0 + nu) / (7.0 + 6.0 * nu)
    exact = pe / (1.0 + pe / (kappa * material.mu * area))
    return BarCheck(float(lam[0]) * force, exact, pe, mesh.n_elements, 3 * mesh.n_nodes)
