"""One entry point for every method: ``solve(params, loading, method=..., start=...)``.

Methods (the algorithm is a value, so benchmarks swap it without touching the physics):

- ``chain`` (default): the exact chain method. From a given start, Newton on the KKT system;
  without one, every single-beam branch combination is a seed and the lowest stable
  equilibrium wins (:func:`metagen.model.chain.global_minimum`). Never stays on a saddle:
  a start that is (or becomes) unstable is released by descent along its unstable mode.
- ``newton``: Newton on the KKT system with the analytic Hessian, from the start given (or
  the straight state): fast and exact, but it converges to the stationary point nearest its
  start, stable or not, and says so (``min_eig``).
- ``lbfgs``: scipy's L-BFGS-B on the tilts with the strains and constraints eliminated
  exactly and the analytic gradient (held gaps only).
- ``nelder-mead``: scipy's Nelder-Mead on the same eliminated energy, as the paper used
  (Mathematica, 15 digits), with tight tolerances (held gaps only).
"""

from __future__ import annotations

import numpy as np

from .chain import global_minimum
from .equilibrium import (
    MARGINAL,
    Loading,
    State,
    _kkt,
    energy,
    lengths,
    newton,
    reduced_energy,
    reduced_min_eig,
)

METHODS = ("chain", "newton", "lbfgs", "nelder-mead")


def _scipy_one(p, ld1: Loading, theta0, method: str):
    from scipy.optimize import minimize

    if method == "lbfgs":
        res = minimize(
            lambda t: reduced_energy(p, ld1, t)[:2],
            theta0,
            jac=True,
            method="L-BFGS-B",
            options={"ftol": 1e-16, "gtol": 1e-13, "maxiter": 5000, "maxcor": 30},
        )
    else:
        scale = max(1e-3, float(np.abs(theta0).max()))
        simplex = np.vstack([theta0, theta0 + 0.05 * scale * np.eye(len(theta0))])
        res = minimize(
            lambda t: reduced_energy(p, ld1, t, want_grad=False)[0],
            theta0,
            method="Nelder-Mead",
            options={
                "xatol": 1e-8,  # tilts to 1e-8 rad; finer is below what f resolves
                "fatol": 1e-17,  # J: a few ulps of the column's energy
                "maxiter": 20000,
                "maxfev": 20000,
                "initial_simplex": simplex,
                "adaptive": True,
            },
        )
    E, g, e, P, S = reduced_energy(p, ld1, res.x)
    return res.x, e, P, S, bool(res.success), int(res.nfev)


def _scipy(p, ld: Loading, theta0, method: str) -> State:
    if not ld.hold_height:  # the eliminated energy needs the height held
        raise ValueError(f"{method} supports held gaps (fixed gap, torsion-free) only")
    B, l = np.shape(theta0)
    th, ee, PP, SS, ok = (
        np.zeros((B, l)),
        np.zeros((B, l)),
        np.zeros(B),
        np.zeros(B),
        np.zeros(B, bool),
    )
    for i in range(B):
        ld1 = Loading(ld.height[i : i + 1], ld.travel[i : i + 1], ld.hold_height, ld.hold_travel)
        th[i], ee[i], PP[i], SS[i], ok[i], _ = _scipy_one(
            p, ld1, np.asarray(theta0[i], float), method
        )
    R = _kkt(p, ld, th, ee, PP, SS)[0]
    res = np.linalg.norm(R, axis=1)
    eig = reduced_min_eig(p, ld, th, ee, PP, SS)
    # success means the optimiser stopped by its own test; report the KKT residual honestly
    ref = p.k * p.a0**2
    return State(
        th, ee, PP, SS, energy(p, th, ee), res, ok & (res < 1e-6 * ref), eig, 0, MARGINAL * ref
    )


