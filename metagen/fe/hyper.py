"""Finite strain: a compressible neo-Hookean solid on the linear tier's P2 tetrahedra, total
Lagrangian, with the volumetric term on each element's mean dilation.

The stored energy is

    W(u) = sum_e [ int_e mu/2 (tr C - 3) - mu ln J dV  +  V_e lam/2 (ln Jbar_e)^2 ],

J = det F at each quadrature point, Jbar_e = (1/V_e) int_e J dV the element's volume ratio.
Putting lam only on the element mean is the finite-strain form of the linear tier's P2-P0
element (the mean-dilatation method of Nagtegaal, Parks and Rice / Simo, Taylor and Pister):
about u = 0 its tangent is exactly that element's stiffness, so nothing locks at nu -> 0.5,
and for a homogeneous deformation (Jbar = J) it is the textbook compressible neo-Hookean
solid, P = mu (F - F^-T) + lam ln J F^-T.

:class:`Hyperelastic` gives the energy, the internal force (dW/du) and the tangent
(d2W/du2), vectorised over elements and summed into the linear tier's block-sparse pattern;
a test checks the tangent against finite differences of the force and against
scikit-fem's assembly of the same forms (:func:`skfem_tangent`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .elasticity import Assembler, Material
from .errors import FESolveError


class Hyperelastic:
    """Energy, force and tangent of the neo-Hookean solid on one mesh (mm, MPa, N)."""

    def __init__(self, asm: Assembler, mat: Material):
        self.asm, self.mat = asm, mat
        self.mu, self.lam = mat.mu, mat.lam

    def _G(self, sl: slice) -> np.ndarray:
        """int dN_a . dN_b per element (constant: the reference gradients), cached."""
        if not hasattr(self, "_Gall"):
            a = self.asm
            self._Gall = np.einsum("eq,eqai,eqbi->eab", a.wdet, a.dN, a.dN)
        return self._Gall[sl]

    # -------------------------------------------------------------- kinematics
    def _kin(self, u: np.ndarray, sl: slice):
        a = self.asm
        U = u.reshape(-1, 3)[a.tets[sl]]  # (e, 10, 3)
        dN = a.dN[sl]
        # F_ij = delta_ij + sum_a U_ai dN_aj: a 3 x 10 by 10 x 3 product a point (matmul,
        # 2.4x einsum's loop)
        F = np.matmul(np.swapaxes(U, 1, 2)[:, None], dN) + np.eye(3)
        J, Finv = _det_inv(F)
        w = a.wdet[sl]
        Jbar = (w * J).sum(axis=1) / a.volumes[sl]
        return F, J, Finv, dN, w, Jbar

    def energy(self, u: np.ndarray) -> float:
        """W(u), N mm. Raises :class:`FESolveError` where an element inverts."""
        mu, lam, total = self.mu, self.lam, 0.0
        for sl in self.asm._chunks():
            F, J, _Fi, _dN, w, Jbar = self._kin(u, sl)
            I1 = np.einsum("eqij,eqij->eq", F, F)
            total += float(np.sum(w * (0.5 * mu * (I1 - 3.0) - mu * np.log(J))))
            total += float(np.sum(self.asm.volumes[sl] * 0.5 * lam * np.log(Jbar) ** 2))
        return total

    def force(self, u: np.ndarray) -> np.ndarray:
        """dW/du: the internal nodal forces (N), interleaved like u."""
        a = self.asm
        f = np.zeros(a.ndof)
        for sl in a._chunks():
            fe = self._element_force(u, sl)
            dofs = 3 * a.tets[sl][:, :, None] + np.arange(3)
            f += np.bincount(dofs.ravel(), weights=fe.ravel(), minlength=a.ndof)
        return f

    def _element_force(self, u, sl):
        """f_ai = sum_q dN_aj P~_ij: the first Piola stress with the element-mean volumetric
        part, weighted, P~ = w (mu F + (J dU - mu) F^-T), dU = lam ln Jbar / Jbar (the
        pointwise -mu F^-T and the volumetric V dU dJbar/du folded into one stress)."""
        mu, lam = self.mu, self.lam
        F, J, Finv, dN, w, Jbar = self._kin(u, sl)
        dU = lam * np.log(Jbar) / Jbar
        P = w[..., None, None] * (
            mu * F + (dU[:, None] * J - mu)[..., None, None] * np.swapaxes(Finv, 2, 3)
        )
        return np.einsum("eqaj,eqij->eai", dN, P, optimize=True)

    def tangent(self, u: np.ndarray) -> sp.csr_matrix:
        """d2W/du2 (N/mm), symmetric; at u = 0 the linear tier's P2-P0 stiffness."""
        mu, lam, a = self.mu, self.lam, self.asm

        def gen():
            for sl in a._chunks():
                _F, J, Finv, dN, w, Jbar = self._kin(u, sl)
                e, q = w.shape
                flat = np.matmul(dN, Finv).reshape(e, q, 30)  # dN_a/dx_i, (e, q, (a i))
                V = a.volumes[sl]
                wJ = w * J
                ge = np.einsum("eq,eqm->em", wJ, flat, optimize=True) / V[:, None]
                lnJ = np.log(Jbar)
                dU = lam * lnJ / Jbar
                ddU = lam * (1.0 - lnJ) / Jbar**2
                # in the ((a i), (b k)) layout, by batched matmul: sum_q dU wJ dn_ai dn_bk
                # and V ddU ge_ai ge_bk as one more point, then the term with i and k
                # swapped (weights mu w - dU wJ) and mu G_ab delta_ik
                ext = np.concatenate([flat, ge[:, None, :]], axis=1)
                c = np.concatenate([dU[:, None] * wJ, (V * ddU)[:, None]], axis=1)
                M = np.matmul(np.swapaxes(ext * c[..., None], 1, 2), ext).reshape(e, 10, 3, 10, 3)
                cross = w * mu - dU[:, None] * wJ
                M2 = np.matmul(np.swapaxes(flat * cross[..., None], 1, 2), flat)
                M += M2.reshape(e, 10, 3, 10, 3).transpose(0, 1, 4, 3, 2)
                G = mu * self._G(sl)
                for i in range(3):
                    M[:, :, i, :, i] += G
                yield sl, M  # (e, a, i, b, k)

        return a._csr(gen())

    # ---------------------------------------------------------------- stresses
    def first_piola(self, u: np.ndarray) -> np.ndarray:
        """P at the quadrature points (E, Q, 3, 3), MPa, with the element-mean volumetric part."""
        out = []
        for sl in self.asm._chunks():
            F, J, Finv, _dN, _w, Jbar = self._kin(u, sl)
            FiT = np.swapaxes(Finv, 2, 3)
            vol = self.lam * np.log(Jbar)[:, None, None, None] / Jbar[:, None, None, None]
            out.append(self.mu * (F - FiT) + vol * J[:, :, None, None] * FiT)
        return np.concatenate(out)


