"""Equilibria of the column: the energy, its derivatives, and the solvers (numpy, scipy).

State of one column: tilts theta_i and strains e_i (i = 1..l), with the column's end force:
P, the compressive force per column (N, positive in compression), and S, the shear force per
column (N). Height and horizontal travel of the top are

    H = a0 sum (1 + e_i) cos theta_i,     X = a0 sum (1 + e_i) sin theta_i.

Each is either held (a gap: the force is then a Lagrange multiplier, an unknown) or loaded
(the force is given and the length follows). Every beam then sits at a stationary point of the
single-beam potential kb th^2 + kc phi(th) + 1/2 k a0^2 e^2 + P a0 (1+e) cos th - S a0 (1+e) sin th,
which is what the chain method exploits. Stationarity of L = E + P H - S X with the held
lengths is solved by Newton's method on the KKT system with the analytic Hessian, batched over
many problems at once; stability is the positive definiteness of the Hessian of L reduced to
the held constraints' tangent space.

Convergence is measured row block by row block against the magnitude of the terms each is
made of (:func:`residual_scales`), so that it means the same for any constants. Short columns
use dense linear algebra; beyond :data:`DENSE_UP_TO` beams the Jacobian's block structure
(:class:`_Blocks`) makes a step and the stability O(l). Every loop honours the enclosing
:func:`time_budget`.

Forces on the whole cylinder are n times the column's: F = n P, F_s = n S.
"""

from __future__ import annotations

import math

import numpy as np

from .budget import out_of_time
from .params import ModelParams
from .state import Loading, State


# ------------------------------------------------------------------------- the energy
def contact(theta, theta_c):
    """phi, phi', phi'' of the contact term (|th| - th_c)^2 H(|th| - th_c)."""
    over = np.abs(theta) - theta_c
    on = over >= 0.0
    phi = np.where(on, over * over, 0.0)
    d1 = np.where(on, 2.0 * over * np.sign(theta), 0.0)
    d2 = np.where(on, 2.0, 0.0)
    return phi, d1, d2


def energy(p: ModelParams, theta, e):
    """E per column (J), any leading batch shape."""
    phi = contact(theta, p.theta_c)[0]
    return p.kb * (theta**2).sum(-1) + 0.5 * p.k * p.a0**2 * (e**2).sum(-1) + p.kc * phi.sum(-1)


def lengths(p: ModelParams, theta, e):
    """Height H and travel X of the column's top (m)."""
    return (p.a0 * ((1.0 + e) * np.cos(theta)).sum(-1), p.a0 * ((1.0 + e) * np.sin(theta)).sum(-1))


_LAYOUT: dict = {}


def _layout(l: int, m: int):
    """Flat positions in an (m, m) Jacobian of each beam's 2x2 block (theta_i, e_i), in the
    order (th th, th e, e th, e e), and the zero template with the constant e-e entries
    left to fill: building the Jacobian is then one fancy assignment, not four."""
    key = (l, m)
    if key not in _LAYOUT:
        i = np.arange(l)
        rows = np.stack([i, i, l + i, l + i], axis=1)
        cols = np.stack([i, l + i, i, l + i], axis=1)
        _LAYOUT[key] = (rows * m + cols).ravel()
    return _LAYOUT[key]


def _kkt_terms(p: ModelParams, ld: Loading, theta, e, P, S):
    """The KKT residual R (B, m) and the Jacobian's parts: per beam the 2x2 block
    [[a, b], [b, k a0^2]] over (theta_i, e_i), and the held lengths' gradients."""
    B, l = theta.shape
    a0, k = p.a0, p.k
    c, s = np.cos(theta), np.sin(theta)
    over = np.abs(theta) - p.theta_c
    on = over >= 0.0
    d1 = np.where(on, 2.0 * over * np.sign(theta), 0.0)  # the contact term's phi', phi''
    one = 1.0 + e
    Pc, Sc = P[:, None], S[:, None]
    Ps_Sc = Pc * s + Sc * c
    Pc_Ss = Pc * c - Sc * s
    m = 2 * l + int(ld.hold_height) + int(ld.hold_travel)
    R = np.empty((B, m))
    R[:, :l] = 2.0 * p.kb * theta + p.kc * d1 - a0 * one * Ps_Sc
    R[:, l : 2 * l] = k * a0 * a0 * e + a0 * Pc_Ss
    a = 2.0 * p.kb + p.kc * np.where(on, 2.0, 0.0) - a0 * one * Pc_Ss
    b = -a0 * Ps_Sc
    scale = k * a0  # constraint rows in N m, like the others
    grad_H = np.empty((B, 2 * l))  # dH / d(theta, e)
    grad_H[:, :l], grad_H[:, l:] = -a0 * one * s, a0 * c
    grad_X = np.empty((B, 2 * l))
    grad_X[:, :l], grad_X[:, l:] = a0 * one * c, a0 * s
    col = 2 * l
    if ld.hold_height:
        R[:, col] = scale * (a0 * (one * c).sum(-1) - ld.height)
        col += 1
    if ld.hold_travel:
        R[:, col] = scale * (a0 * (one * s).sum(-1) - ld.travel)
    return R, _Blocks(a, b, k * a0 * a0, grad_H, grad_X, scale, ld.hold_height, ld.hold_travel)


