"""The paper's rheometer experiments, run on the model (numpy; scipy only on snaps).

Conventions: delta is the compression strain (h0 - h) / h0; the torsion is phi = (h0 / R) gamma
with gamma the column's shear (the top's travel over h0); F = n P is the axial force, positive
in compression; F_n = F(phi) - F(0) at a fixed gap, positive when torsion pushes the plates
apart; F_s = n S the shear force at the mean radius. Moduli as the paper defines them:
F_n = G_n J (phi / h)^2 and F_s = G_s J phi / (R h), h = h0 (1 - delta).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .budget import out_of_time
from .chain import delta_b, uniform_state
from .equilibrium import _kkt_system, lengths, newton
from .params import ModelParams
from .solve import continue_from, solve
from .state import Loading, State

PHI_FIT_MAX = 0.2  # rad: the paper fits below this torsion
LOAD_RTOL = 1e-8  # fixed load: relative force error at which the gap counts as found


@dataclass(frozen=True)
class Path:
    """A batch of problems followed through K loading steps: arrays (K, B, ...)."""

    theta: np.ndarray
    F: np.ndarray  # N, axial, compression positive
    Fs: np.ndarray  # N, shear at the mean radius
    strain: np.ndarray  # 1 - H / h0 (for loaded heights this moves)
    converged: np.ndarray
    residual: np.ndarray
    stable: np.ndarray
    snapped: np.ndarray  # where the continued state lost stability and jumped branch
    flipped: np.ndarray  # where a beam's tilt changed sign (smoothly or by a snap)

    @property
    def all_converged(self) -> bool:
        return bool(self.converged.all())

    @property
    def jump(self) -> np.ndarray:
        """(K, B): the largest change of any tilt over each step (rad). A loss of stability
        with a jump no larger than the steps around it is a bifurcation the path crosses
        continuously; a snap proper jumps by far more."""
        d = np.abs(np.diff(self.theta, axis=0)).max(axis=2)
        return np.concatenate([np.zeros((1, d.shape[1])), d])

    def largest_snap(self) -> float:
        """The largest tilt jump at a step where the path lost stability (0 if none)."""
        return float(self.jump[self.snapped].max()) if self.snapped.any() else 0.0


def follow(
    p: ModelParams, loadings: list[Loading], start: State, method: str = "chain", progress=None
) -> Path:
    """Continuation: each step starts from the previous equilibrium.

    ``snapped`` marks the steps where the continued state lost stability and jumped to
    another branch (chain only; the other methods never release, and say so through
    ``stable``); ``flipped`` those where a beam's tilt changed sign, which under a held gap
    can also happen smoothly, one beam passing through the vertical.
    """
    rows = []
    st = start
    none = np.zeros(start.theta.shape[0], bool)
    for k, ld in enumerate(loadings):
        snap = none
        if not k:
            new = st
        elif method == "chain":
            new, snap = continue_from(p, ld, st)
        else:
            new = solve(p, ld, method=method, start=st)
        flip = np.abs(np.sign(np.round(new.theta, 6)) - np.sign(np.round(st.theta, 6))).sum(1) > 0
        H, _ = lengths(p, new.theta, new.e)
        rows.append((new, snap, 1.0 - H / p.h0, flip if k else none))
        st = new
        if progress is not None:
            progress(k + 1, len(loadings))
    stack = lambda f: np.stack([f(r) for r in rows])  # noqa: E731
    return Path(
        theta=stack(lambda r: r[0].theta),
        F=stack(lambda r: p.n * r[0].P),
        Fs=stack(lambda r: p.n * r[0].S),
        strain=stack(lambda r: r[2]),
        converged=stack(lambda r: r[0].converged),
        residual=stack(lambda r: r[0].residual),
        stable=stack(lambda r: r[0].stable),
        snapped=stack(lambda r: r[1]),
        flipped=stack(lambda r: r[3]),
    )


# ------------------------------------------------------------------------ compression
@dataclass(frozen=True)
class Compression:
    delta: np.ndarray
    F: np.ndarray
    sigma_over_Y: np.ndarray
    gamma: np.ndarray
    phi: np.ndarray
    theta: np.ndarray
    converged: np.ndarray
    residual: np.ndarray
    boundary: str


def compression(p: ModelParams, deltas, *, clamped: bool, method: str = "chain") -> Compression:
    """Torsion-free (top free to turn, S = 0) or clamped (gamma = 0) compression: the
    quasi-static global minimum at each compression."""
    d = np.asarray(deltas, dtype=float)
    ld = Loading.gap(p, d, 0.0) if clamped else Loading.torsion_free(p, d)
    if not clamped and method == "chain" and len(d):
        st = _torsion_free_minimum(p, ld, d)
    else:
        st = solve(p, ld, method=method, delta_guess=d)
    return _compression_of(p, d, st, clamped)


def _torsion_free_minimum(p: ModelParams, ld: Loading, d) -> State:
    """The torsion-free global minimum in closed form: with the top free to turn every sign
    pattern of the uniform buckled branch has the same energy, and the chain method keeps
    the first, all beams tilted one way (the twist). The closed form is checked by one Newton
    pass (it converges at once) and its stability; where either fails, the full search."""
    theta, e, P = uniform_state(p, d, np.ones((len(d), p.l)))
    st = newton(p, ld, theta, e, P, np.zeros(len(d)))
    bad = np.flatnonzero(~st.stable)
    if len(bad):
        sub = Loading(ld.height[bad], ld.travel[bad], ld.hold_height, ld.hold_travel)
        st = _merge(st, solve(p, sub, delta_guess=d[bad]), bad)
    return st


def _compression_of(p: ModelParams, d, st: State, clamped: bool) -> Compression:
    _, X = lengths(p, st.theta, st.e)
    gamma = X / p.h0
    F = p.n * st.P
    return Compression(
        d,
        F,
        F / p.area / p.youngs,
        gamma,
        p.h0 / p.mean_radius * gamma,
        st.theta,
        st.converged,
        st.residual,
        "clamped" if clamped else "torsion-free",
    )


def twist_fit(p: ModelParams, comp: Compression, delta_c: float) -> float:
    """Least-squares A in |phi| = A sqrt(delta - delta_b) over the buckling regime."""
    db = delta_b(p)
    sel = (comp.delta > db) & (comp.delta < delta_c)
    x = np.sqrt(comp.delta[sel] - db)
    y = np.abs(comp.phi[sel])
    return float((x * y).sum() / (x * x).sum()) if sel.any() else math.nan


# ----------------------------------------------------------------------- fixed gap
@dataclass(frozen=True)
class Torsion:
    delta: np.ndarray  # (B,)
    phi: np.ndarray  # (K,)
    path: Path
    G_n_over_Y: np.ndarray  # (B,) least-squares fits through the origin over phi
    G_s_over_Y: np.ndarray


def phi_grid(phi_max: float = PHI_FIT_MAX, steps: int = 21) -> np.ndarray:
    return np.linspace(0.0, phi_max, steps)


def fit_moduli(p: ModelParams, deltas, phi, F_n, F_s):
    """G_n / Y and G_s / Y from fits through the origin, F_n = c phi^2 and F_s = c phi."""
    h = p.h0 * (1.0 - np.asarray(deltas, float))
    w2, w1 = phi**2, phi
    c_n = (F_n * w2[:, None]).sum(0) / (w2**2).sum()
    c_s = (F_s * w1[:, None]).sum(0) / (w1**2).sum()
    G_n = c_n * h**2 / p.J
    G_s = c_s * p.mean_radius * h / p.J
    return G_n / p.youngs, G_s / p.youngs


def fixed_gap_torsion(
    p: ModelParams, deltas, phi=None, *, method: str = "chain", progress=None, start=None
) -> Torsion:
    """The paper's protocol: clamp at the pre-compression (the global minimum with gamma = 0),
    then follow phi from 0 by continuation at the fixed gap; fit the moduli over phi.

    ``start``: the clamped states at ``deltas`` where the caller has solved them already.
    """
    d = np.asarray(deltas, dtype=float)
    phi = phi_grid() if phi is None else np.asarray(phi, float)
    gammas = phi * p.mean_radius / p.h0
    if start is None:
        start = solve(p, Loading.gap(p, d, 0.0), method="chain", delta_guess=d)
    loads = [Loading.gap(p, d, g) for g in gammas]
    path = follow(p, loads, start, method=method, progress=progress)
    F_n = path.F - path.F[0]
    gn, gs = fit_moduli(p, d, phi, F_n, path.Fs)
    return Torsion(d, phi, path, gn, gs)


def exact_limits(p: ModelParams, deltas) -> tuple[np.ndarray, np.ndarray]:
    """phi -> 0 limits of G_n / Y and G_s / Y before buckling (closed forms; NaN after).

    Straight beams under P0 = k a0 delta, sheared by a small tilt th = X / (l a0 (1 - delta)):
    dS/dX = (2 kb - k a0^2 delta (1 - delta)) / (l a0^2 (1 - delta)^2), and the second-order
    change of P at the fixed gap, P2 = th^2 (2 kb / (a0 (1 - delta)) - k a0 / 2).
    """
    d = np.asarray(deltas, dtype=float)
    k, kb, a0, l, R = p.k, p.kb, p.a0, p.l, p.mean_radius
    h = p.h0 * (1.0 - d)
    dSdX = (2 * kb - k * a0**2 * d * (1 - d)) / (l * a0**2 * (1 - d) ** 2)
    G_s = p.n * R**2 * h * dSdX / p.J
    G_n = p.n * R**2 * (2 * kb / (a0 * (1 - d)) - k * a0 / 2) / p.J
    pre = d < delta_b(p)
    return np.where(pre, G_n / p.youngs, np.nan), np.where(pre, G_s / p.youngs, np.nan)


# ----------------------------------------------------------------------- fixed load
def _merge(full: State, part: State, idx) -> State:
    """``full`` with the problems ``idx`` replaced by ``part``'s."""
    fields = ("theta", "e", "P", "S", "energy", "residual", "converged", "min_eig")
    out = {f: getattr(full, f).copy() for f in fields}
    for f in fields:
        out[f][idx] = getattr(part, f)
    return State(**out, iterations=part.iterations, eig_floor=part.eig_floor)


