"""Linear elasticity with P2-P0 elements: quadratic (isoparametric) tetrahedra, an element-
constant pressure condensed out.

The mixed form with a pressure p constant on each element and eliminated element by element
gives the bilinear form

    a(u, v) = int 2 mu eps(u) : eps(v) + sum_e lam |e| <div u>_e <div v>_e,

with <.>_e the element mean: the volumetric term constrains only each element's mean dilation,
so a nearly incompressible resin (nu = 0.49, lam = 49 mu) does not lock, and the matrix stays
symmetric positive definite. The stress is sigma = 2 mu eps(u) + lam <div u>_e I.

scikit-fem gives the reference element, its quadrature and (in :func:`skfem_stiffness`) the
reference assembly; :class:`Assembler` is a vectorised assembly of the same forms (one einsum
per chunk of elements, summed into a fixed block-sparse pattern) that a test checks against
scikit-fem's to round-off. Dofs are interleaved: dof 3 i + k is node i's component k.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from skfem import ElementTetP2
from skfem.quadrature import get_quadrature
from skfem.refdom import RefTet

from .errors import FESolveError
from .material import RESIN, Material  # noqa: F401 (the material lives in its own room)

_CHUNK = 8000  # elements per einsum chunk: bounds the (chunk, 30, 30) temporaries


def reference_gradients(order: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Gradients of the 10 P2 shape functions on the reference tetrahedron at the
    quadrature points (from scikit-fem's element), shape (Q, 10, 3), and the weights."""
    X, W = get_quadrature(RefTet, order)
    el = ElementTetP2()
    dN = np.stack([np.asarray(el.lbasis(X, i)[1]).T for i in range(10)], axis=1)
    return dN, W


