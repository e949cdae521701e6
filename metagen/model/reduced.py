"""The column's energy with its held lengths eliminated, for scipy's minimisers and the
energy descent that releases a state that lost stability (:func:`reduced_energy`)."""

from __future__ import annotations

import math

import numpy as np

from .equilibrium import contact
from .params import ModelParams
from .state import Loading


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
    c0, c1 = float(H) / p.a0 - float(c.sum()), float(X) / p.a0 - float(s.sum())
    num0, num1 = g11 * c0 - g01 * c1, g00 * c1 - g01 * c0
    # nearly parallel tilts (an optimiser's far probe) would need strains beyond any
    # meaning: infinitely bad, checked before dividing so that nothing overflows
    if not (abs(num0) < 1e100 * abs(det) and abs(num1) < 1e100 * abs(det)):
        return np.inf, np.full_like(theta, np.nan), np.full_like(theta, np.nan), np.nan, np.nan
    w0, w1 = num0 / det, num1 / det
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


SCALAR_UP_TO = 16  # beams: below this the descent's inner loop is faster in plain floats


def _reduced_gap_scalar(p: ModelParams, H: float, X: float, theta, as_lists: bool = False):
    """:func:`_reduced_gap` in plain Python floats: for a few beams numpy's per-call cost is
    most of the time, and the descent calls this hundreds of times per release. ``theta``
    a list or an array; ``as_lists``: the gradient and strains as lists too."""
    th = theta if isinstance(theta, list) else theta.tolist()
    cs = [math.cos(t) for t in th]
    sn = [math.sin(t) for t in th]
    g00 = sum(c * c for c in cs)
    g01 = sum(c * s for c, s in zip(cs, sn, strict=True))
    g11 = sum(s * s for s in sn)
    det = g00 * g11 - g01 * g01
    if not abs(det) > 1e-12 * (g00 * g11 + 1e-300):
        return None
    a0 = p.a0
    c0, c1 = H / a0 - sum(cs), X / a0 - sum(sn)
    num0, num1 = g11 * c0 - g01 * c1, g00 * c1 - g01 * c0
    if not (abs(num0) < 1e100 * abs(det) and abs(num1) < 1e100 * abs(det)):
        nan = [math.nan] * len(th) if as_lists else np.full(len(th), np.nan)
        return np.inf, nan, nan, np.nan, np.nan
    w0, w1 = num0 / det, num1 / det
    kb, kc, tc, ka2 = p.kb, p.kc, p.theta_c, p.k * a0 * a0
    bend = contact = 0.0
    grad, e = [], []
    for t, c, s in zip(th, cs, sn, strict=True):
        over = abs(t) - tc
        d1 = 0.0
        if over > 0.0:
            contact += over * over
            d1 = 2.0 * over if t > 0 else -2.0 * over
        bend += t * t
        s2, c2 = 2.0 * s * c, c * c - s * s
        grad.append(
            2.0 * kb * t
            + kc * d1
            + ka2 * (w0 * s - w1 * c)
            - 0.5 * ka2 * (-s2 * w0 * w0 + 2.0 * c2 * w0 * w1 + s2 * w1 * w1)
        )
        e.append(w0 * c + w1 * s)
    E = kb * bend + kc * contact + 0.5 * ka2 * (c0 * w0 + c1 * w1)
    if not as_lists:
        grad, e = np.array(grad), np.array(e)
    return E, grad, e, -p.k * a0 * w0, p.k * a0 * w1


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
    if ld.hold_height and ld.hold_travel and len(theta) <= SCALAR_UP_TO:
        out = _reduced_gap_scalar(p, float(ld.height[0]), float(ld.travel[0]), theta)
        if out is not None:
            return out if want_grad else (out[0], None, *out[2:])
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
    elif G[0, 0] > 1e-100 * len(theta):
        w = cv / G[0, 0]
    else:  # every beam horizontal: the height cannot be held by stretching them
        nan = np.full_like(theta, np.nan)
        return np.inf, nan, nan, np.nan, np.nan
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