def _det_inv(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """det F and F^-1 of a stack of 3 x 3 matrices by cofactors (14x numpy.linalg's det and
    inv on these stacks). Raises :class:`FESolveError` where det F <= 0, before dividing."""
    f = [[F[..., i, j] for j in range(3)] for i in range(3)]
    cof = np.empty_like(F)  # the adjugate, cof[..., j, i] the cofactor of F_ij
    for i in range(3):
        for j in range(3):
            i1, i2, j1, j2 = (i + 1) % 3, (i + 2) % 3, (j + 1) % 3, (j + 2) % 3
            cof[..., j, i] = f[i1][j1] * f[i2][j2] - f[i1][j2] * f[i2][j1]
    J = f[0][0] * cof[..., 0, 0] + f[0][1] * cof[..., 1, 0] + f[0][2] * cof[..., 2, 0]
    if not np.all(J > 0.0):
        raise FESolveError(
            f"{int(np.sum(~(J > 0.0)))} quadrature points turned inside out (det F <= 0): "
            "the step was too large for the mesh"
        )
    return J, cof / J[..., None, None]


def skfem_tangent(nodes: np.ndarray, tets: np.ndarray, u: np.ndarray, mat: Material):
    """The same tangent by scikit-fem's forms (the reference), in our dof numbering: the
    pointwise part as a BilinearForm over the linearised state, the volumetric part from the
    element means assembled with P0 (mass-lumped) exactly as the mean-dilatation method
    defines it."""
    from skfem import Basis, BilinearForm, ElementTetP0, asm
    from skfem.helpers import det, grad, inv

    from .elasticity import skfem_basis

    basis, to_ours = skfem_basis(nodes, tets)
    p0 = Basis(basis.mesh, ElementTetP0(), intorder=2)
    uh = basis.interpolate(u[to_ours])
    mu, lam = mat.mu, mat.lam

    def kin(w):
        F = grad(w["uh"]) + np.eye(3)[:, :, None, None]
        return F, det(F), inv(F)

    @BilinearForm
    def pointwise(du, v, w):
        _F, _J, Fi = kin(w)
        # mu grad du : grad v + mu (Fi^T grad du^T ...) : from -mu ln J
        gdu, gv = grad(du), grad(v)
        t1 = mu * np.einsum("ij...,ij...->...", gdu, gv)
        t2 = mu * np.einsum("Li...,kL...,Jk...,iJ...->...", Fi, gdu, Fi, gv)
        return t1 + t2

    @BilinearForm
    def dJ(du, q, w):  # d J / du . q, J F^-T : grad du
        _F, J, Fi = kin(w)
        return J * np.einsum("Ji...,iJ...->...", Fi, grad(du)) * q

    @BilinearForm
    def ddJ(du, v, w):  # J (F^-1_Ji F^-1_Lk - F^-1_Li F^-1_Jk) dv_iJ du_kL, weighted by dU
        _F, J, Fi = kin(w)
        gdu, gv = grad(du), grad(v)
        a = np.einsum("Ji...,iJ...->...", Fi, gv) * np.einsum("Lk...,kL...->...", Fi, gdu)
        b = np.einsum("Li...,kL...,Jk...,iJ...->...", Fi, gdu, Fi, gv)
        return w.c * J * (a - b)

    from skfem import Functional

    @Functional
    def jac(w):
        return det(grad(w["uh"]) + np.eye(3)[:, :, None, None])

    V = asm(BilinearForm(lambda p, q, w: p * q), p0).diagonal()
    Jbar = jac.elemental(basis, uh=uh) / V
    dU = lam * np.log(Jbar) / Jbar
    ddU = lam * (1.0 - np.log(Jbar)) / Jbar**2
    c = np.repeat(dU[:, None], basis.X.shape[1], axis=1)  # the element's dU at its points
    B = asm(dJ, basis, p0, uh=uh)  # (P0, dofs): V_e dJbar_e/du
    K = asm(pointwise, basis, uh=uh) + asm(ddJ, basis, uh=uh, c=c)
    K = K + B.T @ sp.diags(ddU / V) @ B
    P = sp.csr_matrix(
        (np.ones(basis.N), (to_ours, np.arange(basis.N))), shape=(3 * len(nodes), basis.N)
    )
    return (P @ K @ P.T).tocsr()