class Assembler:
    """Vectorised assembly of the P2-P0 stiffness and geometric stiffness on one mesh.

    Precomputes the physical gradients at the quadrature points (with the curved elements'
    own Jacobians) and the map of each element's node pairs into a block-sparse pattern.
    """

    def __init__(self, nodes: np.ndarray, tets: np.ndarray, order: int = 2):
        self.nodes, self.tets = np.asarray(nodes, float), np.asarray(tets, np.int64)
        self.n_nodes = len(self.nodes)
        self.ndof = 3 * self.n_nodes
        dNr, W = reference_gradients(order)
        X = self.nodes[self.tets]  # (E, 10, 3)
        J = np.einsum("eai,qaj->eqij", X, dNr)  # dx_i / dxi_j
        det = np.linalg.det(J)
        if not np.all(det > 0.0):
            bad = int(np.sum(det <= 0.0))
            raise FESolveError(
                f"{bad} quadrature points of the mesh have a non-positive Jacobian (inverted "
                "curved elements); mesh finer or with straight-sided elements"
            )
        Jinv = np.linalg.inv(J)
        # grad N_a = J^-T grad_ref N_a
        self.dN = np.einsum("eqji,qaj->eqai", Jinv, dNr)  # (E, Q, 10, 3)
        self.wdet = det * W[None, :]  # (E, Q)
        self.volumes = self.wdet.sum(axis=1)
        # per element: int div(N_a e_i) = int dN_a/dx_i -> (E, 10, 3)
        self.div = np.einsum("eq,eqai->eai", self.wdet, self.dN)
        self._pattern()

    @property
    def volume(self) -> float:
        return float(self.volumes.sum())

    def _pattern(self) -> None:
        """The node-pair (3x3 block) pattern and each element pair's slot in it."""
        t = self.tets
        rows = np.repeat(t, 10, axis=1).ravel()
        cols = np.tile(t, (1, 10)).ravel()
        key = rows * self.n_nodes + cols
        uniq, slot = np.unique(key, return_inverse=True)
        self._slot = slot.reshape(len(t), 100)
        self._nb = len(uniq)
        br, bc = np.divmod(uniq, self.n_nodes)
        self._indptr = np.concatenate([[0], np.cumsum(np.bincount(br, minlength=self.n_nodes))])
        self._indices = bc

    def _blocks(self, elem_blocks, bsr: bool = False) -> sp.csr_matrix | sp.bsr_matrix:
        """Sum element 3x3 node blocks, an iterator of (element slice, (e, 10, 10, 3, 3)),
        into the pattern and return CSR (or the node-block BSR it is summed in, where
        ``bsr``: :class:`~metagen.fe.solve.Frames` rotates the blocks themselves)."""
        data = np.zeros((self._nb, 9))
        for sl, blk in elem_blocks:
            data += self._scatter(sl) @ blk.reshape(-1, 9)
        out = sp.bsr_matrix(
            (data.reshape(-1, 3, 3), self._indices, self._indptr),
            shape=(self.ndof, self.ndof),
        )
        return out if bsr else out.tocsr()

    def _dof_pattern(self):
        """The dof-level CSR pattern of the block pattern (what ``_blocks(...).tocsr()``
        has), and for each element entry ((a i), (b k)) its place among that CSR's values:
        row (n_a, i) of block row n_a starts at 9 s0 + 3 i len (s0 the block row's first
        slot, len its slots), and the pair's block lies 3 p on in it (p the place of the
        pair's slot in its row), column k at + k. Made once, 7.2 kB an element (int64,
        which ``np.add.at`` takes 1.6x as fast as int32; made a chunk at a time the index
        cost a third of the tangent's time)."""
        if not hasattr(self, "_dof_csr"):
            n, nb = self.n_nodes, self._nb
            length = np.diff(self._indptr)
            first = self._indptr[:-1]
            row = np.repeat(np.arange(n), length)  # each slot's block row
            place = np.arange(nb) - first[row]  # each slot's place in it
            indices = np.empty(9 * nb, np.int32)
            for i in range(3):
                at = 9 * first[row] + 3 * i * length[row] + 3 * place
                for k in range(3):
                    indices[at + k] = 3 * self._indices + k
            indptr = np.concatenate([[0], np.cumsum(np.repeat(3 * length, 3))])
            t = self.tets
            rows = 9 * first[t][:, :, None] + 3 * np.arange(3) * length[t][:, :, None]
            cols = 3 * (self._slot.reshape(-1, 10, 10) - first[t][:, :, None])
            where = rows[:, :, :, None, None] + cols[:, :, None, :, None] + np.arange(3)
            self._dof_csr = (indptr, indices, where.reshape(len(t), 900))
        return self._dof_csr

    def _csr(self, elem_matrices) -> sp.csr_matrix:
        """Sum element matrices, an iterator of (element slice, (e, 10, 3, 10, 3) in the
        element's own ((a i), (b k)) layout), straight into the dof-level CSR values: one
        ``np.add.at`` a chunk, with no block transpose, no 0/1 product and no BSR -> CSR
        conversion (the tangent of the paper's coarse wedge in 0.13 s against 0.18 s by
        ``_blocks``)."""
        indptr, indices, where = self._dof_pattern()
        data = np.zeros(len(indices))
        for sl, M in elem_matrices:
            np.add.at(data, where[sl].ravel(), M.ravel())
        return sp.csr_matrix((data, indices, indptr), shape=(self.ndof, self.ndof))

    def _scatter(self, sl: slice) -> sp.csr_matrix:
        """The 0/1 matrix summing a chunk's element blocks into the pattern's slots, made
        once a chunk: one sparse product for the nine entries of a block (nine bincounts
        over the same slots took 5x as long)."""
        cache = self.__dict__.setdefault("_scatters", {})
        if sl.start not in cache:
            s = self._slot[sl].ravel()
            cache[sl.start] = sp.csr_matrix(
                (np.ones(len(s)), (s, np.arange(len(s)))), shape=(self._nb, len(s))
            )
        return cache[sl.start]

    def _chunks(self):
        E = len(self.tets)
        for s in range(0, E, _CHUNK):
            yield slice(s, min(E, s + _CHUNK))

    def stiffness(self, mat: Material, *, bsr: bool = False) -> sp.csr_matrix | sp.bsr_matrix:
        """The P2-P0 stiffness (N/mm with mm and MPa); node-block BSR where ``bsr``."""
        mu, lam = mat.mu, mat.lam

        def gen():
            for sl in self._chunks():
                dN, w, dv, vol = self.dN[sl], self.wdet[sl], self.div[sl], self.volumes[sl]
                e, q = w.shape
                # in the ((a i), (b j)) layout, by batched matmul: H = int d_i N_b d_j N_a
                # (the pair sum int dN_ax dN_by read with x and y swapped), its trace
                # G_ab = int dN_a . dN_b on the diagonal, and the mean dilatation's
                # lam / V dv_ai dv_bj
                flat = dN.reshape(e, q, 30)
                M = np.matmul(np.swapaxes(flat * w[..., None], 1, 2), flat)
                M5 = M.reshape(e, 10, 3, 10, 3)
                G = mu * np.einsum("eaxbx->eab", M5)
                dvf = dv.reshape(e, 30)
                L = (lam / vol)[:, None, None] * dvf[:, :, None] * dvf[:, None, :]
                L = L.reshape(e, 10, 3, 10, 3)
                L += mu * M5.transpose(0, 1, 4, 3, 2)
                for i in range(3):
                    L[:, :, i, :, i] += G
                yield sl, np.ascontiguousarray(L.transpose(0, 1, 3, 2, 4))  # (e, a, b, i, j)

        return self._blocks(gen(), bsr)

    def element_pressure(self, u: np.ndarray, mat: Material) -> np.ndarray:
        """lam <div u>_e per element (the condensed pressure, tension positive)."""
        U = u.reshape(-1, 3)[self.tets]  # (E, 10, 3)
        return mat.lam * np.einsum("eai,eai->e", self.div, U) / self.volumes

    def stress(self, u: np.ndarray, mat: Material) -> np.ndarray:
        """Cauchy stress at the quadrature points, (E, Q, 3, 3), MPa."""
        U = u.reshape(-1, 3)[self.tets]
        grad = np.einsum("eqaj,eai->eqij", self.dN, U)  # du_i/dx_j
        eps = 0.5 * (grad + np.swapaxes(grad, 2, 3))
        p = self.element_pressure(u, mat)
        return 2.0 * mat.mu * eps + p[:, None, None, None] * np.eye(3)

    def geometric(
        self, u: np.ndarray, mat: Material, *, bsr: bool = False
    ) -> sp.csr_matrix | sp.bsr_matrix:
        """Geometric (initial-stress) stiffness of the state u: int sigma_ij dv_k/dx_i dw_k/dx_j
        (node-block BSR where ``bsr``)."""
        sig = self.stress(u, mat)

        def gen():
            for sl in self._chunks():
                dN, w, s = self.dN[sl], self.wdet[sl], sig[sl]
                e, q = w.shape
                # g_ab = sum_q (dN (w sigma))_aj dN_bj: a matmul a point, then one over
                # the points and components together
                A = np.matmul(dN, w[..., None, None] * s)
                g = np.matmul(
                    A.transpose(0, 2, 1, 3).reshape(e, 10, 3 * q),
                    dN.transpose(0, 1, 3, 2).reshape(e, 3 * q, 10),
                )
                blk = np.zeros((e, 10, 10, 3, 3))
                for i in range(3):
                    blk[:, :, :, i, i] = g
                yield sl, blk

        return self._blocks(gen(), bsr)

    def energy(self, K: sp.spmatrix, u: np.ndarray) -> float:
        return 0.5 * float(u @ (K @ u))


