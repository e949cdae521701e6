"""The nonlinear static solver: Newton on the stored energy under prescribed plate motions,
with steps that adapt, the tangent's inertia tracked at every factorisation, and a record of
every step (its Newton iterations, residual and stability).

The displacement is u = T q + g(control, theta): q the free unknowns (free dofs and the
masters of any ties between nodes, such as a symmetry's pairing), g the plates' prescribed
rigid motion. With the plates' rotation theta free (a torsion-free test) theta is one more
unknown, found with the rest (the torque vanishes at the solution). The equilibria are the
stationary points of W(u(q)), and a stable one is a minimum: the factor's pivots give the
tangent's inertia (Sylvester's law: PARDISO's count, or SuperLU's factoring symmetrically
without pivoting), so a negative eigenvalue, a lost stability, is reported where it appears,
never stepped over.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import scipy.sparse as sp

from .errors import FESolveError
from .factor import Factor, Patterns, factor
from .hyper import Hyperelastic

MAX_ITER = 14
MODIFIED_RATE = 0.3  # a modified-Newton iteration must cut the residual by this, else refresh
PATIENCE = 3  # fresh tangents in a row without a new smallest residual: hand the step on
ARC_CORRECTION = 0.5  # of the arc step: the most one corrector iteration moves the plates
# an arc corrector whose fresh tangents' steps are cut to CRAWL_STEP or less this many times
# in a row is crawling (1-2 % of the residual an iteration, ten fresh tangents before the
# iteration limit, and every such try of the paper's coarse path failed at that limit): the
# step is handed back to be cut at once
CRAWL, CRAWL_STEP = 3, 1.0 / 16
RTOL = 1e-5  # residual over the largest nodal force (a buckled plateau stalls near 1e-6)
# a tangent factored during the iterations at a residual below this is the converged state's
# (its inertia and the next step's predictor): Newton is then in its quadratic basin, the
# state one or two corrections away
REUSE_BELOW = 1e-3
# an iterate's tangent tells what a step passed (a bifurcation, a snap) only near an
# equilibrium: where the residual is at least the largest force the part carries, no state is
# near (past the onset a clamped predictor landed at 7.9 of it, its tangent with six negative
# eigenvalues on a stable path; the iterates at the onset that saw its one were at 0.01-0.06)
INERTIA_BELOW = 1.0
GROW, CUT = 1.6, 0.5
MIN_STEP_FRACTION = 1e-4  # of the first step: below this a path gives up


@dataclass(frozen=True)
class Plates:
    """Rigid motions of node groups: ``groups`` maps a group's node indices to (dz_sign,
    rot_sign, clamped); the group moves by rot_sign x theta about the axis and dz_sign x dz
    along it. A clamped group gives all three components, else only u_z."""

    nodes: np.ndarray  # reference coordinates (N, 3)
    groups: tuple  # ((indices, dz_sign, rot_sign), ...)
    clamped: bool = True

    def dofs(self) -> np.ndarray:
        comps = [0, 1, 2] if self.clamped else [2]
        return np.unique(np.concatenate([3 * g[0][:, None] + comps for g in self.groups]).ravel())

    def approach(self) -> np.ndarray:
        """d motion / d dz: each group's dz_sign on its nodes' u_z."""
        out = np.zeros(3 * len(self.nodes))
        for idx, sz, _sr in self.groups:
            out[3 * idx + 2] = sz
        return out

    def motion(self, dz: float, theta: float, order: int = 0) -> np.ndarray:
        """The prescribed displacement (order 0) or its order-th theta derivative, as a full
        interleaved vector (zero off the plates)."""
        out = np.zeros(3 * len(self.nodes))
        for idx, sz, sr in self.groups:
            X = self.nodes[idx]
            t = sr * theta
            c, s = math.cos(t), math.sin(t)
            if order == 0:
                u = np.column_stack(
                    [
                        c * X[:, 0] - s * X[:, 1] - X[:, 0],
                        s * X[:, 0] + c * X[:, 1] - X[:, 1],
                        np.full(len(X), sz * dz),
                    ]
                )
            elif order == 1:
                u = sr * np.column_stack(
                    [-s * X[:, 0] - c * X[:, 1], c * X[:, 0] - s * X[:, 1], np.zeros(len(X))]
                )
            else:
                u = sr**2 * np.column_stack(
                    [-c * X[:, 0] + s * X[:, 1], -s * X[:, 0] - c * X[:, 1], np.zeros(len(X))]
                )
            if not self.clamped:
                u[:, :2] = 0.0
            out[(3 * idx[:, None] + np.arange(3)).ravel()] = u.ravel()
        return out


def free_map(ndof: int, prescribed: np.ndarray, ties=()) -> sp.csr_matrix:
    """T (ndof x nq): the free dofs as unknowns, except tied ones. ``ties``: an iterable of
    (slave_node, master_node, R) with u_slave = R u_master (R 3 x 3), or (node, node, B) with
    u_node = B z, B (3 x m) a basis of the node's allowed motions."""
    fixed = np.zeros(ndof, bool)
    fixed[prescribed] = True
    tied = {s for s, _m, _R in ties}
    rows, cols, vals = [], [], []
    col = {}
    nq = 0
    for d in np.flatnonzero(~fixed):
        if d // 3 in tied:
            continue
        col[d] = nq
        rows.append(d)
        cols.append(nq)
        vals.append(1.0)
        nq += 1
    for s, m, R in ties:
        R = np.asarray(R, float)
        if s == m:  # a self-tied node: its own reduced unknowns (none where all are given)
            for j in range(R.shape[1]):
                hit = [i for i in range(3) if R[i, j] != 0.0 and not fixed[3 * s + i]]
                for i in hit:
                    rows.append(3 * s + i)
                    cols.append(nq)
                    vals.append(R[i, j])
                nq += bool(hit)
            continue
        for i in range(3):
            if fixed[3 * s + i]:
                continue
            for j in range(3):
                if R[i, j] != 0.0 and (3 * m + j) in col:
                    rows.append(3 * s + i)
                    cols.append(col[3 * m + j])
                    vals.append(R[i, j])
    return sp.csr_matrix((vals, (rows, cols)), shape=(ndof, nq))


