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

import math

import numpy as np

from ..errors import ParameterError
from .budget import out_of_time
from .chain import global_minimum
from .equilibrium import (
    DENSE_UP_TO,
    MARGINAL,
    _kkt,
    _kkt_terms,
    energy,
    lengths,
    newton,
    reduced_min_eig,
    residual_scales,
    scaled_residual,
)
from .reduced import SCALAR_UP_TO, _reduced_gap_scalar, reduced_energy
from .state import Loading, State

METHODS = ("chain", "newton", "lbfgs", "nelder-mead")


def check_method(method) -> str:
    """``method`` if it is one of :data:`METHODS`, else ParameterError naming them."""
    if not isinstance(method, str) or method not in METHODS:
        raise ParameterError("method", method, "one of " + ", ".join(METHODS))
    return method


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
        raise ParameterError(
            "method",
            method,
            "chain or newton for a loaded height (lbfgs and nelder-mead eliminate the strains "
            "under a held height: fixed gap and torsion-free only)",
        )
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
        t0 = np.asarray(theta0[i], float)
        if out_of_time():  # the budget is spent: the start, reported unconverged
            _, _, ee[i], PP[i], SS[i] = reduced_energy(p, ld1, t0, want_grad=False)
            th[i] = t0
            continue
        th[i], ee[i], PP[i], SS[i], ok[i], _ = _scipy_one(p, ld1, t0, method)
    R = _kkt(p, ld, th, ee, PP, SS)[0]
    res = np.linalg.norm(R, axis=1)
    eig = reduced_min_eig(p, ld, th, ee, PP, SS)
    # success means the optimiser stopped by its own test; report the KKT residual honestly,
    # relative to its terms as for Newton
    good = scaled_residual(p, R, l, PP, SS) < 1e-6
    ref = p.k * p.a0**2
    return State(th, ee, PP, SS, energy(p, th, ee), res, ok & good, eig, 0, MARGINAL * ref)


