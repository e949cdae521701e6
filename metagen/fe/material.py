"""The FE tier's material (a plain record, importable without the FE machinery)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Material:
    """Isotropic linear elastic material; ``youngs`` in MPa (N/mm^2, with lengths in mm)."""

    youngs: float = 3.63
    poisson: float = 0.49

    @property
    def mu(self) -> float:
        return self.youngs / (2.0 * (1.0 + self.poisson))

    @property
    def lam(self) -> float:
        return self.youngs * self.poisson / ((1.0 + self.poisson) * (1.0 - 2.0 * self.poisson))


RESIN = Material()