def _at_held_load(p: ModelParams, F0, gamma: float, st: State) -> tuple[State, np.ndarray]:
    """The fixed-load state at shear ``gamma`` by Newton with the force itself held (the
    fixed-gap equations with P given and the height unknown), continued from ``st``: one
    batched solve where the secant on the gap needs several. Accepted (``ok``) where it is the
    root the secant would find: the fixed-gap continuation from ``st`` to its gap lands on it,
    stable; elsewhere (the force has no root on that branch) the caller uses the secant."""
    ld = Loading.fixed_load(p, F0 / p.n, gamma)
    cand = newton(p, ld, st.theta, st.e, st.P, st.S)
    H, _ = lengths(p, cand.theta, cand.e)
    ok = cand.converged & np.isfinite(H) & (H > 0.1 * p.h0) & (H <= p.h0)
    gap_ld = Loading(np.where(ok, H, p.h0), ld.travel, True, True)
    gap = newton(p, gap_ld, st.theta, st.e, st.P, st.S)
    with np.errstate(invalid="ignore"):
        same = np.abs(gap.theta - cand.theta).max(axis=1) <= 1e-7 * (
            1.0 + np.abs(cand.theta).max(axis=1)
        )
    return gap, ok & gap.stable & same


def _clamped_slope(p: ModelParams, st: State, d) -> np.ndarray:
    """dF/d delta of the clamped (fixed-gap) states ``st`` at compressions ``d``: exact, from
    the KKT system's sensitivity to the held height (J dz = k a0 e_H dH0, dH0 = -h0 ddelta)."""
    ld = Loading.gap(p, d, 0.0)
    with np.errstate(all="ignore"):
        R, system = _kkt_system(p, ld, st.theta, st.e, st.P, st.S)
        rhs = np.zeros_like(R)
        rhs[:, 2 * p.l] = p.k * p.a0
        dz = system.solve(rhs)
    return -p.n * p.h0 * dz[:, 2 * p.l]