def solve(
    p, loading: Loading, *, method: str = "chain", start: State | None = None, delta_guess=None
) -> State:
    """Equilibria of a batch of problems.

    ``start``: the previous state of a path (continuation); None asks for the global minimum
    (chain) or starts from the straight state (the others).
    """
    check_method(method)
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
    each way of its most unstable tilt mode and keep the lower stable minimum. Once the
    :func:`time_budget` is spent the remaining problems keep the state they had (unstable or
    unconverged, and reported so)."""
    out = {
        k: getattr(st, k).copy()
        for k in ("theta", "e", "P", "S", "energy", "residual", "converged", "min_eig")
    }
    for i in idx:
        if out_of_time():
            break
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
                    if out_of_time():
                        break
                    cand = _descend(p, ld1, trial)
                    if cand.stable[0] and (best is None or cand.energy[0] < best.energy[0]):
                        best = cand
                if best is not None:
                    break
        if best is None and not out_of_time():  # nothing stable nearby (or a loaded height)
            H, _ = lengths(p, start.theta[i : i + 1], start.e[i : i + 1])
            best = global_minimum(p, ld1, np.clip(1.0 - H / p.h0, 0.0, 0.9))
        if best is None:
            continue
        for k in out:
            out[k][i] = getattr(best, k)[0]
    return State(**out, iterations=st.iterations, eig_floor=st.eig_floor)


BEAM_KICKS = 16  # beams flipped one at a time after the mode: all of a short column's


def _kicks(p, ld1, base, st, i):
    """Starting points beside an unstable state: along its most unstable tilt mode, both ways,
    then single beams flipped toward the other branch (the first :data:`BEAM_KICKS` of a tall
    column by their share of the mode, or nearest the vertical where the mode is unknown)."""
    l = len(base)
    order = np.argsort(np.abs(base), kind="stable")[:BEAM_KICKS] if l > BEAM_KICKS else range(l)
    mode = None
    held = int(ld1.hold_height) + int(ld1.hold_travel)
    if st.converged[i] and 2 * l > held:  # one beam under a held gap has no free mode
        mode = _lowest_mode(p, ld1, st, i)
    if mode is not None:
        if l > BEAM_KICKS:
            order = np.argsort(-np.abs(mode), kind="stable")[:BEAM_KICKS]
        for sgn in (1.0, -1.0):
            yield base + sgn * 0.02 * mode
    eye = np.eye(l)
    for j in order:
        for sgn in (1.0, -1.0):
            yield base + sgn * 0.02 * eye[j]


def _lowest_mode(p, ld1, st, i):
    """The tilt part (unit norm) of the most unstable mode of state ``i``, or None."""
    l = st.theta.shape[1]
    one = (st.theta[i : i + 1], st.e[i : i + 1], st.P[i : i + 1], st.S[i : i + 1])
    with np.errstate(all="ignore"):
        if l > DENSE_UP_TO:  # the block structure's inverse iteration, O(l)
            _, blocks = _kkt_terms(p, ld1, *one)
            lam = blocks.min_eig()
            if not np.isfinite(lam).all():
                return None
            mode = blocks.lowest_mode(lam)[0, :l]
        else:
            _, Jm, gH, gX = _kkt(p, ld1, *one)
            Hl = Jm[0, : 2 * l, : 2 * l]
            A = np.vstack([g[0] for g, h in ((gH, ld1.hold_height), (gX, ld1.hold_travel)) if h])
            _, _, vt = np.linalg.svd(A)
            Z = vt[A.shape[0] :]
            H = Z @ Hl @ Z.T
            if not np.isfinite(H).all():
                return None
            w, v = np.linalg.eigh(H)
            mode = (Z.T @ v[:, 0])[:l]
    norm = np.linalg.norm(mode)
    return mode / norm if norm > 0 and np.isfinite(norm) else None


def _descend(p, ld1: Loading, theta0) -> State:
    """Energy descent at the held gap (BFGS on the eliminated energy), polished by Newton."""
    tilt, _ = residual_scales(p, 0.0, 0.0)  # the tilt gradient's own scale (N m)
    theta0 = np.asarray(theta0, float)
    if len(theta0) <= SCALAR_UP_TO and ld1.hold_height and ld1.hold_travel:
        x = np.array(_bfgs_small(_gap_energy_lists(p, ld1), theta0.tolist(), gtol=1e-7 * tilt))
    else:
        x = _bfgs(lambda t: reduced_energy(p, ld1, t)[:2], theta0, gtol=1e-7 * tilt)
    # (BFGS only has to reach Newton's basin; Newton makes it exact)
    _, _, e, P, S = reduced_energy(p, ld1, x)
    # from inside its basin Newton converges in a few steps; one that has not after 20 is
    # not in it (a near-neutral plateau, where k_b << k a0^2), and more would not help
    return newton(p, ld1, x[None], e[None], np.atleast_1d(P), np.atleast_1d(S), max_iter=20)


def _gap_energy_lists(p, ld1: Loading):
    """The eliminated energy and its gradient at a held gap, lists in and out (the scalar
    inner loop; numpy where the tilts are parallel)."""
    H, X = float(ld1.height[0]), float(ld1.travel[0])

    def fg(x):
        if not all(math.isfinite(v) for v in x):
            return math.inf, [math.nan] * len(x)
        out = _reduced_gap_scalar(p, H, X, x, as_lists=True)
        if out is None:
            E, g = reduced_energy(p, ld1, np.array(x))[:2]
            return E, g.tolist()
        return out[0], out[1]

    return fg


def _bfgs_small(fg, x: list, gtol: float, max_iter: int = 400) -> list:
    """:func:`_bfgs` in plain floats for the few tilts of a short column (the same steps; for
    n ~ 4 numpy's per-call cost is most of the time)."""
    n = len(x)
    f, g = fg(x)
    if not (math.isfinite(f) and all(math.isfinite(v) for v in g)):
        return x

    def identity_scaled(g):
        s = 0.02 / max(1e-12, max(abs(v) for v in g))
        return [[s if i == j else 0.0 for j in range(n)] for i in range(n)]

    H = identity_scaled(g)
    rn = range(n)
    for _ in range(max_iter):
        if max(abs(v) for v in g) < gtol or out_of_time():
            break
        d = [-sum(Hi[j] * g[j] for j in rn) for Hi in H]
        gd = sum(g[i] * d[i] for i in rn)
        if gd >= 0:  # not a descent direction: restart from steepest descent
            H = identity_scaled(g)
            d = [-H[i][i] * g[i] for i in rn]
            gd = sum(g[i] * d[i] for i in rn)
        t, xn, fn, gn = 1.0, x, math.inf, g
        for _ in range(40):
            xn = [x[i] + t * d[i] for i in rn]
            fn, gn = fg(xn)
            if fn <= f + 1e-4 * t * gd:
                break
            t *= 0.5
        if not (math.isfinite(fn) and fn <= f):  # no descent found: stop where it was
            break
        sv = [xn[i] - x[i] for i in rn]
        yv = [gn[i] - g[i] for i in rn]
        sy = sum(sv[i] * yv[i] for i in rn)
        if sy > 1e-300:
            rho = 1.0 / sy
            Hy = [sum(Hi[j] * yv[j] for j in rn) for Hi in H]
            a = rho * rho * sum(yv[i] * Hy[i] for i in rn) + rho
            H = [
                [H[i][j] + a * sv[i] * sv[j] - rho * (Hy[i] * sv[j] + sv[i] * Hy[j]) for j in rn]
                for i in rn
            ]
        stalled = f - fn <= 1e-15 * abs(f)  # no relative progress left: Newton's turn
        x, f, g = xn, fn, gn
        if stalled:
            break
    return x


def _bfgs(fg, x, gtol: float = 1e-13, max_iter: int = 400):
    """A small dense BFGS with Armijo backtracking: for the few tilts of one column it is
    an order of magnitude cheaper than a general optimiser's call overhead, and it only has
    to bring the state into Newton's basin (Newton then makes it exact). Stops early once
    the :func:`time_budget` is spent."""
    f, g = fg(x)
    if not (np.isfinite(f) and np.isfinite(g).all()):
        return x
    I = np.eye(len(x))
    H = I * (0.02 / max(1e-12, np.abs(g).max()))
    for _ in range(max_iter):
        if np.abs(g).max() < gtol or out_of_time():
            break
        d = -H @ g
        if d @ g >= 0:  # not a descent direction: restart from steepest descent
            H = I * (0.02 / max(1e-12, np.abs(g).max()))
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
            Hy = H @ yv
            # (I - rho s y^T) H (I - rho y s^T) + rho s s^T, expanded (H symmetric)
            H = (
                H
                + (rho * rho * (yv @ Hy) + rho) * np.outer(sv, sv)
                - rho * (np.outer(Hy, sv) + np.outer(sv, Hy))
            )
        stalled = f - fn <= 1e-15 * abs(f)  # no relative progress left: Newton's turn
        x, f, g = xn, fn, gn
        if stalled:
            break
    return x