class Congruence:
    """T^T K T for every K of one sparsity pattern, as one sparse product with K's values.

    Each entry K_rs contributes T_(r,q1) T_(s,q2) K_rs to (T^T K T)_(q1,q2); the map from K's
    values to the product's is linear and fixed by the two patterns, so it is built once (a
    matrix P, nnz(T^T K T) x nnz(K)) and each new tangent costs P @ K.data: 0.02 s on a
    one-layer wedge (2.2 M entries in the product) where scipy's two general products took
    0.24 s, 0.03 s against 0.69 s on its sector. A K of another pattern rebuilds the map."""

    def __init__(self, T: sp.csr_matrix):
        self.T = sp.csr_matrix(T)
        self._key = None

    def __call__(self, K: sp.csr_matrix) -> sp.csr_matrix:
        K = sp.csr_matrix(K)
        if not self._same(K):
            self._build(K)
        return sp.csr_matrix(
            (self._P @ K.data, self._indices, self._indptr), shape=(self.T.shape[1],) * 2
        )

    def _same(self, K) -> bool:
        k = self._key
        return (
            k is not None
            and k[0].shape == K.indptr.shape
            and k[1].shape == K.indices.shape
            and np.array_equal(k[0], K.indptr)
            and np.array_equal(k[1], K.indices)
        )

    @staticmethod
    def _expand(T, rows):
        """For each entry of ``rows``, every (column, value) of T's row there: (which entry,
        column, value)."""
        n = np.diff(T.indptr)[rows]
        which = np.repeat(np.arange(len(rows)), n)
        offset = np.arange(len(which)) - np.repeat(np.cumsum(n) - n, n)
        pos = T.indptr[rows][which] + offset
        return which, T.indices[pos], T.data[pos]

    def _build(self, K) -> None:
        T, nq = self.T, self.T.shape[1]
        r = np.repeat(np.arange(K.shape[0]), np.diff(K.indptr))
        e1, q1, c1 = self._expand(T, r)
        i2, q2, c2 = self._expand(T, K.indices[e1])
        e = e1[i2]
        key = q1[i2].astype(np.int64) * nq + q2
        uniq, slot = np.unique(key, return_inverse=True)
        self._P = sp.csr_matrix((c1[i2] * c2, (slot, e)), shape=(len(uniq), K.nnz))
        self._indices = (uniq % nq).astype(np.int32)
        self._indptr = np.concatenate([[0], np.cumsum(np.bincount(uniq // nq, minlength=nq))])
        self._key = (K.indptr.copy(), K.indices.copy())


@dataclass
class State:
    """A converged equilibrium: the displacement, the plates' controls, the reactions."""

    u: np.ndarray
    q: np.ndarray
    dz: float
    theta: float
    force_z: float  # the part's push on the top plate, N (positive: apart, as F and F_n)
    torque: float  # the top plate's torque on the part about the axis, N mm (as tau)
    energy: float
    iterations: int
    residual: float
    negative_eigenvalues: int | None  # the reduced tangent's inertia (None: not measured)
    control: float = 0.0  # the path's parameter at this state (delta or phi)
    # the forces conjugate to the plates' controls, dW/d dz (N) and dW/d theta (N mm): the
    # plates' reactions however the domain is cut (a symmetry's ties carry force and torque
    # between a wedge's own top and bottom; the whole part's are copies x these)
    dW_ddz: float = 0.0
    dW_dtheta: float = 0.0
    passed_negative: int = 0  # the most negative eigenvalues of a tangent met on the way
    refreshes: int = 0  # tangents factored during the iterations (0: modified Newton only)
    tangent: object = field(default=None, repr=False)  # for the next step's predictor
    factor: object = field(default=None, repr=False)
    before: State | None = field(default=None, repr=False)  # the path's previous state

    def drop_tangent(self) -> None:
        self.tangent = self.factor = None


@dataclass
class Problem:
    """One body with its plates: u = T q + plates.motion(dz, theta)."""

    hyper: Hyperelastic
    T: sp.csr_matrix
    plates: Plates
    top: np.ndarray  # node indices whose reaction is the top plate's
    free_rotation: bool = False
    stats: dict = field(
        default_factory=lambda: {"factorizations": 0, "iterations": 0, "modified": 0}
    )
    _congruence: Congruence | None = field(default=None, repr=False)
    _patterns: Patterns = field(default_factory=Patterns, repr=False)
    _forces: list = field(default_factory=list, repr=False)  # (u, force) pairs, newest first
    REMEMBERED: ClassVar[int] = 4  # the arc predictor's three candidates and one more
    trace: list | None = None  # where given, every iteration's (dz, residual, fresh, step)

    @property
    def force_floor(self) -> float:
        """A force below any the problem carries (N), the residual's scale at rest:
        mu x volume^(2/3) x 1e-7."""
        return self.hyper.mu * self.hyper.asm.volume ** (2.0 / 3.0) * 1e-7

    def rest(self) -> State:
        """The undeformed body with the plates at rest: an exact equilibrium (zero force),
        with its tangent for the first step's predictor."""
        u = np.zeros(self.hyper.asm.ndof)
        K = self.hyper.tangent(u)
        fac = self._factor(K, 0.0, 0.0, u)
        return State(
            u,
            np.zeros(self.T.shape[1]),
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0,
            0.0,
            fac.negative,
            tangent=K,
            factor=fac,
        )

    def displacement(self, q, dz, theta):
        return self.T @ q + self.plates.motion(dz, theta)

    def reactions(self, f: np.ndarray) -> tuple[float, float]:
        F = f.reshape(-1, 3)[self.top]
        X = self.plates.nodes[self.top]
        return float(F[:, 2].sum()), float(np.sum(X[:, 0] * F[:, 1] - X[:, 1] * F[:, 0]))

    def solve(
        self,
        dz,
        theta0,
        prev: State | None = None,
        *,
        max_iter=MAX_ITER,
        rtol=RTOL,
        patience: int | None = None,
        watch_iterates: bool = True,
    ):
        """Newton at the plate gap dz (and rotation theta0, the start when it is free), from
        the tangent predictor of ``prev`` (a converged state: its tangent's response to the
        plates' move), or from rest. ``patience``: give up after that many fresh tangents in
        a row that bring no new smallest residual (where a caller has another method to
        hand the step to). ``watch_iterates``: report the most negative eigenvalues of the
        tangents met on the way (a bifurcation or snap passed within the step), of iterates
        within INERTIA_BELOW of equilibrium; off where the step starts on a buckled path
        whose iterates are off it by construction, as the arc's are. A stale step that
        lowered the energy but raised the residual is taken back and the tangent refreshed
        where it started. Raises :class:`FESolveError` if it does not converge."""
        T, h = self.T, self.hyper
        q, theta = np.zeros(T.shape[1]), float(theta0)
        if prev is not None:
            q, theta = self._predict(prev, dz, float(theta0))
        # modified Newton first: the previous state's factor, refreshed (full Newton) as soon
        # as the residual stops falling fast
        fac = None if prev is None else prev.factor
        last, res, passed, refreshes = math.inf, math.inf, 0, 0
        best, fruitless, near = math.inf, 0, None  # near: a fresh (K, factor) below REUSE_BELOW
        undo = None  # where the last step was a stale one: the iterate before it, its residual
        for it in range(1, max_iter + 1):
            while True:
                u = self.displacement(q, dz, theta)
                f = self._force(u)  # the iterate before a stale step: remembered
                r = T.T @ f
                fz, tq = self.reactions(f)
                if self.free_rotation:
                    r = np.append(r, self.plates.motion(dz, theta, 1) @ f)
                scale = max(abs(fz), np.abs(f).max(), self.force_floor)
                res = float(np.linalg.norm(r)) / scale
                if undo is None or res <= undo[2] or res < rtol:
                    break
                # a stale step that lowered the energy but raised the residual (past the
                # onset its direction runs along the stiff modes): taken back, and the
                # tangent refreshed where it started
                q, theta = undo[0], undo[1]
                undo = fac = None
                self.stats["undone"] = self.stats.get("undone", 0) + 1
            undo = None
            if res < rtol:
                return self._converged(u, q, dz, theta, f, it - 1, res, passed, refreshes, near)
            if not math.isfinite(res):
                break
            stale = not (fac is None or res > MODIFIED_RATE * last)
            if res < best:
                best, fruitless = res, 0
            if not stale:
                if patience is not None and fruitless >= patience:
                    break
                fruitless += 1
                K = h.tangent(u)
                fac = self._factor(K, dz, theta, f)
                near = (K, fac) if res < REUSE_BELOW else None
                refreshes += 1
                if watch_iterates and fac.negative is not None and res < INERTIA_BELOW:
                    passed = max(passed, fac.negative)
            else:
                self.stats["modified"] += 1
            last = res
            d = -fac.solve(r)
            if not np.all(np.isfinite(d)):
                break
            # backtrack on the energy (equilibria are its stationary points) and where a
            # full step turns an element inside out
            W0 = h.energy(u)
            step, ok = 1.0, False
            for _ in range(10):
                qn = q + step * d[: T.shape[1]]
                tn = theta + step * d[-1] if self.free_rotation else theta
                try:
                    W = h.energy(self.displacement(qn, dz, tn))
                except FESolveError:
                    step *= 0.5
                    continue
                if W <= W0 + 1e-10 * abs(W0) + 1e-14:
                    ok = True
                    break
                if step < 0.05:  # a fresh direction's shortest step is taken, a stale one's not
                    ok = not stale
                    break
                step *= 0.5
            if not ok:
                if stale:  # an old tangent's direction that does not descend: refresh it
                    fac, last = None, math.inf
                    continue
                break
            undo = (q, theta, res) if stale else None
            q, theta = qn, tn
            self.stats["iterations"] += 1
            if self.trace is not None:
                self.trace.append((dz, res, not stale, step))
        err = FESolveError(
            f"Newton did not converge at dz = {dz:.6g} mm (residual {res:.2e} after {it} "
            "iterations)"
        )
        err.residual = res if math.isfinite(res) else None
        err.iterations = it
        raise err

    def solve_arc(
        self, prev: State, before: State, ds: float, weight: float, *, max_iter=MAX_ITER, rtol=RTOL
    ):
        """Arc length in the plates' (dz, theta), for a torque-free problem past its onset:
        the next equilibrium a distance ``ds`` (mm) along the path from ``prev``, measured as
        sqrt(d dz^2 + (weight d theta)^2) (``weight`` mm/rad: a radius, so both are plate
        displacements). Riks' normal plane: the predictor steps ds along the secant from
        ``before`` to ``prev``, the corrector stays on the plane through it normal to that
        secant, with dz one more unknown (bordered twice: the factor of the (q, theta)
        tangent and the plates' approach). Where the twist runs away from the compression
        (past a bifurcation) theta leads, where it stalls dz does, without a switch.
        Backtracks on the residual's norm (the corrector is not an energy descent)."""
        if not self.free_rotation:
            raise ValueError("arc length here follows a torque-free path (theta free)")
        T, h = self.T, self.hyper
        n = T.shape[1]
        sec = np.array([prev.dz - before.dz, weight * (prev.theta - before.theta)])
        norm = float(np.hypot(*sec))
        if norm == 0.0:
            raise FESolveError("arc length needs two distinct states to set its direction")
        t, q, dz, theta, x_b = self._arc_predict(prev, before, sec / norm, ds / norm, ds, weight)
        # modified Newton on prev's factor first; the border (the plates' approach's dR/d dz)
        # is the factored tangent's, so a stale iteration assembles nothing (a tangent costs
        # most of a factorisation's time)
        fac = prev.factor if x_b is not None else None
        last, res, refreshes = math.inf, math.inf, 0
        best, fruitless, near, crawl = math.inf, 0, None, 0
        for it in range(1, max_iter + 1):
            u = self.displacement(q, dz, theta)
            f = self._force(u)
            t1 = self.plates.motion(dz, theta, 1)
            R = np.append(T.T @ f, t1 @ f)
            fz, tq = self.reactions(f)
            scale = max(abs(fz), np.abs(f).max(), self.force_floor)
            res = float(np.linalg.norm(R)) / scale
            if res < rtol:
                # the iterates are off the path by construction (the plane, not the path):
                # their tangents' inertia says nothing of the path's stability, which the
                # converged states' own inertia tells
                return self._converged(u, q, dz, theta, f, it - 1, res, 0, refreshes, near)
            if not math.isfinite(res):
                break
            stale = not (fac is None or res > MODIFIED_RATE * last)
            if res < best:
                best, fruitless = res, 0
            if not stale:
                # fresh tangents that bring no new smallest residual: the step is too long
                # (the caller cuts it) and more iterations would not save it
                if fruitless >= PATIENCE:
                    break
                fruitless += 1
                K = h.tangent(u)
                fac = self._factor(K, dz, theta, f)
                near = (K, fac) if res < REUSE_BELOW else None
                x_b = self._border(fac, K, dz, theta)
                refreshes += 1
            else:
                self.stats["modified"] += 1
            last = res
            x_R = fac.solve(R)
            # the plane: t0 d dz + t1 weight d theta = 0 (the predictor lies on it)
            ddz = (t[1] * weight * x_R[-1]) / (t[0] - t[1] * weight * x_b[-1])
            d = -(x_R + x_b * ddz)
            if not (np.all(np.isfinite(d)) and math.isfinite(ddz)):
                break
            # a correction that moves the plates by more than half the step has found the
            # soft mode of a stale tangent (the post-buckled plateau's), not the path: refresh
            # the tangent; a fresh one's correction is cut to that length
            move = float(np.hypot(ddz, weight * d[-1]))
            if move > ARC_CORRECTION * ds:
                if stale:
                    fac, last = None, math.inf
                    continue
                d, ddz = d * (ARC_CORRECTION * ds / move), ddz * (ARC_CORRECTION * ds / move)
            step, ok = 1.0, False
            for _ in range(10):
                qn, tn, zn = q + step * d[:n], theta + step * d[-1], dz + step * ddz
                try:
                    rn = self._residual(qn, zn, tn)
                except FESolveError:
                    rn = math.inf
                if rn < res * scale:
                    ok = True
                    break
                if step < 0.05:  # as in solve: a stale direction that never descends refreshes
                    ok = math.isfinite(rn) and not stale
                    break
                step *= 0.5
            if not ok:
                if stale:
                    fac, last = None, math.inf
                    continue
                break
            q, theta, dz = qn, tn, zn
            self.stats["iterations"] += 1
            if self.trace is not None:
                self.trace.append((dz, res, not stale, step))
            crawl = crawl + 1 if not stale and step <= CRAWL_STEP else 0
            if crawl >= CRAWL:
                break
        why = (
            f"; {crawl} fresh tangents in a row moved {CRAWL_STEP:.3g} of their step or less"
            if crawl >= CRAWL
            else ""
        )
        err = FESolveError(
            f"arc length did not converge from dz = {prev.dz:.6g} mm by ds = {ds:.3g} mm "
            f"(residual {res:.2e} after {it} iterations{why})"
        )
        err.residual = res if math.isfinite(res) else None
        err.iterations = it
        raise err

    def _arc_predict(self, prev, before, sec, ratio, ds, weight):
        """The arc step's start and direction (a unit vector in (dz, weight theta)): of the
        secant's (a step ``ds`` on along the line through ``before`` and ``prev``, q
        extrapolated by ``ratio`` of the last step) and the tangent's (``prev``'s factored
        tangent's response to a move of the plates, the direction the path has at
        ``prev``), the one with the smaller residual. On a path that bends (a buckled
        pattern growing on hinges), the secant lags the bend by the last step's angle, and
        its q, a straight line through two states, lands far off the equilibrium; the
        tangent starts on the path's own direction; the parabola through the last three
        states (where there are three) follows the bend as well, in the soft mode's
        amplitude too, which the tangent cannot (the post-buckled tangent is nearly singular
        along the next mode, and a start off in its amplitude cost the paper's design 7-10
        damped iterations a step and steps that never grew). Also returns ``prev``'s border (its
        factor's response to the gap, None without a factor), the corrector's first.
        Counts the winners in ``stats['predictor']`` as arc-secant, arc-tangent and
        arc-parabola."""
        n = self.T.shape[1]
        cands = [
            (
                "arc-secant",
                sec,
                prev.q + ratio * (prev.q - before.q),
                prev.dz + ds * sec[0],
                prev.theta + ds * sec[1] / weight,
            )
        ]
        x = None
        if prev.tangent is not None and prev.factor is not None:
            x = self._border(prev.factor, prev.tangent, prev.dz, prev.theta)
            v = np.array([1.0, -weight * x[-1]])  # (d dz, weight d theta) per unit d dz
            if np.all(np.isfinite(x)):
                tt = v / np.hypot(*v)
                tt = tt if tt @ sec >= 0.0 else -tt  # on along the path, not back
                step = ds * tt[0]  # the move in dz
                cands.append(
                    (
                        "arc-tangent",
                        tt,
                        prev.q - x[:n] * step,
                        prev.dz + step,
                        prev.theta - x[-1] * step,
                    )
                )
        if before.before is not None:
            cands.append(("arc-parabola", *_parabola((before.before, before, prev), ds, weight)))
        res = [self._residual(q, dz, th) for _k, _t, q, dz, th in cands]
        best = int(np.argmin(res)) if math.isfinite(min(res)) else 0
        counts = self.stats.setdefault("predictor", {})
        counts[cands[best][0]] = counts.get(cands[best][0], 0) + 1
        return (*cands[best][1:], x)

    def _border(self, fac, K, dz, theta) -> np.ndarray:
        """The (q, theta) response to a unit move of the plates' gap under the tangent K
        (factored in ``fac``): fac^-1 of dR/d dz, the bordered system's second column."""
        Ka = K @ self.plates.approach()
        t1 = self.plates.motion(dz, theta, 1)
        return fac.solve(np.append(self.T.T @ Ka, t1 @ Ka))

    def _converged(self, u, q, dz, theta, f, iterations, res, passed, refreshes, near=None):
        """The converged state at u, with its tangent factored (the next step's predictor and
        the state's inertia) and the plates' reactions. ``near``: the (tangent, factor) of
        the last fresh iterate, where its residual was below REUSE_BELOW: then that one is
        the state's, as a commercial code's "negative eigenvalues" are those of its last
        factored iteration matrix (a zero crossing between it and the state, a correction
        in Newton's quadratic basin away, shows at the next step's). Otherwise the state's
        own is factored: one assembly and factorisation more (on the paper's coarse
        torque-free compression the reuse saves 7 % of the factorisations: 336 against 363)."""
        h = self.hyper
        if near is not None:
            K, fac = near
            self.stats["reused"] = self.stats.get("reused", 0) + 1
        else:
            K = h.tangent(u)
            fac = self._factor(K, dz, theta, f)
        fz, tq = self.reactions(f)
        return State(
            u,
            q,
            dz,
            theta,
            -fz,
            tq,
            h.energy(u),
            iterations,
            res,
            fac.negative,
            tangent=K,
            factor=fac,
            passed_negative=passed,
            refreshes=refreshes,
            dW_ddz=float(self.plates.approach() @ f),
            dW_dtheta=float(self.plates.motion(dz, theta, 1) @ f),
        )

    def _residual(self, q, dz, theta) -> float:
        """The residual's norm at (q, theta), inf where an element turns inside out."""
        u = self.displacement(q, dz, theta)
        try:
            f = self._force(u)
        except FESolveError:
            return math.inf
        r = self.T.T @ f
        if self.free_rotation:
            r = np.append(r, self.plates.motion(dz, theta, 1) @ f)
        return float(np.linalg.norm(r))

    def _force(self, u: np.ndarray) -> np.ndarray:
        """The internal force at u, remembered for the last few u: a corrector's line search
        and a predictor's candidates evaluate the point the next iteration starts from, which
        then needs its force again (on the paper's coarse torque-free path, 5.2 force
        assemblies a factorisation before, 3.9 after). Read-only: the array is shared with
        later calls at the same u."""
        for v, f in self._forces:
            if np.array_equal(v, u):
                return f
        f = self.hyper.force(u)
        f.flags.writeable = False
        self._forces = [(u.copy(), f), *self._forces[: self.REMEMBERED - 1]]
        return f

    def _controls(self, dz: float, theta: float) -> np.ndarray:
        """The plates' prescribed controls: dz, and theta where it is not an unknown."""
        return np.array([dz, 0.0 if self.free_rotation else theta])

    def _predict(self, prev: State, dz: float, theta0: float):
        """Newton's start at (dz, theta0) from the converged ``prev``: of the predictors
        available, the one with the smallest residual (a force evaluation each):

        - the tangent's: ``prev``'s tangent's response to the plates' move;
        - the secant through ``prev.before`` and ``prev``, and the parabola through
          ``prev.before.before`` as well, in the plates' controls. Past a bifurcation the
          tangent is soft along the mode and overshoots; blocks turning on thin hinges trace
          arcs, which a straight predictor stretches and a parabola follows.

        Counts the winners in ``stats['predictor']``."""
        theta = prev.theta if self.free_rotation else theta0
        kinds, guesses = [], []
        if prev.tangent is not None:
            dg = self.plates.motion(dz, theta) - self.plates.motion(prev.dz, prev.theta)
            Kd = prev.tangent @ dg
            rhs = self.T.T @ Kd
            if self.free_rotation:
                rhs = np.append(rhs, self.plates.motion(prev.dz, prev.theta, 1) @ Kd)
            d = -prev.factor.solve(rhs)
            kinds.append("tangent")
            guesses.append(
                (prev.q + d[: self.T.shape[1]], theta + d[-1] if self.free_rotation else theta)
            )
        # the path's last states at parameters t along the last step (prev at 0, before at -1)
        c0, pts, st = self._controls(prev.dz, prev.theta), [], prev
        e = c0 - (self._controls(prev.before.dz, prev.before.theta) if prev.before else c0)
        if e @ e > 0.0:
            while st is not None and len(pts) < 3:
                t = float((self._controls(st.dz, st.theta) - c0) @ e / (e @ e))
                if not pts or t < pts[-1][0] - 1e-9:
                    pts.append((t, st))
                st = st.before
            t = float((self._controls(dz, theta0) - c0) @ e / (e @ e))
            for k, kind in ((2, "secant"), (3, "parabola")):
                if len(pts) < k:
                    break
                ts = [p[0] for p in pts[:k]]
                w = [math.prod((t - tj) / (ti - tj) for tj in ts if tj != ti) for ti in ts]
                q = sum(wi * p[1].q for wi, p in zip(w, pts[:k], strict=True))
                th = sum(wi * p[1].theta for wi, p in zip(w, pts[:k], strict=True))
                kinds.append(kind)
                guesses.append((q, th if self.free_rotation else theta))
        counts = self.stats.setdefault("predictor", {})
        res = [self._residual(q, dz, th) for q, th in guesses] if len(guesses) > 1 else [0.0]
        if not guesses or not math.isfinite(min(res)):
            counts["none"] = counts.get("none", 0) + 1
            return prev.q.copy(), theta
        best = int(np.argmin(res))
        counts[kinds[best]] = counts.get(kinds[best], 0) + 1
        return guesses[best]

    def reduced_tangent(self, K, dz, theta, f) -> sp.spmatrix:
        """The tangent on the unknowns: T^T K T, bordered by theta's row and column where
        the plates turn freely (f: the force at the state, for theta's second derivative)."""
        T = self.T
        if self._congruence is None:
            self._congruence = Congruence(T)
        Kr = self._congruence(K)
        if self.free_rotation:
            t1 = self.plates.motion(dz, theta, 1)
            t2 = self.plates.motion(dz, theta, 2)
            Kt = K @ t1
            col = (T.T @ Kt)[:, None]
            corner = np.array([[t1 @ Kt + t2 @ f]])
            Kr = sp.bmat([[Kr, sp.csr_matrix(col)], [sp.csr_matrix(col.T), corner]])
        return Kr

    def _factor(self, K, dz, theta, f) -> Factor:
        self.stats["factorizations"] += 1
        return factor(self.reduced_tangent(K, dz, theta, f), self._patterns)


def _parabola(states, ds: float, weight: float):
    """The quadratic through three states of a path (oldest first) in its chord length in
    (dz, weight theta), extrapolated a length ``ds`` past the last: (its unit direction
    there in (dz, weight theta), q, dz, theta)."""
    c = [np.array([st.dz, weight * st.theta]) for st in states]
    s1 = -float(np.hypot(*(c[2] - c[1])))
    ss = (s1 - float(np.hypot(*(c[1] - c[0]))), s1, 0.0)
    w, dw = [], []
    for i, si in enumerate(ss):
        others = [sj for j, sj in enumerate(ss) if j != i]
        w.append(math.prod((ds - sj) / (si - sj) for sj in others))
        dw.append(sum((ds - others[1 - k]) / ((si - sk) * (si - others[1 - k]))
                      for k, sk in enumerate(others)))  # fmt: skip
    t = sum(dwi * ci for dwi, ci in zip(dw, c, strict=True))
    q = sum(wi * st.q for wi, st in zip(w, states, strict=True))
    dz = sum(wi * st.dz for wi, st in zip(w, states, strict=True))
    theta = sum(wi * st.theta for wi, st in zip(w, states, strict=True))
    return t / np.hypot(*t), q, float(dz), float(theta)


@dataclass(frozen=True)
class Step:
    """One converged step of a path, or a failed try (``converged`` False) with its reason."""

    control: float
    converged: bool
    iterations: int
    residual: float | None  # None: a failed try that never had one (an element inverted)
    negative_eigenvalues: int | None
    note: str = ""


def stability_note(cur: State, st: State) -> str:
    """What the inertia says of the step from ``cur`` to ``st`` ("" where nothing changed)."""
    if st.negative_eigenvalues is not None and st.passed_negative > st.negative_eigenvalues:
        return (
            f"the tangent had {st.passed_negative} negative eigenvalue(s) on the way to this "
            f"state, which has {st.negative_eigenvalues}: stability was lost within the step "
            "(a bifurcation or a snap) and Newton, descending the energy, went on along "
            "the stable branch"
        )
    if (
        cur.negative_eigenvalues is not None
        and st.negative_eigenvalues is not None
        and st.negative_eigenvalues != cur.negative_eigenvalues
    ):
        return (
            f"the tangent's negative eigenvalues went {cur.negative_eigenvalues} -> "
            f"{st.negative_eigenvalues}: stability "
            + ("lost" if st.negative_eigenvalues > cur.negative_eigenvalues else "regained")
        )
    return ""


def follow(
    problem: Problem,
    controls: np.ndarray,
    state_at,
    start: State,
    *,
    first: float,
    largest: float,
    on_state=None,
    stop=None,
    on_failure=None,
):
    """Follow a path from ``start`` through each value in ``controls`` in turn, with steps
    that adapt (grow after easy steps, halve after a failure, never past the next requested
    value). ``state_at(previous_state, control)`` solves one point.
    ``on_state(control, state)`` sees every converged state; ``stop(state)`` True ends the
    path; ``on_failure(states, exc)`` True ends it at a failed try (another method takes
    over from the states so far) instead of cutting the step. Returns (states, steps) where
    steps includes every failed try."""
    states, steps = [start], []
    c, h = start.control, first
    targets = [float(x) for x in np.atleast_1d(controls)]
    while targets:
        goal = targets[0]
        nxt = goal if abs(goal - c) <= h else c + math.copysign(h, goal - c)
        cur = states[-1]
        try:
            st = state_at(cur, nxt)
        except FESolveError as exc:
            # the failed try's last residual where Newton got one (never NaN in a record)
            last = getattr(exc, "residual", None)
            its = getattr(exc, "iterations", MAX_ITER)
            if on_failure is not None and on_failure(states, exc):
                steps.append(Step(nxt, False, its, last, None, f"{exc}; path handed on"))
                break
            steps.append(Step(nxt, False, its, last, None, f"{exc}; step cut"))
            h *= CUT
            if h < MIN_STEP_FRACTION * first:
                raise FESolveError(f"the path stopped at {c:.6g}: {exc}") from exc
            continue
        note = stability_note(cur, st)
        steps.append(Step(nxt, True, st.iterations, st.residual, st.negative_eigenvalues, note))
        st.control = nxt
        cur.drop_tangent()  # one tangent alive at a time: it is most of the memory
        st.before = cur  # for the predictor's extrapolations: the last three states
        if cur.before is not None:
            cur.before.before = None
        states.append(st)
        if on_state is not None:
            on_state(nxt, st)
        c = nxt
        if math.isclose(c, goal, rel_tol=0, abs_tol=1e-12 * max(1.0, abs(goal))):
            targets.pop(0)
        if st.refreshes <= 2 and st.iterations <= 12:  # an easy step: the next may be longer
            h = min(h * GROW, largest)
        if stop is not None and stop(st):
            break
    return states, steps