def fixed_load_torsion(p: ModelParams, forces, phi=None, *, progress=None) -> dict:
    """Clamped under a fixed axial force F (N), then torsion at that force: the axial strain
    delta + delta_n and F_s against phi (Fig. 3a, b), and the moduli.

    The gap follows the load: at each phi the compression is what gives the axial force F
    again, on the fixed-gap equilibrium continued from the previous one, so the path is the
    fixed-gap one with the plates free to move apart. Newton with the force held finds it
    at once where the path is smooth; where the force has no root nearby (under load the gap
    jumps: a snap), secant and bisection on the gap locate the jump.
    """
    F0 = np.asarray(forces, dtype=float)
    phi = phi_grid() if phi is None else np.asarray(phi, float)
    gammas = phi * p.mean_radius / p.h0
    # the clamped curve only seeds the search (the states themselves are solved exactly)
    grid = np.linspace(0.0, 0.35, 141)
    comp = compression(p, grid, clamped=True)
    mono = np.maximum.accumulate(comp.F)
    d = np.interp(F0, mono, grid)  # about the clamped compression at this force
    st = solve(p, Loading.gap(p, d, 0.0), method="chain", delta_guess=d)
    B = len(F0)
    strain, Fs, resid = (np.zeros((len(phi), B)) for _ in range(3))
    conv, jumps = np.zeros((len(phi), B), bool), np.zeros((len(phi), B), bool)
    slope0 = np.gradient(mono, grid)
    for k, g in enumerate(gammas):
        st_k, ok = _at_held_load(p, F0, g, st)
        d = np.where(ok, 1.0 - lengths(p, st_k.theta, st_k.e)[0] / p.h0, d)
        act = np.flatnonzero(~ok)
        if len(act):  # the rest start from where they were, as the secant does
            st_k = _merge(st_k, st.take(act), act)
        lo, hi = np.full(B, np.nan), np.full(B, np.nan)  # brackets: F(lo) < F0 < F(hi)
        d_prev, F_prev = d.copy(), np.full(B, np.nan)
        located = np.zeros(B, bool)
        for _ in range(60 if len(act) else 0):  # only the loads not yet matched, again
            if out_of_time():
                break
            sub = solve(p, Loading.gap(p, d[act], g), start=st.take(act))
            st_k = _merge(st_k, sub, act)
            err = p.n * st_k.P - F0
            ok = ok | (np.abs(err) <= LOAD_RTOL * np.maximum(np.abs(F0), 1e-3))
            lo = np.where(err < 0, np.fmax(lo, d), lo)
            hi = np.where(err > 0, np.fmin(hi, d), hi)
            with np.errstate(divide="ignore", invalid="ignore"):
                slope = (err - F_prev) / (d - d_prev)
            slope = np.where(np.isnan(F_prev), np.interp(d, grid, slope0), slope)
            slope = np.where(np.isfinite(slope) & (slope > 1e-3), slope, 1e-3)
            step = np.clip(d - err / slope, 0.0, 0.9)
            # a secant step that leaves the bracket (a jump of the force) bisects instead
            both = np.isfinite(lo) & np.isfinite(hi)
            out = both & ((step <= lo) | (step >= hi))
            step = np.where(out, 0.5 * (lo + hi), step)
            located = both & (hi - lo < 1e-9)  # a jump located to 1e-9 in strain
            done = ok | located
            if done.all():
                break
            act = np.flatnonzero(~done)
            d_prev[act], F_prev[act] = d[act], err[act]
            d[act] = step[act]
        st = st_k
        strain[k], Fs[k] = d, p.n * st.S
        # neither matched nor a located jump: the search was cut short (the time budget)
        conv[k], resid[k] = st.stable & (ok | located), st.residual
        jumps[k] = ~ok  # the force has no root here: under load the gap jumps (a snap)
        if progress is not None:
            progress(k + 1, len(phi))
        if k == 0:
            st0 = st
    d0 = strain[0]
    dn = strain - d0
    # the paper rescales the quadratic coefficient of the strain by J / (A_s Y_eff h^2), with
    # A_s Y_eff = dF / d delta at the operating point (the clamped state at phi = 0)
    stiff = _clamped_slope(p, st0, d0)
    c = -(dn * phi[:, None] ** 2).sum(0) / (phi**4).sum()
    h = p.h0 * (1.0 - d0)
    G_n = c * stiff * h**2 / p.J / p.youngs
    c_s = (Fs * phi[:, None]).sum(0) / (phi**2).sum()
    G_s = c_s * p.mean_radius * h / p.J / p.youngs
    return {
        "force": F0,
        "delta": d0,
        "phi": phi,
        "strain": strain,
        "Fs": Fs,
        "converged": conv.all(0),
        "residual": resid.max(0),
        "jumps": jumps.sum(0),
        "G_n_over_Y": G_n,
        "G_s_over_Y": G_s,
    }


