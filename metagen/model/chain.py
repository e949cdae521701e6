"""The chain method: closed forms from the single-beam branches, and exact global minima.

With only the two sums constrained every beam carries the same end force (P, S), so each
beam's tilt is a stationary point of one single-beam potential. Without shear (S = 0) the
buckled branch is explicit in the tilt th: the tilt equation
2 kb th + kc phi'(th) = a0 (1 + e) P sin th with e = -P cos th / (k a0) is a quadratic in P,

    (cos th / k) P^2 - a0 P + Q(th) = 0,   Q = (2 kb th + kc phi'(th)) / sin th,

whose smaller root continues the straight branch, and delta = 1 - (1 + e) cos th. Every
uniform-magnitude state (torsion-free compression; clamped compression for even l, half the
beams each way) is exact in closed form, which gives delta_b, delta_c and the twist law.

For any held (delta, gamma) the column's equilibria are combinations of the single-beam
branches: :func:`global_minimum` seeds Newton's method with every combination (m beams on the
positive branch, l - m on the negative one, and the straight state), so it cannot be trapped
on the symmetric saddle, and keeps the lowest-energy stable result.
"""

from __future__ import annotations

import math

import numpy as np

from .equilibrium import contact, newton
from .params import ModelParams
from .state import Loading, State

ONSET_LIMIT = 0.5
"""The largest compression at which the model places an onset. The buckling equation
delta (1 - delta) = 2 k_b/(k a0^2) has its two roots either side of 1/2, and only the
smaller one is an onset; above half compression the chain's beams lie past 60 degrees, far
outside the moderate rotations the paper's model stands for (its experiments and sweeps end
below 0.3). A contact the buckled branch reaches only beyond this, such as a round pore's
(alpha ~ 0, so theta_c ~ 90 degrees and the branch at ~0.999, full compression), is "no
self-contact", not an onset."""


def delta_b(p: ModelParams) -> float:
    """Exact onset of buckling: delta_b (1 - delta_b) = 2 kb / (k a0^2)."""
    q = p.bending_ratio
    if q >= 0.25:
        return math.nan  # the beams never buckle before delta = 1/2: no onset
    return 0.5 * (1.0 - math.sqrt(1.0 - 4.0 * q))


def delta_b_formula(p: ModelParams) -> float:
    """The paper's small-tilt approximation 2 kb / (k a0^2); NaN where the exact equation
    has no root (2 kb / (k a0^2) >= 1/4: no buckling, so nothing to approximate)."""
    q = p.bending_ratio
    return q if q < 0.25 else math.nan


def branch(p: ModelParams, theta):
    """Uniform-magnitude buckled branch without shear, exact: (delta, P, e) at tilt |theta|.

    NaN where the branch does not exist (the quadratic has no real root).
    """
    th = np.abs(np.asarray(theta, dtype=float))
    _, d1, _ = contact(th, p.theta_c)
    with np.errstate(divide="ignore", invalid="ignore"):
        Q = np.where(th > 0, (2.0 * p.kb * th + p.kc * d1) / np.sin(th), 2.0 * p.kb)
        c = np.cos(th)
        disc = p.a0**2 - 4.0 * c * Q / p.k
        P = np.where(disc >= 0, (p.a0 - np.sqrt(np.maximum(disc, 0.0))) * p.k / (2.0 * c), np.nan)
    e = -P * c / (p.k * p.a0)
    delta = 1.0 - (1.0 + e) * c
    return delta, P, e


def tilt_at(p: ModelParams, delta) -> np.ndarray:
    """|theta| of the uniform buckled branch at compression delta (0 before buckling):
    the branch's delta(theta) is increasing, so bisection inverts it exactly."""
    d = np.atleast_1d(np.asarray(delta, dtype=float))
    out = np.zeros_like(d)
    db = delta_b(p)
    if not math.isfinite(db):
        return out
    todo = d > db
    lo = np.zeros(todo.sum())
    hi = np.full(todo.sum(), 0.5 * math.pi - 1e-9)
    target = d[todo]
    for _ in range(56):  # the bracket [0, pi/2] to double precision
        mid = 0.5 * (lo + hi)
        dm = branch(p, mid)[0]
        up = np.isnan(dm) | (dm > target)
        hi = np.where(up, mid, hi)
        lo = np.where(up, lo, mid)
    out[todo] = 0.5 * (lo + hi)
    return out


def contact_compression(p: ModelParams) -> float:
    """The buckled branch's compression at theta = theta_c, wherever it lies (NaN without a
    branch there or without buckling); :func:`delta_c` is this where it is an onset."""
    if not math.isfinite(delta_b(p)):
        return math.nan
    return float(branch(p, p.theta_c)[0])


def delta_c(p: ModelParams) -> float:
    """Exact onset of self-contact: the branch's compression at theta = theta_c; NaN
    without buckling, without a branch at contact, or at or beyond :data:`ONSET_LIMIT`."""
    d = contact_compression(p)
    return d if d < ONSET_LIMIT else math.nan


