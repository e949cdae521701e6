"""The FE tier's results as plain records (no FE machinery imported): what the cache stores
and reads back, so a cached calibration costs no import of gmsh, scikit-fem or the solvers."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from .contact import ContactGeometry

# Mesh levels: MeshSize().scaled(f). Measured on the paper's design (2 shared cores): coarse
# 41 k dofs 9 s, default 61 k 10 s, fine 98 k 17 s, finest 164 k 40 s; the default is within
# 1.0 % (Y_eff), 2.5 % (k_b) and 1 % (delta_b) of the finest.
LEVELS = {"coarse": 1.5, "default": 1.0, "fine": 0.6, "finest": 0.35}
COARSER = {"default": "coarse", "fine": "default", "finest": "fine"}
TWIST_SHARE = 0.5  # a mode whose rings turn with at least this share of its motion is a twist


@dataclass(frozen=True)
class Mode:
    """One buckling mode: its critical strain, symmetry family, each horizontal ring's
    rotation (bottom to top, normalised to the largest), each vertical beam's tilt (rad per
    unit of the largest ring rotation), the share of the motion that is rigid ring rotation,
    and the end rings' rotation over the largest."""

    delta: float
    family: str
    ring_rotation: tuple[float, ...]
    beam_tilt: tuple[float, ...]
    twist_share: float
    end_ring_ratio: float

    @property
    def is_twist(self) -> bool:
        """The beams tilt and the rings turn (the cylinder twists); the end rings stay."""
        return self.twist_share >= TWIST_SHARE and self.end_ring_ratio < 0.25


@dataclass(frozen=True)
class MeshStats:
    elements: int
    nodes: int
    dofs: int
    size_mm: tuple[float, float]  # (smallest, largest) target element size
    straightened: int
    volume_error: float  # (mesh volume x copies - exact) / exact
    algorithm_3d: str = "HXT"  # gmsh's 3D algorithm that meshed it (geometry.ATTEMPTS)
    wall_size_repair: float = 1.0  # the walls' size scaled by this to mesh (geometry.ATTEMPTS)
    wall_surfaces: str = "one"  # the voids' walls as one spline surface or in eighths (ATTEMPTS)


@dataclass(frozen=True)
class FEAnalysis:
    """One mesh's results. SI units where the name says so; ratios are dimensionless."""

    level: str
    domain: str
    Yeff_over_Y: float
    axial_N_per_m: float
    k_N_per_m: float
    Gs0_over_Y: float
    torsion_N_m_per_rad: float
    kb_N_m: float
    delta_b: float
    mode_family: str
    modes: tuple[Mode, ...]
    mesh: MeshStats
    seconds: dict
    peak_memory_mb: float

    def quantities(self) -> dict:
        return {
            "Yeff_over_Y": self.Yeff_over_Y,
            "k_N_per_m": self.k_N_per_m,
            "Gs0_over_Y": self.Gs0_over_Y,
            "kb_N_m": self.kb_N_m,
            "delta_b": self.delta_b,
        }


@dataclass(frozen=True)
class FECalibration:
    """The spring model's constants from the design's geometry, with the convergence of each
    FE quantity (relative change against the next coarser mesh; None for the coarsest)."""

    design: dict
    result: FEAnalysis
    coarser: FEAnalysis | None
    convergence: dict | None
    contact: ContactGeometry | None
    contact_error: str | None = None
    seconds: float = 0.0

    @property
    def constants(self) -> dict:
        c = self.contact
        return {
            "k_N_per_m": self.result.k_N_per_m,
            "kb_N_m": self.result.kb_N_m,
            "alpha_rad": None if c is None else c.alpha,
            "arm_radius_mm": None if c is None else c.arm_radius_mm,
        }

    def to_dict(self) -> dict:
        d = asdict(self)
        d["constants"] = self.constants
        return d