def _kkt(p: ModelParams, ld: Loading, theta, e, P, S):
    """Residual (B, m) and Jacobian (B, m, m) of the KKT system; m = 2l + #held."""
    R, blocks = _kkt_terms(p, ld, theta, e, P, S)
    return R, blocks.dense(), blocks.gH, blocks.gX


def _kkt_system(p: ModelParams, ld: Loading, theta, e, P, S):
    """The residual and the Jacobian in the form the column's size calls for: dense for a few
    beams, its block structure for tall columns (:data:`DENSE_UP_TO`)."""
    R, blocks = _kkt_terms(p, ld, theta, e, P, S)
    if theta.shape[1] <= DENSE_UP_TO:
        return R, _Dense(blocks.dense(), theta.shape[1], int(ld.hold_height) + int(ld.hold_travel))
    return R, blocks


DENSE_UP_TO = 16  # beams: beyond, Newton steps and stability use the block structure, O(l)


class _Dense:
    """A batch of KKT Jacobians as dense (B, m, m) arrays (LAPACK solves: O(l^3))."""

    def __init__(self, Jm, l: int, held: int):
        self.Jm, self.l, self.held = Jm, l, held

    def take(self, sel):
        return _Dense(self.Jm[sel], self.l, self.held)

    def copy(self):
        return _Dense(self.Jm.copy(), self.l, self.held)

    def put(self, idx, other, sel):
        self.Jm[idx] = other.Jm[sel]

    def solve(self, rhs):
        """J x = rhs per problem (least squares where J is singular)."""
        try:
            return np.linalg.solve(self.Jm, rhs[..., None])[..., 0]
        except np.linalg.LinAlgError:
            return np.stack([_lstsq(J1, r1) for J1, r1 in zip(self.Jm, rhs, strict=True)])

    def min_eig(self) -> np.ndarray:
        return _min_eig_dense(self.Jm, self.l, self.held)