def delta_c_formula(p: ModelParams) -> float:
    """The paper's approximation (1 - cos theta_c) + delta_b; NaN where it has no meaning
    (no buckling, or a value at or beyond :data:`ONSET_LIMIT`)."""
    d = 1.0 - math.cos(p.theta_c) + delta_b_formula(p)
    return d if d < ONSET_LIMIT else math.nan


def twist_coefficient_formula(p: ModelParams) -> float:
    """The paper's analytic A in phi = A sqrt(delta - delta_b): (h0 / R) sqrt 2."""
    return p.h0 / p.mean_radius * math.sqrt(2.0)


def uniform_state(p: ModelParams, delta, signs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed-form (theta, e, P) with |theta| from the branch and the given signs (B, l)."""
    d = np.atleast_1d(np.asarray(delta, dtype=float))
    th = tilt_at(p, d)
    dd, P, e = branch(p, th)
    straight = th == 0.0
    P = np.where(straight, p.k * p.a0 * d, P)
    e = np.where(straight, -d, e)
    signs = np.asarray(signs, dtype=float)
    theta = th[:, None] * signs
    return theta, np.repeat(e[:, None], p.l, axis=1), P


ALL_PATTERNS_UP_TO = 12  # beyond this many beams, only the counts that can be lowest


def seed_patterns(l: int, m_wanted=()) -> np.ndarray:
    """Sign patterns of the branch combinations: m beams +, l - m beams - (all + first, so
    of mirror-image minima the positive twist is kept). Every m up to 12 beams; beyond, the
    all-one-way ones, the balanced ones (the clamped minimum) and those near ``m_wanted``
    (the counts a held shear asks for), so the seeds stay few however tall the column."""
    if l <= ALL_PATTERNS_UP_TO:
        ms = range(l, -1, -1)
    else:
        want = {l, 0, l // 2, (l + 1) // 2}
        for m in m_wanted:
            want |= {int(np.clip(m + k, 0, l)) for k in (-1, 0, 1)}
        ms = sorted(want, reverse=True)
    return np.array([[1.0] * m + [-1.0] * (l - m) for m in ms])


def _mirror_symmetric(loading: Loading) -> bool:
    """No travel held (other than zero) and no shear force applied: the problem is symmetric
    under reversing every tilt."""
    return not np.any(loading.travel)


def global_minimum(p: ModelParams, loading: Loading, delta_guess, *, tol=1e-13) -> State:
    """Lowest-energy stable equilibrium of each problem, from every branch combination.

    ``delta_guess`` (B,) sets the seeds' tilt magnitude (the held compression, or the
    compression a load is expected to give). The straight state is a seed too, and wins
    where it is stable and lowest.
    """
    B, l = loading.size, p.l
    mag, e, P = uniform_state(p, delta_guess, np.ones((B, l)))
    # a held travel X asks for about m = l (1 + gamma / ((1 + e) sin th)) / 2 beams tilted +
    tilt = np.maximum(np.abs(mag[:, 0]), 1e-6)
    gam = loading.travel / p.h0 if loading.hold_travel else np.zeros(B)
    with np.errstate(all="ignore"):
        m_want = np.round(0.5 * l * (1.0 + gam / ((1.0 + e[:, 0]) * np.sin(tilt))))
    # a set, not np.unique: that would import numpy.ma (20 ms of a fresh process)
    m_want = sorted({int(m) for m in np.clip(m_want[np.isfinite(m_want)], -1, l + 1)})
    pats = seed_patterns(l, m_want)
    if _mirror_symmetric(loading):
        # with no shear held or applied, the mirror image of a state (all tilts reversed,
        # the beams reordered) is an equilibrium of the same energy: m beams + and l - m
        # beams + are the same seed, and ties keep the first, so the second need not run
        pats = pats[pats.sum(axis=1) >= 0]
    theta_list = [mag * pat for pat in pats]
    e_list, P_list = [e] * len(pats), [P] * len(pats)
    d = np.atleast_1d(np.asarray(delta_guess, float))
    theta_list.append(np.zeros((B, l)))
    e_list.append(np.repeat(-d[:, None], l, axis=1))
    P_list.append(p.k * p.a0 * d)
    K = len(theta_list)
    big = Loading(
        np.tile(loading.height, K),
        np.tile(loading.travel, K),
        loading.hold_height,
        loading.hold_travel,
    )
    st = newton(
        p, big, np.concatenate(theta_list), np.concatenate(e_list), np.concatenate(P_list), tol=tol
    )
    potential = st.energy.copy()
    if not loading.hold_height or not loading.hold_travel:  # a load's work counts too
        from .equilibrium import lengths

        H, X = lengths(p, st.theta, st.e)
        if not loading.hold_height:
            potential += st.P * H
        if not loading.hold_travel:
            potential -= st.S * X
    stable = np.where(st.stable, potential, np.inf).reshape(K, B)
    conv = np.where(st.converged, potential, np.inf).reshape(K, B)
    # the lowest stable seed; where none is stable, the lowest converged one (the caller
    # releases it: see metagen.model.solve); mirror-image ties keep the first pattern
    best = np.where(
        np.isfinite(stable.min(axis=0)), np.argmin(stable, axis=0), np.argmin(conv, axis=0)
    )
    idx = best * B + np.arange(B)
    return st.take(idx)
