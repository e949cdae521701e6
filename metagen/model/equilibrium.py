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

Forces on the whole cylinder are n times the column's: F = n P, F_s = n S.
"""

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


def _kkt(p: ModelParams, ld: Loading, theta, e, P, S):
    """Residual (B, m) and Jacobian (B, m, m) of the KKT system; m = 2l + #held."""
    B, l = theta.shape
    a0, k = p.a0, p.k
    c, s = np.cos(theta), np.sin(theta)
    _, d1, d2 = contact(theta, p.theta_c)
    one = 1.0 + e
    Pc, Sc = P[:, None], S[:, None]
    r_th = 2.0 * p.kb * theta + p.kc * d1 - a0 * one * (Pc * s + Sc * c)
    r_e = k * a0 * a0 * e + a0 * (Pc * c - Sc * s)
    H, X = lengths(p, theta, e)
    held = [i for i, h in enumerate((ld.hold_height, ld.hold_travel)) if h]
    m = 2 * l + len(held)
    R = np.zeros((B, m))
    R[:, :l], R[:, l : 2 * l] = r_th, r_e
    Jm = np.zeros((B, m, m))
    ii = np.arange(l)
    Jm[:, ii, ii] = 2.0 * p.kb + p.kc * d2 - a0 * one * (Pc * c - Sc * s)
    Jm[:, ii, l + ii] = -a0 * (Pc * s + Sc * c)
    Jm[:, l + ii, ii] = -a0 * (Pc * s + Sc * c)
    Jm[:, l + ii, l + ii] = k * a0 * a0
    scale = k * a0  # constraint rows in N m, like the others
    grad_H = np.concatenate([-a0 * one * s, a0 * c], axis=1)  # dH / d(theta, e)
    grad_X = np.concatenate([a0 * one * c, a0 * s], axis=1)
    col = 2 * l
    if ld.hold_height:
        R[:, col] = scale * (H - ld.height)
        Jm[:, col, : 2 * l] = scale * grad_H
        Jm[:, : 2 * l, col] = grad_H  # d r / d P
        col += 1
    if ld.hold_travel:
        R[:, col] = scale * (X - ld.travel)
        Jm[:, col, : 2 * l] = scale * grad_X
        Jm[:, : 2 * l, col] = -grad_X  # d r / d S
    return R, Jm, grad_H, grad_X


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
    """Smallest eigenvalue of the Hessian of L on the held constraints' tangent space."""
    _, Jm, gH, gX = _kkt(p, ld, theta, e, P, S)
    l = theta.shape[1]
    Hl = Jm[:, : 2 * l, : 2 * l]
    rows = [g for g, h in ((gH, ld.hold_height), (gX, ld.hold_travel)) if h]
    if rows:
        A = np.stack(rows, axis=1)  # (B, c, 2l)
        _, _, vt = np.linalg.svd(A)
        Z = vt[:, len(rows) :, :]  # (B, 2l - c, 2l) null space rows
        Hr = Z @ Hl @ np.swapaxes(Z, 1, 2)
    else:
        Hr = Hl
    return np.linalg.eigvalsh(Hr)[:, 0]


MARGINAL = 1e-5  # relative to k a0^2