class _Blocks:
    """A batch of KKT Jacobians by their structure: per beam the 2x2 block [[a, b], [b, C]]
    over (theta_i, e_i), bordered by the held lengths' gradients gH, gX (columns d r/dP = gH,
    d r/dS = -gX; rows scale gH, scale gX). A Newton step is then the blocks' closed-form
    inverses and a Schur complement of at most 2x2; the stability, the count of eigenvalues
    below a shift (Sylvester's inertia through the same Schur complement), bisected."""

    def __init__(self, a, b, C, gH, gX, scale, hold_height, hold_travel):
        self.a, self.b, self.C, self.gH, self.gX = a, b, C, gH, gX
        self.scale, self.hold_height, self.hold_travel = scale, hold_height, hold_travel

    def _rows(self):
        return [g for g, h in ((self.gH, self.hold_height), (self.gX, self.hold_travel)) if h]

    def take(self, sel):
        C = self.C if np.ndim(self.C) == 0 else self.C[sel]  # per problem when shifted
        return _Blocks(
            self.a[sel], self.b[sel], C, self.gH[sel], self.gX[sel], self.scale,
            self.hold_height, self.hold_travel,
        )  # fmt: skip

    def copy(self):
        return self.take(slice(None))

    def put(self, idx, other, sel):
        for f in ("a", "b", "gH", "gX"):
            getattr(self, f)[idx] = getattr(other, f)[sel]

    def dense(self):
        """The (B, m, m) Jacobian these blocks describe."""
        B, l = self.a.shape
        held = int(self.hold_height) + int(self.hold_travel)
        m = 2 * l + held
        Jm = np.zeros((B, m, m))
        blocks = np.empty((B, l, 4))
        blocks[:, :, 0] = self.a
        blocks[:, :, 1] = blocks[:, :, 2] = self.b
        blocks[:, :, 3] = self.C
        Jm.reshape(B, m * m)[:, _layout(l, m)] = blocks.reshape(B, 4 * l)
        col = 2 * l
        if self.hold_height:
            Jm[:, col, : 2 * l] = self.scale * self.gH
            Jm[:, : 2 * l, col] = self.gH  # d r / d P
            col += 1
        if self.hold_travel:
            Jm[:, col, : 2 * l] = self.scale * self.gX
            Jm[:, : 2 * l, col] = -self.gX  # d r / d S
        return Jm

    def _kinv(self, vt, ve, det):
        """The blocks' inverse applied to (vt, ve) (B, l) each."""
        return (self.C * vt - self.b * ve) / det, (self.a * ve - self.b * vt) / det

    def solve(self, rhs):
        """J x = rhs per problem, rhs = (r, rc): x = K^-1 (r - U y) with
        (V K^-1 U) y = V K^-1 r - rc, K the blocks, U the multipliers' columns, V the
        constraint rows. Where a block or the Schur complement is (nearly) singular, the
        dense step (least squares) instead."""
        B, l = self.a.shape
        C, a, b = self.C, self.a, self.b
        det = a * C - b * b
        cols = []  # (theta, e) parts of the multipliers' columns
        if self.hold_height:
            cols.append(self.gH)
        if self.hold_travel:
            cols.append(-self.gX)
        rows = [self.scale * g for g in self._rows()]
        nc = len(cols)
        out = np.empty_like(rhs)
        with np.errstate(all="ignore"):
            bad = ~(np.abs(det) > 1e-13 * (np.abs(a) * C + b * b)).all(axis=1)
            wt, we = self._kinv(rhs[:, :l], rhs[:, l : 2 * l], det)
            if nc:
                ku = [self._kinv(u[:, :l], u[:, l:], det) for u in cols]
                Sm = np.empty((B, nc, nc))
                rs = np.empty((B, nc))
                for j, v in enumerate(rows):
                    vt, ve = v[:, :l], v[:, l:]
                    rs[:, j] = (vt * wt + ve * we).sum(1) - rhs[:, 2 * l + j]
                    for k2, (ut, ue) in enumerate(ku):
                        Sm[:, j, k2] = (vt * ut + ve * ue).sum(1)
                if nc == 1:
                    dS = Sm[:, 0, 0]
                    y = rs / dS[:, None]
                    bad |= ~(np.abs(dS) > 0)
                else:
                    dS = Sm[:, 0, 0] * Sm[:, 1, 1] - Sm[:, 0, 1] * Sm[:, 1, 0]
                    y = np.stack(
                        [
                            (Sm[:, 1, 1] * rs[:, 0] - Sm[:, 0, 1] * rs[:, 1]) / dS,
                            (Sm[:, 0, 0] * rs[:, 1] - Sm[:, 1, 0] * rs[:, 0]) / dS,
                        ],
                        axis=1,
                    )
                    norm = np.abs(Sm).reshape(B, -1).max(axis=1)
                    bad |= ~(np.abs(dS) > 1e-13 * norm * norm)
                xt = wt - sum(y[:, [j]] * ut for j, (ut, _) in enumerate(ku))
                xe = we - sum(y[:, [j]] * ue for j, (_, ue) in enumerate(ku))
                out[:, 2 * l :] = y
            else:
                xt, xe = wt, we
            out[:, :l], out[:, l : 2 * l] = xt, xe
            bad |= ~np.isfinite(out).all(axis=1)
        if bad.any():
            idx = np.flatnonzero(bad)
            out[idx] = _Dense(self.take(idx).dense(), l, nc).solve(rhs[idx])
        return out

    def lowest_mode(self, lam, iters: int = 8) -> np.ndarray:
        """The eigenvector (B, 2l) of the eigenvalue ``lam`` (the smallest, from
        :meth:`min_eig`) on the constraints' null space: inverse iteration with the bordered
        system shifted just below it (each solve is the O(l) one)."""
        B, l = self.a.shape
        nc = len(self._rows())
        sigma = lam - 1e-7 * (np.abs(lam) + self.C)
        x = np.zeros((B, 2 * l))
        x[:, :l] = 1.0 + 0.01 * np.arange(l)  # not orthogonal to the mode, in practice
        shifted = _Blocks(
            self.a - sigma[:, None], self.b, self.C - sigma[:, None], self.gH, self.gX,
            self.scale, self.hold_height, self.hold_travel,
        )  # fmt: skip
        for _ in range(iters):
            sol = shifted.solve(np.concatenate([x, np.zeros((B, nc))], axis=1))[:, : 2 * l]
            norm = np.linalg.norm(sol, axis=1, keepdims=True)
            x = np.where(norm > 0, sol / np.where(norm > 0, norm, 1.0), x)
        return x

    def min_eig(self) -> np.ndarray:
        """Smallest eigenvalue of the blocks on the constraints' null space, by bisection on
        the inertia: #(eigenvalues < lam) = #neg(K - lam) + #pos(A (K - lam)^-1 A^T) - c
        (Haynsworth), between the interlacing bounds lam_1(K) and lam_{1+c}(K)."""
        B, l = self.a.shape
        a, b, C = self.a, self.b, self.C
        half = 0.5 * (a - C)
        rad = np.sqrt(half * half + b * b)
        mu = np.concatenate([0.5 * (a + C) - rad, 0.5 * (a + C) + rad], axis=1)  # (B, 2l)
        rows = self._rows()
        nc = len(rows)
        if 2 * l - nc <= 0:
            return np.full(B, np.inf)
        if not nc:
            return mu.min(axis=1)
        lo = mu.min(axis=1)
        hi = np.partition(mu, nc, axis=1)[:, nc]
        span = np.maximum(hi - lo, 1e-300)
        lo, hi = lo - 1e-12 * span, hi + 1e-12 * span
        At = [g[:, :l] for g in rows]
        Ae = [g[:, l:] for g in rows]
        with np.errstate(all="ignore"):
            for _ in range(64):
                lam = 0.5 * (lo + hi)
                L = lam[:, None]
                am, cm = a - L, C - L
                D = am * cm - b * b
                neg_k = np.where(D < 0, 1, np.where(am + cm < 0, 2, 0)).sum(axis=1)
                S = np.empty((B, nc, nc))
                for j in range(nc):
                    for k2 in range(j, nc):
                        v = (At[j] * At[k2] * cm - b * (At[j] * Ae[k2] + Ae[j] * At[k2])
                             + Ae[j] * Ae[k2] * am) / D  # fmt: skip
                        S[:, j, k2] = S[:, k2, j] = v.sum(axis=1)
                if nc == 1:
                    pos_s = (S[:, 0, 0] > 0).astype(int)
                else:
                    dS = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] ** 2
                    tr = S[:, 0, 0] + S[:, 1, 1]
                    pos_s = np.where(dS < 0, 1, np.where(tr > 0, 2, 0))
                below = neg_k + pos_s - nc >= 1
                hi = np.where(below, lam, hi)
                lo = np.where(below, lo, lam)
                if (hi - lo <= 1e-15 * np.maximum(np.abs(hi), span)).all():
                    break
        out = 0.5 * (lo + hi)
        finite = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
        return np.where(finite, out, np.nan)


