"""Boundary conditions, the static solves and the linear buckling eigenproblem.

Conditions act on node sets in local frames: a symmetry plane with unit normal n either
mirrors the field (u . n = 0: compression, and buckling modes symmetric about the plane) or
antimirrors it (u . t = 0 for both in-plane directions: torsion, twist modes); a plate either
clamps its face (all three components given) or is frictionless (only u_z given). Nodes on an
angular cut get the frame (n, e_r, e_z), the others keep the global axes; the stiffness is
rotated into those frames once (K~ = T^T K T, T block-diagonal) and each load case eliminates
its given components.

Linear buckling: with K_G the geometric stiffness of the compression state at unit strain, the
critical strains are the eigenvalues lam of K phi = lam (-K_G) phi. They are found as the
largest eigenvalues mu = 1 / lam of -K_G phi = mu K phi: Lanczos on K^-1 (-K_G) in the K inner
product (ARPACK's generalized mode with M = K, which is the pencil (K, -K_G) shifted and
inverted about zero), so each step is one solve with the factor the static solve made.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import FESolveError
from .factor import Factor, NodeOrder
from .geometry import FEMesh

MIRROR, ANTI = "mirror", "anti"
SINGULAR_GAIN = 1e13  # |K| |K^-1 b| / |b| above this: singular in double precision


@dataclass(frozen=True)
class Conditions:
    """What each cut and each plate does.

    ``phi_pore`` / ``phi_beam``: the angular cuts through a pore's / a beam's mid-plane;
    ``zmid``: the mid-height cut; each ``"mirror"`` or ``"anti"``. ``top``: the upper plate's
    displacement as a function of the face's points (N, 3) -> (N, 3), or None for a fixed
    plate; ``bottom`` likewise (full height only). ``plates``: ``"clamped"`` or
    ``"frictionless"`` (then only u_z of the plate's displacement is imposed).
    """

    phi_pore: str = MIRROR
    phi_beam: str = MIRROR
    zmid: str = MIRROR
    top: object = None
    bottom: object = None
    plates: str = "clamped"


def compression(delta: float, plates: str = "clamped") -> Conditions:
    """The upper plate moves down by ``delta`` (mm); every cut mirrors."""
    return Conditions(top=lambda p: np.tile([0.0, 0.0, -delta], (len(p), 1)), plates=plates)


def torsion(theta: float, plates: str = "clamped") -> Conditions:
    """The upper plate turns by ``theta`` (rad) about the axis; every cut antimirrors."""

    def rot(p):
        return theta * np.column_stack([-p[:, 1], p[:, 0], np.zeros(len(p))])

    return Conditions(ANTI, ANTI, ANTI, top=rot, plates=plates)


def mode_family(phi_pore: str, phi_beam: str, zmid: str, plates: str = "clamped") -> Conditions:
    """Homogeneous conditions selecting one symmetry family of buckling modes."""
    return Conditions(phi_pore, phi_beam, zmid, plates=plates)


def _check(how: str) -> str:
    if how not in (MIRROR, ANTI):
        raise FESolveError(f"unknown symmetry condition {how!r}: expected mirror or anti")
    return how


class Frames:
    """One local frame per node, fixed for the mesh: (n, e_r, e_z) on an angular cut (n its
    normal), the global axes elsewhere. Every condition then gives or frees whole local
    components (mirror on a cut: n; antimirror: e_r and e_z; on the mid-height cut: e_z, or
    both horizontal axes; a frictionless plate: e_z; a clamped one: all), so the stiffness is
    rotated once, K~ = T^T K T, and each load case only picks its free rows and columns."""

    def __init__(self, mesh: FEMesh, K: sp.csr_matrix | sp.bsr_matrix):
        self.mesh = mesh
        n = mesh.n_nodes
        Q = np.tile(np.eye(3), (n, 1, 1))  # columns: the node's local axes
        self._turned = np.zeros(n, dtype=bool)  # nodes whose frame is not the global one
        for key, (ang, _pore) in mesh.phi_planes.items():
            c, s = math.cos(ang), math.sin(ang)
            Q[mesh.groups[key]] = np.array([[-s, c, 0.0], [c, s, 0.0], [0.0, 0.0, 1.0]]).T
            self._turned[mesh.groups[key]] = True
        self.Q = Q
        rows = np.repeat(np.arange(3 * n).reshape(n, 3), 3, axis=1).ravel()
        cols = np.tile(np.arange(3 * n).reshape(n, 3), (1, 3)).ravel()
        self.T = sp.csr_matrix((Q.reshape(n, 9).ravel(), (rows, cols)), shape=(3 * n, 3 * n))
        self.K = self.rotate(K)
        # METIS orders the first constraint set's factor; the others take its node order
        self.node_order = NodeOrder()

    def rotate(self, A: sp.spmatrix) -> sp.csr_matrix:
        """T^T A T as CSR. A node-block BSR (:meth:`Assembler.stiffness` with ``bsr``) has
        its blocks Q_i^T A_ij Q_j turned where node i or j is on a cut, the rest copied:
        0.12 s on the default mesh's stiffness, against 0.35 s for the two sparse products
        (the same matrix to round-off; zeros are dropped, as the products drop them)."""
        if not (A.format == "bsr" and A.blocksize == (3, 3)):
            return (self.T.T @ A @ self.T).tocsr()
        rows = np.repeat(np.arange(A.shape[0] // 3), np.diff(A.indptr))
        cols = A.indices
        sel = np.flatnonzero(self._turned[rows] | self._turned[cols])
        data = A.data.copy()
        Q = self.Q
        turned = np.matmul(np.matmul(Q[rows[sel]].transpose(0, 2, 1), data[sel]), Q[cols[sel]])
        # what exact arithmetic zeroes (a diagonal block turned by an orthogonal pair: the
        # geometric stiffness's) comes out at round-off of the block: zero it, as exact
        turned[np.abs(turned) < 1e-14 * np.abs(turned).max(axis=(1, 2), keepdims=True)] = 0.0
        data[sel] = turned
        out = sp.bsr_matrix((data, cols, A.indptr), shape=A.shape).tocsr()
        out.eliminate_zeros()
        return out


class Constrained:
    """The rotated stiffness split into the free and the given local components of one set
    of conditions, with the factor of its free block (made on first use)."""

    def __init__(self, frames: Frames, cond: Conditions):
        mesh = frames.mesh
        self.frames, self.mesh, self.cond = frames, mesh, cond
        n = mesh.n_nodes
        fixed = np.zeros((n, 3), dtype=bool)
        given = np.zeros((n, 3))  # the given displacement, global components
        for key, (_ang, through_pore) in mesh.phi_planes.items():
            how = _check(cond.phi_pore if through_pore else cond.phi_beam)
            fixed[np.ix_(mesh.groups[key], [0] if how == MIRROR else [1, 2])] = True
        if mesh.domain.upper_half:
            how = _check(cond.zmid)
            fixed[np.ix_(mesh.groups["zmid"], [2] if how == MIRROR else [0, 1])] = True
        if cond.plates not in ("clamped", "frictionless"):
            raise FESolveError(f"unknown plate condition {cond.plates!r}")
        for key, fn in (("top", cond.top), ("bottom", cond.bottom)):
            idx = mesh.groups.get(key, np.zeros(0, dtype=np.int64))
            if len(idx) == 0:
                continue
            val = np.zeros((len(idx), 3)) if fn is None else np.asarray(fn(mesh.nodes[idx]))
            if cond.plates == "clamped":
                fixed[idx] = True
                given[idx] = val
            else:
                fixed[idx, 2] = True
                given[idx, 2] = val[:, 2]
        # given values in the local frames (the plates' faces are never on a cut's slanted
        # axes in a way that mixes a given and a free component: u_z is always local 2)
        local = np.einsum("nji,nj->ni", frames.Q, given)
        self.given_mask = fixed.ravel()
        self.free = np.flatnonzero(~self.given_mask)
        self.fixed = np.flatnonzero(self.given_mask)
        self.given_values = local.ravel()[self.fixed]
        Kr = frames.K[self.free]
        # CSR: its products are a quarter faster than CSC's (the buckling's Lanczos makes
        # two a step), and PARDISO takes its upper triangle as CSR
        self.K_ff = Kr[:, self.free].tocsr()
        self.K_fp = Kr[:, self.fixed].tocsr()
        self._lu = None

    @property
    def n_free(self) -> int:
        return len(self.free)

    def factor(self) -> Factor:
        """K_ff's symmetric factor (:class:`~metagen.fe.factor.Factor`: PARDISO's Cholesky,
        K_ff being SPD, or SuperLU without pivoting for small systems)."""
        if self._lu is None:
            try:
                self._lu = Factor(
                    self.K_ff, spd=True, nodes=(self.frames.node_order, self.free // 3)
                )
            except FESolveError as exc:  # singular, or not positive definite
                raise FESolveError(
                    f"the stiffness matrix is singular ({exc}): the domain is not held against "
                    "rigid motion or the mesh has a loose piece"
                ) from exc
            # without pivoting a singular SPD matrix gives a factor, not an error: a probe
            # solve shows it (a rigid motion blows up by ~1/eps, a held part by its condition)
            b = np.random.default_rng(0).standard_normal(self.K_ff.shape[0])
            x = self._lu.solve(b)
            gain = np.abs(x).max() * np.abs(self.K_ff.data).max() / np.abs(b).max()
            if not np.isfinite(gain) or gain > SINGULAR_GAIN:
                self._lu = None
                raise FESolveError(
                    f"the stiffness matrix is singular (a probe solve grows by {gain:.1e}): the "
                    "domain is not held against rigid motion or the mesh has a loose piece"
                )
        return self._lu

    def solve(self) -> np.ndarray:
        """The displacement (global frame, interleaved) under the given components."""
        lu = self.factor()
        rhs = -(self.K_fp @ self.given_values)
        uf = lu.solve(rhs)
        if not np.all(np.isfinite(uf)):
            raise FESolveError("the static solve returned non-finite displacements")
        ut = np.zeros(len(self.given_mask))
        ut[self.free] = uf
        ut[self.fixed] = self.given_values
        return self.frames.T @ ut

    def reduce(self, A_rotated: sp.csr_matrix) -> sp.csr_matrix:
        """Another matrix, already rotated by :meth:`Frames.rotate`, on the same free dofs."""
        return A_rotated[self.free][:, self.free].tocsr()

    def expand(self, vf: np.ndarray) -> np.ndarray:
        """A free-dof vector (e.g. a mode) back to global interleaved displacements."""
        ut = np.zeros(len(self.given_mask))
        ut[self.free] = vf
        return self.frames.T @ ut


def buckling(
    con: Constrained, KG_rotated: sp.csr_matrix, count: int = 4
) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` lowest positive critical load factors and their modes (global).

    Solves -K_G phi = mu K phi for the largest mu (mu = 1 / lam) with K's factor; ``KG_rotated``
    is the geometric stiffness rotated into the frames (:meth:`Frames.rotate`).
    """
    if count < 1:
        raise FESolveError(f"asked for {count} buckling modes: ask for at least one")
    A = -con.reduce(KG_rotated)
    lu = con.factor()
    n = con.n_free
    Kinv = spla.LinearOperator((n, n), matvec=lu.solve, dtype=float)
    k = min(count, n - 2)
    try:
        # one restart suffices for these well-separated clusters: ncv barely above 2k
        ncv = min(max(2 * k + 6, 12), n - 1)
        v0 = np.random.default_rng(0).standard_normal(n)  # the same answer every run
        mu, vec = spla.eigsh(
            A, k=k, M=con.K_ff, Minv=Kinv, which="LA", tol=1e-8, maxiter=2000, ncv=ncv, v0=v0
        )
    except spla.ArpackNoConvergence as exc:
        raise FESolveError(f"the buckling eigenproblem did not converge: {exc}") from exc
    pos = mu > 0
    if not pos.any():
        raise FESolveError(
            "no compressive buckling mode in this symmetry family: the geometric stiffness "
            "is not negative in any direction"
        )
    order = np.argsort(-mu[pos])
    lam = 1.0 / mu[pos][order]
    modes = np.column_stack([con.expand(vec[:, pos][:, i]) for i in order])
    return lam, modes