# ------------------------------------------------------------------ large torsion cycle
def cycle_phi(phi_max: float, steps: int) -> np.ndarray:
    """0 -> +phi_max -> -phi_max -> 0, ``steps`` per quarter."""
    q = np.linspace(0.0, phi_max, steps + 1)
    return np.concatenate([q, q[::-1][1:], -q[1:], -q[::-1][1:]])


def _path_derivative(y, phi):
    """dy/dphi along a path in phi: central differences, except at the cycle's reversals
    (where the neighbours on both sides have the same phi, so a central difference divides by
    zero) and the ends, which take the one-sided difference from the step before."""
    d = np.empty_like(y)
    d[1:-1] = (y[2:] - y[:-2]) / np.where(phi[2:] != phi[:-2], phi[2:] - phi[:-2], np.nan)
    d[0] = (y[1] - y[0]) / (phi[1] - phi[0])
    d[-1] = (y[-1] - y[-2]) / (phi[-1] - phi[-2])
    turn = 1 + np.flatnonzero(phi[2:] == phi[:-2])
    d[turn] = (y[turn] - y[turn - 1]) / (phi[turn] - phi[turn - 1])
    return d


def large_torsion(
    p: ModelParams, delta: float = 0.13, phi_max: float = 3.0, steps: int = 150, progress=None
) -> dict:
    """Fixed-gap torsion over a full +- cycle at one pre-compression, by continuation (snaps
    released by descent); G_n = (h^2 / 2J) d^2 F_n / d phi^2, G_s = (R h / J) dF_s / d phi."""
    phi = cycle_phi(phi_max, steps)
    gammas = phi * p.mean_radius / p.h0
    d = np.array([delta])
    start = solve(p, Loading.gap(p, d, 0.0), method="chain", delta_guess=d)
    path = follow(p, [Loading.gap(p, d, g) for g in gammas], start, progress=progress)
    F = path.F[:, 0]
    Fs = path.Fs[:, 0]
    h = p.h0 * (1.0 - delta)
    dF = _path_derivative(F, phi)
    G_n = h**2 / (2 * p.J) * _path_derivative(dF, phi) / p.youngs
    G_s = p.mean_radius * h / p.J * _path_derivative(Fs, phi) / p.youngs
    return {
        "delta": delta,
        "phi": phi,
        "F": F,
        "F_n": F - F[0],
        "Fs": Fs,
        "G_n_over_Y": G_n,
        "G_s_over_Y": G_s,
        "snapped": path.snapped[:, 0],
        "flipped": path.flipped[:, 0],
        "jump": path.jump[:, 0],
        "path": path,
    }