def newton(
    p: ModelParams, ld: Loading, theta0, e0=None, P0=None, S0=None, *, tol=1e-13, max_iter=60
) -> State:
    """Newton's method on the KKT system, batched; backtracking on the residual norm.

    Converges to the stationary point nearest its start, whatever its stability (so started
    on the symmetric saddle it stays there): the returned ``min_eig`` says which it found.
    ``tol`` is relative to k a0^2.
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
    ref = p.k * p.a0**2
    R, Jm, *_ = _kkt(p, ld, *_unpack(ld, z, l))
    norm = np.linalg.norm(R, axis=1)
    idx = np.flatnonzero(norm > tol * ref)
    R, Jm = R[idx], Jm[idx]
    it = 0
    while len(idx) and it < max_iter:
        it += 1
        sub = _sub(ld, idx)
        try:
            step = np.linalg.solve(Jm, -R[..., None])[..., 0]
        except np.linalg.LinAlgError:
            step = np.stack(
                [np.linalg.lstsq(J1, -r1, rcond=None)[0] for J1, r1 in zip(Jm, R, strict=True)]
            )
        t = np.ones(len(idx))
        zi, ni = z[idx], norm[idx]
        for _ in range(12):  # backtrack until the residual falls (kinks, far starts)
            trial = zi + t[:, None] * step
            Rt, Jt, *_ = _kkt(p, sub, *_unpack(sub, trial, l))
            nt = np.linalg.norm(Rt, axis=1)
            bad = ~(nt < ni) & (t > 1e-3)
            if not bad.any():
                break
            t[bad] *= 0.5
        # a step that left the finite numbers is refused: that problem stops, unconverged
        finite = np.isfinite(nt) & np.isfinite(trial).all(axis=1)
        z[idx[finite]] = trial[finite]
        norm[idx[finite]] = nt[finite]
        keep = finite & (nt > tol * ref)
        idx, R, Jm = idx[keep], Rt[keep], Jt[keep]
    theta, e, P, S = _unpack(ld, z, l)
    theta, e = theta.copy(), e.copy()
    P, S = np.array(P, dtype=float), np.array(S, dtype=float)
    finite = np.isfinite(theta).all(1) & np.isfinite(e).all(1) & np.isfinite(P) & np.isfinite(S)
    ok = (norm <= tol * ref * 10.0) & finite
    eig = np.full(B, np.nan)  # a diverged problem has no curvature to report
    if finite.any():
        f = np.flatnonzero(finite)
        eig[f] = reduced_min_eig(p, _sub(ld, f), theta[f], e[f], P[f], S[f])
    return State(theta, e, P, S, energy(p, theta, e), norm, ok, eig, it, MARGINAL * ref)


def _sub(ld: Loading, idx) -> Loading:
    return Loading(ld.height[idx], ld.travel[idx], ld.hold_height, ld.hold_travel)


# ------------------------------------------------------ constraints eliminated (for scipy)
def _reduced_gap(p: ModelParams, H: float, X: float, theta, c, s):
    """:func:`reduced_energy` with both lengths held, in scalars: the descent's inner loop.
    None where the tilts are (nearly) parallel, which the general path handles."""
    over = np.abs(theta) - p.theta_c
    on = over > 0.0
    g00, g01, g11 = float(c @ c), float(c @ s), float(s @ s)
    det = g00 * g11 - g01 * g01
    if not abs(det) > 1e-12 * (g00 * g11 + 1e-300):
        return None
    c0, c1 = H / p.a0 - float(c.sum()), X / p.a0 - float(s.sum())
    w0, w1 = (g11 * c0 - g01 * c1) / det, (g00 * c1 - g01 * c0) / det
    if not (abs(w0) < 1e150 and abs(w1) < 1e150):  # nearly parallel: an optimiser's far probe
        return np.inf, np.full_like(theta, np.nan), np.full_like(theta, np.nan), np.nan, np.nan
    ka2 = p.k * p.a0 * p.a0
    E = (
        p.kb * float(theta @ theta)
        + p.kc * float((over * over)[on].sum())
        + 0.5 * ka2 * (c0 * w0 + c1 * w1)
    )
    d1 = np.where(on, 2.0 * over * np.sign(theta), 0.0)
    s2, c2 = 2.0 * s * c, c * c - s * s
    grad = (
        2.0 * p.kb * theta
        + p.kc * d1
        + ka2 * (w0 * s - w1 * c)
        - 0.5 * ka2 * (-s2 * w0 * w0 + 2.0 * c2 * w0 * w1 + s2 * w1 * w1)
    )
    lam0, lam1 = p.k * p.a0 * w0, p.k * p.a0 * w1
    return E, grad, w0 * c + w1 * s, -lam0, lam1


def reduced_energy(p: ModelParams, ld: Loading, theta, want_grad=True):
    """Energy of the tilts alone for a held gap, strains eliminated exactly.

    With the tilts fixed the strains enter quadratically under the held lengths, so their best
    value is the least-norm solution e = M^T G^+ c (M the rows cos th_i, sin th_i of the held
    lengths, G = M M^T, c the lengths' shortfall); the energy is then
    kb sum th^2 + kc sum phi + 1/2 k a0^2 c^T G^+ c, smooth and unconstrained in theta.
    One problem (ld of size 1); returns (E, dE/dtheta, e, P, S).
    """
    if not np.isfinite(theta).all():  # a diverged descent: infinitely bad, never accepted
        nan = np.full_like(theta, np.nan)
        return np.inf, nan, nan, np.nan, np.nan
    c, s = np.cos(theta), np.sin(theta)
    if ld.hold_height and ld.hold_travel:
        out = _reduced_gap(p, ld.height[0], ld.travel[0], theta, c, s)
        if out is not None:
            return out if want_grad else (out[0], None, *out[2:])
    phi, d1, _ = contact(theta, p.theta_c)
    rows, short = [], []
    if ld.hold_height:
        rows.append(c)
        short.append(ld.height[0] / p.a0 - c.sum())
    if ld.hold_travel:
        rows.append(s)
        short.append(ld.travel[0] / p.a0 - s.sum())
    M = np.array(rows)
    G = M @ M.T
    cv = np.array(short)
    if len(rows) == 2:  # (near-)parallel beams, which _reduced_gap leaves to here
        w = np.linalg.lstsq(G, cv, rcond=None)[0]  # the least-norm answer
    else:
        w = cv / G[0, 0]
    ka2 = p.k * p.a0**2
    E = p.kb * (theta**2).sum() + p.kc * phi.sum() + 0.5 * ka2 * cv @ w
    e = M.T @ w
    lam = p.k * p.a0 * w  # multipliers of the held lengths, N
    j = 0
    P = S = 0.0
    if ld.hold_height:
        P = -lam[j]
        j += 1
    if ld.hold_travel:
        S = lam[j]
    if not want_grad:
        return E, None, e, P, S
    # dE/dth_i = 2 kb th + kc phi' + ka2 (w . dc/dth_i) - 1/2 ka2 w^T dG/dth_i w
    dc = []
    if ld.hold_height:
        dc.append(s)
    if ld.hold_travel:
        dc.append(-c)
    dc = np.array(dc)  # (rows, l)
    grad = 2.0 * p.kb * theta + p.kc * d1 + ka2 * (w @ dc)
    if len(rows) == 2:
        s2, c2 = np.sin(2 * theta), np.cos(2 * theta)
        quad = -s2 * w[0] ** 2 + 2.0 * c2 * w[0] * w[1] + s2 * w[1] ** 2
    else:
        dm = -s if ld.hold_height else c
        quad = 2.0 * M[0] * dm * w[0] ** 2
    grad -= 0.5 * ka2 * quad
    return E, grad, e, P, S