def solve(
    p, loading: Loading, *, method: str = "chain", start: State | None = None, delta_guess=None
) -> State:
    """Equilibria of a batch of problems.

    ``start``: the previous state of a path (continuation); None asks for the global minimum
    (chain) or starts from the straight state (the others).
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    B, l = loading.size, p.l
    if delta_guess is None:
        delta_guess = (
            np.clip(1.0 - loading.height / p.h0, 0.0, 0.9) if loading.hold_height else np.zeros(B)
        )
    if method == "chain":
        if start is None:
            st = global_minimum(p, loading, delta_guess)
            bad = ~st.stable
            return _release(p, loading, st, st, np.flatnonzero(bad)) if bad.any() else st
        return continue_from(p, loading, start)[0]
    if start is None:
        d = np.asarray(delta_guess, float)
        theta0 = np.zeros((B, l))
        e0 = np.repeat(-d[:, None], l, axis=1)
        P0 = p.k * p.a0 * d
        start = State(
            theta0, e0, P0, np.zeros(B), np.zeros(B), np.zeros(B), np.ones(B, bool), np.zeros(B)
        )
    if method == "newton":
        return newton(p, loading, start.theta, start.e, start.P, start.S)
    return _scipy(p, loading, start.theta, method)


def continue_from(p, loading: Loading, start: State):
    """One continuation step of the chain method: Newton from ``start``; where that lands on
    an unstable state (or fails) the path has lost its branch and snaps, released by descent.
    Returns the new state and a mask of the problems that snapped."""
    st = newton(p, loading, start.theta, start.e, start.P, start.S)
    snapped = ~st.stable
    if snapped.any():
        st = _release(p, loading, st, start, np.flatnonzero(snapped))
    return st, snapped


def _release(p, ld: Loading, st: State, start: State, idx) -> State:
    """Snap: where continuation lands on an unstable state (or fails), descend from it along
    each way of its most unstable tilt mode and keep the lower stable minimum."""
    out = {
        k: getattr(st, k).copy()
        for k in ("theta", "e", "P", "S", "energy", "residual", "converged", "min_eig")
    }
    for i in idx:
        ld1 = Loading(ld.height[i : i + 1], ld.travel[i : i + 1], ld.hold_height, ld.hold_travel)
        base = st.theta[i] if st.converged[i] else start.theta[i]
        best = None
        if ld.hold_height and ld.hold_travel:
            kicks = list(_kicks(p, ld1, base, st, i))
            # the unstable mode first, the side it falls to first (third order decides at a
            # symmetric saddle); then each beam
            mode = sorted(kicks[:2], key=lambda t: reduced_energy(p, ld1, t, want_grad=False)[0])
            for group in (mode[:1], mode[1:], kicks[2:]):
                for trial in group:
                    cand = _descend(p, ld1, trial)
                    if cand.stable[0] and (best is None or cand.energy[0] < best.energy[0]):
                        best = cand
                if best is not None:
                    break
        if best is None:  # nothing stable nearby (or a loaded height): the global minimum
            H, _ = lengths(p, start.theta[i : i + 1], start.e[i : i + 1])
            best = global_minimum(p, ld1, np.clip(1.0 - H / p.h0, 0.0, 0.9))
        for k in out:
            out[k][i] = getattr(best, k)[0]
    return State(**out, iterations=st.iterations, eig_floor=st.eig_floor)


def _kicks(p, ld1, base, st, i):
    """Starting points beside an unstable state: along its most unstable tilt mode, both ways,
    and, where that mode is unknown, each single beam flipped toward the other branch."""
    l = len(base)
    dirs = list(np.eye(l))
    if st.converged[i]:
        _, Jm, gH, gX = _kkt(
            p, ld1, st.theta[i : i + 1], st.e[i : i + 1], st.P[i : i + 1], st.S[i : i + 1]
        )
        Hl = Jm[0, : 2 * l, : 2 * l]
        A = np.vstack([g[0] for g, h in ((gH, ld1.hold_height), (gX, ld1.hold_travel)) if h])
        _, _, vt = np.linalg.svd(A)
        Z = vt[A.shape[0] :]
        w, v = np.linalg.eigh(Z @ Hl @ Z.T)
        mode = (Z.T @ v[:, 0])[:l]
        if np.linalg.norm(mode) > 0:
            dirs = [mode / np.linalg.norm(mode)] + dirs
    for d in dirs:
        for sgn in (1.0, -1.0):
            yield base + sgn * 0.02 * d


def _descend(p, ld1: Loading, theta0) -> State:
    """Energy descent at the held gap (BFGS on the eliminated energy), polished by Newton."""
    x = _bfgs(
        lambda t: reduced_energy(p, ld1, t)[:2],
        np.asarray(theta0, float),
        gtol=1e-9 * p.k * p.a0**2,
    )  # Newton's basin; Newton makes it exact
    _, _, e, P, S = reduced_energy(p, ld1, x)
    return newton(p, ld1, x[None], e[None], np.atleast_1d(P), np.atleast_1d(S))


def _bfgs(fg, x, gtol: float = 1e-13, max_iter: int = 400):
    """A small dense BFGS with Armijo backtracking: for the few tilts of one column it is
    an order of magnitude cheaper than a general optimiser's call overhead, and it only has
    to bring the state into Newton's basin (Newton then makes it exact)."""
    f, g = fg(x)
    if not (np.isfinite(f) and np.isfinite(g).all()):
        return x
    H = np.eye(len(x)) * (0.02 / max(1e-12, np.abs(g).max()))
    for _ in range(max_iter):
        if np.abs(g).max() < gtol:
            break
        d = -H @ g
        if d @ g >= 0:  # not a descent direction: restart from steepest descent
            H = np.eye(len(x)) * (0.02 / max(1e-12, np.abs(g).max()))
            d = -H @ g
        t, xn, fn, gn = 1.0, x, np.inf, g
        for _ in range(40):
            xn = x + t * d
            fn, gn = fg(xn)
            if fn <= f + 1e-4 * t * (g @ d):
                break
            t *= 0.5
        if not (np.isfinite(fn) and fn <= f):  # no descent found: stop where it was
            break
        sv, yv = xn - x, gn - g
        sy = sv @ yv
        if sy > 1e-300:
            rho = 1.0 / sy
            I = np.eye(len(x))
            H = (I - rho * np.outer(sv, yv)) @ H @ (I - rho * np.outer(yv, sv)) + rho * np.outer(
                sv, sv
            )
        stalled = f - fn <= 1e-15 * abs(f)  # no relative progress left: Newton's turn
        x, f, g = xn, fn, gn
        if stalled:
            break
    return x
