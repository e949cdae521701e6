"""What a nonlinear rheometer run does (:class:`Settings`) and the version its cache is keyed
by: the light half of :mod:`metagen.fe.rheometer`, so a cached run is read, and its settings
checked, without importing the FE stack (gmsh, scikit-fem, scipy's sparse solvers)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from .errors import FEError
from .material import RESIN, Material
from .results import LEVELS

# 2: the imperfection's sign fixed; 3: the wedge's ring rotations over a period, the contact
# gap without the cuts' own faces; 4: the torque-free compression seeded with its own mode;
# 5: past the onset strain control takes the torque-free path back (other states sampled);
# 6: every arc step, not only an easy one, counts toward strain control's next try;
# 7: a state takes its last fresh iterate's factor where that was in Newton's basin;
# 8: past the onset a strain step grows after up to four fresh tangents (9 was a reverted
# trial's, whose entries may be on file); 10: a stale Newton direction that never descends
# refreshes the tangent instead of taking the shortest step; 11: a stale step that raised the
# residual is taken back, a crawling arc corrector hands its step back, the tangent summed
# straight into CSR (round-off), G_s from the torque's change from the pre-compressed state
RHEOMETER_VERSION = 11
TORSION_DELTAS = (0.005, 0.03, 0.06, 0.10)
TORSION_PHIS = (0.025, 0.05, 0.075, 0.1)  # rad, the torsion's recorded angles
DOMAINS = {
    "wedge": "pi/n wedge, full height, half-turn symmetric (C2) cuts",
    "sector": "2 pi/n sector, full height, cyclic cuts (both twist families)",
}
SEEDS = ("odd", "even", "both")


@dataclass(frozen=True)
class Settings:
    """What a nonlinear run does. ``imperfection``: the seeded mode's largest displacement
    over the thinnest hinge; ``delta_max``: where compression stops without contact."""

    level: str = "coarse"
    imperfection: float = 0.05
    delta_max: float = 0.2
    torsion_deltas: tuple = TORSION_DELTAS
    phi_max: float = 0.1
    phis: tuple = TORSION_PHIS  # the torsion's recorded angles up to phi_max
    first_step: float = 0.002
    largest_step: float = 0.01
    material: Material = RESIN
    domain: str = "wedge"  # or "sector": the 2 pi / n cyclic sector, both twist families
    seed: str = "odd"  # the seeded twist family: odd or even about mid-height, or both

    def __post_init__(self):
        if self.level not in LEVELS:
            raise FEError(f"unknown mesh level {self.level!r}: expected one of {', '.join(LEVELS)}")
        if not (0.0 <= self.imperfection <= 0.5):
            raise FEError(f"imperfection {self.imperfection!r}: expected 0 .. 0.5 of the hinge")
        if not (0.0 < self.delta_max < 0.5):
            raise FEError(f"delta_max {self.delta_max!r}: expected 0 .. 0.5")
        if not (0.0 < self.phi_max <= 0.5) or not all(0.0 < p <= self.phi_max for p in self.phis):
            raise FEError(
                f"phi_max {self.phi_max!r}, phis {self.phis!r}: expected 0 < phis <= phi_max <= 0.5"
            )
        for d in self.torsion_deltas:
            if not (0.0 <= d <= self.delta_max):
                raise FEError(f"torsion pre-compression {d!r}: expected 0 .. delta_max")
        if self.domain not in DOMAINS:
            raise FEError(f"domain {self.domain!r}: expected one of {', '.join(DOMAINS)}")
        if self.seed not in SEEDS:
            raise FEError(f"seeded mode {self.seed!r}: expected one of {', '.join(SEEDS)}")
        if self.domain == "wedge" and self.seed != "odd":
            raise FEError(
                f"seeded mode {self.seed!r} on the wedge: its half-turn cuts hold only the "
                "twist family odd about mid-height; seed the even one on the sector"
            )

    def to_dict(self) -> dict:
        d = asdict(self)
        d["torsion_deltas"] = list(self.torsion_deltas)
        d["phis"] = list(self.phis)
        return d