# --------------------------------------------------------------- scikit-fem's reference
def skfem_basis(nodes: np.ndarray, tets: np.ndarray, order: int = 2):
    """scikit-fem's vector P2 basis on the same (curved) mesh, and a map from its dofs to
    ours (dof 3 i + k)."""
    from scipy.spatial import cKDTree
    from skfem import Basis, ElementVector, MeshTet2

    mesh = MeshTet2(doflocs=np.asarray(nodes, float).T.copy(), t=np.asarray(tets).T.copy())
    basis = Basis(mesh, ElementVector(ElementTetP2()), intorder=order)
    _, node = cKDTree(nodes).query(basis.doflocs.T)
    comp = np.zeros(basis.N, dtype=np.int64)
    for dofs in (basis.nodal_dofs, basis.edge_dofs):  # (3, entities): row k is component k
        for k in range(3):
            comp[dofs[k]] = k
    return basis, 3 * node + comp


def skfem_stiffness(nodes: np.ndarray, tets: np.ndarray, mat: Material, order: int = 2):
    """The P2-P0 stiffness assembled by scikit-fem's generic forms (the reference), in our dof
    numbering."""
    from skfem import Basis, BilinearForm, ElementTetP0, asm
    from skfem.helpers import ddot, div, sym_grad

    basis, to_ours = skfem_basis(nodes, tets, order)
    p0 = Basis(basis.mesh, ElementTetP0(), intorder=order)

    @BilinearForm
    def shear(u, v, w):
        return 2.0 * mat.mu * ddot(sym_grad(u), sym_grad(v))

    @BilinearForm
    def mixed(u, q, w):
        return div(u) * q

    @BilinearForm
    def mass(p, q, w):
        return p * q

    B = asm(mixed, basis, p0)
    M = asm(mass, p0).diagonal()
    K = asm(shear, basis) + mat.lam * (B.T @ sp.diags(1.0 / M) @ B)
    P = sp.csr_matrix(
        (np.ones(basis.N), (to_ours, np.arange(basis.N))), shape=(3 * len(nodes), basis.N)
    )
    return (P @ K @ P.T).tocsr()


def skfem_geometric(
    nodes: np.ndarray, tets: np.ndarray, stress: np.ndarray, order: int = 2
) -> sp.csr_matrix:
    """The geometric stiffness int sigma_ij dv_k/dx_i dw_k/dx_j by scikit-fem's forms, for a
    stress given at the quadrature points as (E, Q, 3, 3), in our dof numbering."""
    from skfem import BilinearForm, asm

    basis, to_ours = skfem_basis(nodes, tets, order)
    sig = np.transpose(stress, (2, 3, 0, 1))  # scikit-fem's (3, 3, elements, points)

    @BilinearForm
    def geo(u, v, w):
        # grad(u)[k, i] = du_k / dx_i
        return np.einsum("ij...,ki...,kj...->...", w.sig, u.grad, v.grad)

    KG = asm(geo, basis, sig=sig)
    P = sp.csr_matrix(
        (np.ones(basis.N), (to_ours, np.arange(basis.N))), shape=(3 * len(nodes), basis.N)
    )
    return (P @ KG @ P.T).tocsr()


def closeness(A: sp.spmatrix, B: sp.spmatrix) -> float:
    """max |A - B| / max |A|: agreement of two assemblies."""
    D = (A - B).tocsr()
    return float(np.abs(D.data).max(initial=0.0) / np.abs(A.tocsr().data).max())