def _unpack(ld: Loading, z, l):
    theta, e = z[:, :l], z[:, l : 2 * l]
    col = 2 * l
    if ld.hold_height:
        P = z[:, col]
        col += 1
    else:
        P = ld.height
    S = z[:, col] if ld.hold_travel else ld.travel
    return theta, e, P, S


def _pack(ld: Loading, theta, e, P, S):
    parts = [theta, e]
    if ld.hold_height:
        parts.append(P[:, None])
    if ld.hold_travel:
        parts.append(S[:, None])
    return np.concatenate(parts, axis=1)


def reduced_min_eig(p: ModelParams, ld: Loading, theta, e, P, S) -> np.ndarray:
    """Smallest eigenvalue of the Hessian of L on the held constraints' tangent space.

    +inf where that space is empty (one beam with both its height and travel held: the state
    is fixed by the constraints, and trivially stable); NaN where the Hessian is not finite.
    """
    with np.errstate(all="ignore"):
        return _kkt_system(p, ld, theta, e, P, S)[1].min_eig()


def _min_eig_dense(Jm, l: int, c: int) -> np.ndarray:
    """:func:`reduced_min_eig` from a dense KKT Jacobian: its top-left block is the Hessian of
    L, its constraint rows the held lengths' gradients (x k a0)."""
    n = 2 * l
    B = Jm.shape[0]
    if n - c <= 0:
        return np.full(B, np.inf)
    Hl = Jm[:, :n, :n]
    if c:
        # an orthonormal basis of the null space of the constraint rows: the last n - c
        # columns of a complete QR of their transpose (cheaper than an SVD, same space)
        Q = np.linalg.qr(np.swapaxes(Jm[:, n : n + c, :n], 1, 2), mode="complete")[0]
        Z = Q[:, :, c:]
        Hr = np.swapaxes(Z, 1, 2) @ Hl @ Z
    else:
        Hr = Hl
    out = np.full(B, np.nan)
    ok = np.isfinite(Hr).all(axis=(1, 2))
    if ok.all():
        try:
            return np.linalg.eigvalsh(Hr)[:, 0]
        except np.linalg.LinAlgError:
            pass
    for i in np.flatnonzero(ok):  # one at a time: an eigensolver failure costs one answer
        try:
            out[i] = np.linalg.eigvalsh(Hr[i])[0]
        except np.linalg.LinAlgError:
            pass
    return out


