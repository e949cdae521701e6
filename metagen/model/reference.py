"""A high-precision reference: Newton on the KKT system in mpmath at 30 digits.

The same stationarity equations as :mod:`metagen.model.equilibrium`, written again in
mpmath with its own Jacobian, so a state found in double precision can be verified (or
refined) independently. Slow (milliseconds per iteration): for checking, not for sweeps.
"""

from __future__ import annotations

from .params import ModelParams


def refine(
    p: ModelParams,
    delta: float,
    gamma: float,
    theta,
    e,
    P,
    S,
    *,
    digits: int = 30,
    max_iter: int = 30,
):
    """Refine one fixed-gap equilibrium to ``digits`` digits; returns mpf values
    (theta list, e list, P, S, energy, residual)."""
    import mpmath as mp

    mp.mp.dps = digits
    l = len(theta)
    a0, k, kb, kc, tc = (mp.mpf(repr(float(x))) for x in (p.a0, p.k, p.kb, p.kc, p.theta_c))
    H = mp.mpf(repr(float(p.h0))) * (1 - mp.mpf(repr(float(delta))))
    X = mp.mpf(repr(float(p.h0))) * mp.mpf(repr(float(gamma)))
    z = [mp.mpf(repr(float(t))) for t in theta] + [mp.mpf(repr(float(x))) for x in e]
    z += [mp.mpf(repr(float(P))), mp.mpf(repr(float(S)))]

    def contact(t):
        over = abs(t) - tc
        if over >= 0:
            return over * over, 2 * over * mp.sign(t), mp.mpf(2)
        return mp.mpf(0), mp.mpf(0), mp.mpf(0)

    def residual(z):
        th, ee, Pz, Sz = z[:l], z[l : 2 * l], z[2 * l], z[2 * l + 1]
        r = []
        for t, x in zip(th, ee, strict=True):
            _, d1, _ = contact(t)
            r.append(2 * kb * t + kc * d1 - a0 * (1 + x) * (Pz * mp.sin(t) + Sz * mp.cos(t)))
        for t, x in zip(th, ee, strict=True):
            r.append(k * a0 * a0 * x + a0 * (Pz * mp.cos(t) - Sz * mp.sin(t)))
        r.append(
            k * a0 * (a0 * mp.fsum((1 + x) * mp.cos(t) for t, x in zip(th, ee, strict=True)) - H)
        )
        r.append(
            k * a0 * (a0 * mp.fsum((1 + x) * mp.sin(t) for t, x in zip(th, ee, strict=True)) - X)
        )
        return mp.matrix(r)

    def jacobian(z):
        # central differences at 30 digits are exact to ~15 digits, and Newton converges
        # quadratically to the 30-digit root regardless (the residual is what is checked)
        m = len(z)
        J = mp.matrix(m, m)
        h = mp.mpf(10) ** (-(digits // 2))
        for j in range(m):
            zp, zm = list(z), list(z)
            zp[j] += h
            zm[j] -= h
            col = (residual(zp) - residual(zm)) / (2 * h)
            for i in range(m):
                J[i, j] = col[i]
        return J

    R = residual(z)
    for _ in range(max_iter):
        if mp.norm(R) < mp.mpf(10) ** (-(digits - 4)):
            break
        step = mp.lu_solve(jacobian(z), -R)
        z = [zi + step[i] for i, zi in enumerate(z)]
        R = residual(z)
    th, ee = z[:l], z[l : 2 * l]
    E = (
        kb * mp.fsum(t * t for t in th)
        + k * a0 * a0 / 2 * mp.fsum(x * x for x in ee)
        + kc * mp.fsum(contact(t)[0] for t in th)
    )
    return th, ee, z[2 * l], z[2 * l + 1], E, mp.norm(R)
