"""What a solve of the column is asked and what it answers: :class:`Loading` (what is held,
what is loaded, per problem of a batch) and :class:`State` (tilts, strains, end forces,
convergence and stability). Units: m, N, rad."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import ModelParams


@dataclass(frozen=True)
class Loading:
    """What is held and what is loaded, per problem of a batch (arrays of shape (B,)).

    ``height``: the held height H (m) where ``hold_height``, else the compressive force P (N)
    per column; ``travel``: the held travel X (m) where ``hold_travel``, else the shear force
    S (N) per column (S = 0 is the torsion-free top).
    """

    height: np.ndarray
    travel: np.ndarray
    hold_height: bool = True
    hold_travel: bool = True

    @classmethod
    def gap(cls, p: ModelParams, delta, gamma) -> Loading:
        """Fixed gap h = h0 (1 - delta) and fixed shear gamma (travel l a0 gamma)."""
        d, g = np.broadcast_arrays(np.asarray(delta, float), np.asarray(gamma, float))
        return cls(p.h0 * (1.0 - d.ravel()), p.h0 * g.ravel(), True, True)

    @classmethod
    def torsion_free(cls, p: ModelParams, delta) -> Loading:
        d = np.asarray(delta, float).ravel()
        return cls(p.h0 * (1.0 - d), np.zeros_like(d), True, False)

    @classmethod
    def fixed_load(cls, p: ModelParams, force_per_column, gamma) -> Loading:
        f, g = np.broadcast_arrays(np.asarray(force_per_column, float), np.asarray(gamma, float))
        return cls(f.ravel().copy(), p.h0 * g.ravel(), False, True)

    @property
    def size(self) -> int:
        return len(self.height)


@dataclass(frozen=True)
class State:
    """Equilibria of a batch: every array has the batch as its first axis."""

    theta: np.ndarray  # (B, l) rad
    e: np.ndarray  # (B, l)
    P: np.ndarray  # (B,) N per column, compression positive
    S: np.ndarray  # (B,) N per column
    energy: np.ndarray  # (B,) J per column
    residual: np.ndarray  # (B,) KKT residual norm, N m
    converged: np.ndarray  # (B,) bool
    min_eig: np.ndarray  # (B,) smallest eigenvalue of the reduced Hessian, N m
    iterations: int = 0
    eig_floor: float = 0.0  # N m: eigenvalues above -eig_floor count as stable (marginal)

    @property
    def stable(self) -> np.ndarray:
        """Converged, and no unstable mode beyond the marginal floor (1e-5 k a0^2: the
        buckling plateau's near-neutral redistribution of tilt between beams)."""
        return self.converged & (self.min_eig > -self.eig_floor)

    def take(self, idx) -> State:
        return State(
            self.theta[idx],
            self.e[idx],
            self.P[idx],
            self.S[idx],
            self.energy[idx],
            self.residual[idx],
            self.converged[idx],
            self.min_eig[idx],
            self.iterations,
            self.eig_floor,
        )