MARGINAL = 1e-5  # relative to k a0^2


def residual_scales(p: ModelParams, P, S):
    """The magnitude of the terms that make up the KKT rows (N m), per problem: (tilt rows,
    the other rows). Double precision resolves a row to about eps times its terms, so each
    row block is converged relative to its own terms: k_b and k r^2 enter the tilt rows only,
    and where they dwarf k a0^2 (a soft k, a stiff hinge) a tolerance on k a0^2 alone can
    never be met."""
    base = p.k * p.a0 * p.a0 + p.a0 * (np.abs(P) + np.abs(S))
    return base + 2.0 * (p.kb + p.kc), base


def scaled_residual(p: ModelParams, R, l: int, P, S) -> np.ndarray:
    """The KKT residual with each row block divided by its terms' magnitude (dimensionless):
    what :func:`newton`'s ``tol`` bounds."""
    return _weighted(R, l, *residual_scales(p, P, S))


def _weighted(R, l: int, tilt, base) -> np.ndarray:
    a = np.einsum("bi,bi->b", R[:, :l], R[:, :l]) / (tilt * tilt)
    b = np.einsum("bi,bi->b", R[:, l:], R[:, l:]) / (base * base)
    return np.sqrt(a + b)


def newton(
    p: ModelParams, ld: Loading, theta0, e0=None, P0=None, S0=None, *, tol=1e-13, max_iter=60
) -> State:
    """Newton's method on the KKT system, batched; backtracking on the residual norm.

    Converges to the stationary point nearest its start, whatever its stability (so started
    on the symmetric saddle it stays there): the returned ``min_eig`` says which it found.
    ``tol`` bounds the residual relative to the magnitude of its terms
    (:func:`scaled_residual`); at most ``max_iter`` iterations, and none once the
    :func:`time_budget` is spent (those problems come back unconverged).
    """
    theta = np.array(theta0, dtype=float, ndmin=2)
    B, l = theta.shape
    e = np.zeros_like(theta) if e0 is None else np.array(e0, dtype=float, ndmin=2)
    P = np.zeros(B) if P0 is None else np.broadcast_to(np.asarray(P0, float), (B,)).copy()
    S = np.zeros(B) if S0 is None else np.broadcast_to(np.asarray(S0, float), (B,)).copy()
    if not ld.hold_height:
        P = ld.height.copy()
    if not ld.hold_travel:
        S = ld.travel.copy()
    z = _pack(ld, theta, e, P, S)
    if B == 1 and l < ONE_PROBLEM_BELOW:
        return _newton_one(p, ld, z[0], l, tol, max_iter)
    with np.errstate(all="ignore"):  # far trial steps may overflow: refused below, by value
        R, Jm = _kkt_system(p, ld, *_unpack(ld, z, l))
        J_all = Jm.copy()  # the Jacobian at each problem's current state, for min_eig
        norm = np.linalg.norm(R, axis=1)
        scaled = scaled_residual(p, R, l, *_unpack(ld, z, l)[2:])
        idx = np.flatnonzero(~(scaled <= tol))
        R, Jm = R[idx], Jm.take(idx)
        stalls = np.zeros(B, int)
        it = 0
        while len(idx) and it < max_iter and not out_of_time():
            it += 1
            sub = _sub(ld, idx)
            step = Jm.solve(-R)
            t = np.ones(len(idx))
            zi, ni = z[idx], scaled[idx]
            # the merit is the residual as the convergence test weighs it: a plain norm lets
            # the stiffest rows (k_b >> k a0^2) veto the steps the others need, and Newton
            # stalls
            for _ in range(12):  # backtrack until the residual falls (kinks, far starts)
                trial = zi + t[:, None] * step
                Rt, Jt = _kkt_system(p, sub, *_unpack(sub, trial, l))
                nt = scaled_residual(p, Rt, l, *_unpack(sub, trial, l)[2:])
                bad = ~(nt < ni) & (t > 1e-3)
                if not bad.any():
                    break
                t[bad] *= 0.5
            # a step that left the finite numbers is refused: that problem stops, unconverged
            finite = np.isfinite(nt) & np.isfinite(trial).all(axis=1)
            moved = idx[finite]
            z[moved] = trial[finite]
            norm[moved] = np.linalg.norm(Rt[finite], axis=1)
            J_all.put(moved, Jt, finite)
            scaled[moved] = nt[finite]
            # no step length reduced the residual: a (near-)singular system, where Newton
            # only creeps; three such steps in a row and that problem stops, unconverged
            stalls[idx] = np.where(nt < ni, 0, stalls[idx] + 1)
            keep = finite & ~(nt <= tol) & (stalls[idx] < 3)
            idx, R, Jm = idx[keep], Rt[keep], Jt.take(keep)
    theta, e, P, S = _unpack(ld, z, l)
    theta, e = theta.copy(), e.copy()
    P, S = np.array(P, dtype=float), np.array(S, dtype=float)
    finite = np.isfinite(theta).all(1) & np.isfinite(e).all(1) & np.isfinite(P) & np.isfinite(S)
    ok = (scaled <= tol * 10.0) & finite
    eig = np.full(B, np.nan)  # a diverged problem has no curvature to report
    with np.errstate(all="ignore"):  # a far, unconverged state may overflow its energy
        if finite.all():
            eig = J_all.min_eig()
        elif finite.any():
            eig[finite] = J_all.take(finite).min_eig()
        E = energy(p, theta, e)
    ref = p.k * p.a0**2
    return State(theta, e, P, S, E, norm, ok, eig, it, MARGINAL * ref)


ONE_PROBLEM_BELOW = 8  # beams: one problem of a column this short iterates in plain floats


def _kkt_one(p: ModelParams, ld: Loading, z, l: int):
    """:func:`_kkt` for one problem in plain floats: the residual (m,) and Jacobian (m, m)
    lists. The same operations in the same order (numpy's cos and sin, sums of fewer than 8
    terms in sequence), so the same numbers, at a fraction of numpy's per-call cost."""
    a0, k, kb, kc, tc = p.a0, p.k, p.kb, p.kc, p.theta_c
    zl = z.tolist()
    th, e = zl[:l], zl[l : 2 * l]
    col = 2 * l
    if ld.hold_height:
        P, col = zl[col], col + 1
    else:
        P = float(ld.height[0])
    S = zl[col] if ld.hold_travel else float(ld.travel[0])
    cs, sn = np.cos(z[:l]).tolist(), np.sin(z[:l]).tolist()
    m = 2 * l + int(ld.hold_height) + int(ld.hold_travel)
    R = [0.0] * m
    J = [[0.0] * m for _ in range(m)]
    scale, ka2 = k * a0, k * a0 * a0
    ch, cx = 2 * l, 2 * l + int(ld.hold_height)
    sum_h = sum_x = 0.0
    for i in range(l):
        t, c, s, one = th[i], cs[i], sn[i], 1.0 + e[i]
        over = abs(t) - tc
        on = over >= 0.0
        d1 = (2.0 * over * (1.0 if t > 0 else -1.0 if t < 0 else 0.0)) if on else 0.0
        ps_sc, pc_ss = P * s + S * c, P * c - S * s
        R[i] = 2.0 * kb * t + kc * d1 - a0 * one * ps_sc
        R[l + i] = ka2 * e[i] + a0 * pc_ss
        J[i][i] = 2.0 * kb + kc * (2.0 if on else 0.0) - a0 * one * pc_ss
        J[i][l + i] = J[l + i][i] = -a0 * ps_sc
        J[l + i][l + i] = ka2
        gh_t, gh_e, gx_t, gx_e = -a0 * one * s, a0 * c, a0 * one * c, a0 * s
        if ld.hold_height:
            J[ch][i], J[ch][l + i] = scale * gh_t, scale * gh_e
            J[i][ch], J[l + i][ch] = gh_t, gh_e
        if ld.hold_travel:
            J[cx][i], J[cx][l + i] = scale * gx_t, scale * gx_e
            J[i][cx], J[l + i][cx] = -gx_t, -gx_e
        sum_h += one * c
        sum_x += one * s
    if ld.hold_height:
        R[ch] = scale * (a0 * sum_h - float(ld.height[0]))
    if ld.hold_travel:
        R[cx] = scale * (a0 * sum_x - float(ld.travel[0]))
    return R, J, P, S


def _scaled_one(p: ModelParams, R, l: int, P: float, S: float) -> float:
    base = p.k * p.a0 * p.a0 + p.a0 * (abs(P) + abs(S))
    tilt = base + 2.0 * (p.kb + p.kc)
    a = sum(r * r for r in R[:l]) / (tilt * tilt)
    b = sum(r * r for r in R[l:]) / (base * base)
    return math.sqrt(a + b) if a + b < math.inf else math.inf


def _newton_one(p: ModelParams, ld: Loading, z, l: int, tol: float, max_iter: int) -> State:
    """:func:`newton` for a single problem of a short column: the same iteration (backtracking
    on the scaled residual, the stall rule, the budget), without a batch's bookkeeping. The
    continuation of one path and every release's polish run through here."""
    with np.errstate(all="ignore"):
        R, J, P, S = _kkt_one(p, ld, z, l)
        scaled = _scaled_one(p, R, l, P, S)
        it = stalls = 0
        while not scaled <= tol and it < max_iter and not out_of_time():
            it += 1
            Jm = np.array(J)
            try:
                step = np.linalg.solve(Jm, -np.array(R))
            except np.linalg.LinAlgError:
                step = _lstsq(Jm, np.array(R))
            t = 1.0
            for _ in range(12):  # backtrack until the residual falls (kinks, far starts)
                trial = z + t * step
                Rt, Jt, Pt, St = _kkt_one(p, ld, trial, l)
                nt = _scaled_one(p, Rt, l, Pt, St)
                if nt < scaled or not t > 1e-3:
                    break
                t *= 0.5
            if not (math.isfinite(nt) and np.isfinite(trial).all()):
                break  # a step that left the finite numbers is refused: unconverged
            stalls = 0 if nt < scaled else stalls + 1
            z, R, J, P, S, scaled = trial, Rt, Jt, Pt, St, nt
            if stalls >= 3:  # a (near-)singular system: Newton only creeps
                break
        theta, e = z[None, :l].copy(), z[None, l : 2 * l].copy()
        Pa, Sa = np.array([P]), np.array([S])
        finite = bool(np.isfinite(z).all())
        held = int(ld.hold_height) + int(ld.hold_travel)
        eig = _min_eig_dense(np.array(J)[None], l, held) if finite else np.full(1, np.nan)
        E = energy(p, theta, e)
    ok = np.array([bool(scaled <= tol * 10.0) and finite])
    norm = np.array([math.sqrt(sum(r * r for r in R))])
    ref = p.k * p.a0**2
    return State(theta, e, Pa, Sa, E, norm, ok, eig, it, MARGINAL * ref)


def _lstsq(J1, r1):
    """The least-squares Newton step of one singular system (zeros where even that fails)."""
    try:
        return np.linalg.lstsq(J1, -r1, rcond=None)[0]
    except np.linalg.LinAlgError:
        return np.zeros_like(r1)


def _sub(ld: Loading, idx) -> Loading:
    return Loading(ld.height[idx], ld.travel[idx], ld.hold_height, ld.hold_travel)
