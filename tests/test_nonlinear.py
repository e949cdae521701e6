"""The nonlinear FE tier against closed forms: finite-strain neo-Hookean kinematics, the
Poynting effect of a bulk tube (Rivlin), the elastica past buckling, the solver's stability
tracking."""

import math
import os
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation
from scipy.special import ellipe, ellipk

from metagen.fe.blocks import box, tube
from metagen.fe.elasticity import Assembler
from metagen.fe.errors import FESolveError
from metagen.fe.factor import PARDISO_FROM, Analysis, Patterns, factor
from metagen.fe.hyper import Hyperelastic, skfem_tangent
from metagen.fe.material import RESIN, Material
from metagen.fe.nonlinear import Plates, Problem, follow, free_map


def _cube(n=2):
    m = box(1.0, 1.0, 1.0, (n, n, n))
    return m, Hyperelastic(Assembler(m.nodes, m.tets), RESIN)


def test_tangent_is_the_derivative_of_the_force_and_matches_scikit_fem():
    m, h = _cube()
    rng = np.random.default_rng(0)
    u = 0.01 * rng.standard_normal(h.asm.ndof)
    K = h.tangent(u)
    v = rng.standard_normal(h.asm.ndof)
    eps = 1e-6
    fd = (h.force(u + eps * v) - h.force(u - eps * v)) / (2 * eps)
    assert np.abs(fd - K @ v).max() <= 1e-6 * np.abs(K @ v).max()
    dW = (h.energy(u + eps * v) - h.energy(u - eps * v)) / (2 * eps)
    assert dW == pytest.approx(h.force(u) @ v, rel=1e-6)
    Ks = skfem_tangent(m.nodes, m.tets, u, RESIN)
    assert abs(K - Ks).max() <= 1e-12 * abs(K).max()
    assert abs(K - K.T).max() <= 1e-12 * abs(K).max()


def test_the_tangent_at_rest_is_the_linear_tiers_stiffness():
    m, h = _cube()
    K0 = h.asm.stiffness(RESIN)
    assert abs(K0 - h.tangent(np.zeros(h.asm.ndof))).max() <= 1e-12 * abs(K0).max()


def test_a_rigid_rotation_of_60_degrees_has_no_stress_and_no_force():
    m, h = _cube()
    axis = np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0)
    R = Rotation.from_rotvec(math.pi / 3 * axis).as_matrix()
    u = (m.nodes @ R.T - m.nodes + [0.3, -0.2, 0.1]).ravel()
    scale = RESIN.mu * 1.0  # a force of the material's order on this unit cube
    assert np.abs(h.force(u)).max() <= 1e-12 * scale
    assert abs(h.energy(u)) <= 1e-12 * scale
    assert np.abs(h.first_piola(u)).max() <= 1e-12 * RESIN.mu


@pytest.mark.parametrize("stretch", [1.3, 0.7])
def test_uniaxial_stretch_matches_the_closed_form(stretch):
    """Free lateral faces: the lateral stretch l solves P_11 = mu (l - 1/l) + lam ln J / l = 0
    (J = L l^2), and the axial P_33 = mu (L - 1/L) + lam ln J / L."""
    m, h = _cube()
    g = m.groups
    pl = Plates(m.nodes, ((g["top"], 1.0, 0.0), (g["bottom"], 0.0, 0.0)), clamped=False)
    pres = np.unique(np.concatenate([pl.dofs(), 3 * g["x0"], 3 * g["y0"] + 1]))
    pr = Problem(h, free_map(h.asm.ndof, pres), pl, g["top"])
    states, steps = follow(
        pr,
        [stretch - 1.0],
        lambda prev, c: pr.solve(c, 0.0, prev, rtol=1e-10),
        pr.rest(),
        first=0.1,
        largest=0.2,
    )
    mu, lam, L = RESIN.mu, RESIN.lam, stretch
    lat = brentq(lambda x: mu * (x - 1 / x) + lam * math.log(L * x * x) / x, 0.3, 2.0)
    P33 = mu * (L - 1 / L) + lam * math.log(L * lat * lat) / L
    st = states[-1]
    assert all(s.converged for s in steps[-1:])
    assert -st.force_z == pytest.approx(P33, rel=1e-8)  # top face area 1: force = P_33
    x = m.nodes + st.u.reshape(-1, 3)
    assert np.ptp(x[:, 0]) == pytest.approx(lat, rel=1e-8)
    assert st.negative_eigenvalues == 0


def test_simple_shear_matches_the_closed_form():
    """Boundary nodes follow x += gamma z; the interior, free, must follow it too, and the
    Cauchy stress is mu (B - I): sigma_13 = mu gamma, sigma_11 = mu gamma^2, the rest 0."""
    m, h = _cube(3)
    gam = 0.5
    bnd = np.unique(np.concatenate(list(m.groups.values())))
    X = m.nodes

    class Shear(Plates):
        def motion(self, dz, theta, order=0):
            out = np.zeros(3 * len(X))
            if order == 0:
                out[3 * bnd] = dz * X[bnd, 2]
            return out

    pl = Shear(X, ((bnd, 0.0, 0.0),), clamped=True)
    pr = Problem(h, free_map(h.asm.ndof, pl.dofs()), pl, m.groups["top"])
    st = pr.solve(gam, 0.0, pr.rest())
    U = st.u.reshape(-1, 3)
    assert np.abs(U[:, 0] - gam * X[:, 2]).max() < 1e-9
    assert np.abs(U[:, 1:]).max() < 1e-9
    F = np.eye(3) + gam * np.outer([1, 0, 0], [0, 0, 1])
    sigma = np.einsum("eqij,kj->eqik", h.first_piola(st.u), F)  # J = 1
    mu = RESIN.mu
    want = mu * (F @ F.T - np.eye(3))
    assert np.abs(sigma - want).max() < 1e-9 * mu
    assert want[0, 0] == pytest.approx(mu * gam**2) and want[0, 2] == pytest.approx(mu * gam)


def test_the_structured_tube_mesh_is_mirror_symmetric():
    """A chiral mesh couples torsion to axial force linearly (a mesh-made Poynting effect):
    the tube's mesh must map onto itself under the mirror y -> -y."""
    m = tube(7.5, 12.5, 40.1, (2, 12, 4))
    key = lambda P: {tuple(np.round(p, 9)) for p in P}  # noqa: E731
    assert key(m.nodes) == key(m.nodes * [1, -1, 1])
    tets = {tuple(sorted(key(m.nodes[t]))) for t in m.tets[:, :4]}
    mirrored = {tuple(sorted(key(m.nodes[t] * [1, -1, 1]))) for t in m.tets[:, :4]}
    assert tets == mirrored


def _twisted_tube(nu: float, phi: float = 0.1):
    """The paper's bulk shell (7.5 .. 12.5 mm, h 40.1 mm) twisted by phi at a fixed length,
    the plates turning rigidly but letting the ends contract radially (as Rivlin's solution
    does): each plate node keeps its turned radial line as its one freedom."""
    ri, ro, H = 7.5, 12.5, 40.1
    m = tube(ri, ro, H, (2, 36, 8))
    h = Hyperelastic(Assembler(m.nodes, m.tets), Material(3.63, nu))
    g = m.groups
    pl = Plates(m.nodes, ((g["top"], 0.0, 1.0), (g["bottom"], 0.0, 0.0)))
    ties = []
    for i in np.concatenate([g["top"], g["bottom"]]):
        x, y, z = m.nodes[i]
        t = phi if z > H / 2 else 0.0
        er = np.array([math.cos(t) * x - math.sin(t) * y, math.sin(t) * x + math.cos(t) * y, 0])
        ties.append((int(i), int(i), (er / math.hypot(x, y))[:, None]))
    pr = Problem(h, free_map(h.asm.ndof, np.zeros(0, int), ties), pl, g["top"])
    st = pr.solve(0.0, phi, pr.rest())
    J = math.pi / 2 * (ro**4 - ri**4)
    G_n = st.force_z * H**2 / (J * phi**2)  # F_n = G_n J (phi / h)^2
    G_s = st.torque * H / (J * phi)  # F_s = tau / R = G_s J phi / (R h)
    return G_n / h.mu, G_s / h.mu


def test_a_bulk_tube_twisted_at_fixed_length_has_rivlins_normal_force():
    """Rivlin (incompressible neo-Hookean tube, ends free to contract): N = mu J tau^2 / 2
    pushing the plates apart and tau = mu J phi / h, so by the paper's definitions
    G_n = mu / 2, G_s = mu and G_n / G_s = 1/2 (the paper's bulk shell: about 0.5). The FE
    at nu = 0.49 lands within 3 %; docs/nonlinear.md gives the derivation and how nu and
    bonded ends move it."""
    g_n, g_s = _twisted_tube(0.49)
    assert g_n == pytest.approx(0.5, rel=0.03)
    assert g_s == pytest.approx(1.0, rel=0.01)
    assert g_n / g_s == pytest.approx(0.5, rel=0.03)


def _column(imperfection: float):
    """A clamped-clamped column 1 x 2 x 40 mm, optionally bent by imperfection x its first
    mode's shape (1 - cos 2 pi z / L) / 2 in the thin direction."""
    t, w, L = 1.0, 2.0, 40.0
    m = box(t, w, L, (2, 2, 24))
    X = m.nodes.copy()
    X[:, 0] += imperfection * t * 0.5 * (1 - np.cos(2 * np.pi * X[:, 2] / L))
    h = Hyperelastic(Assembler(X, m.tets), RESIN)
    g = m.groups
    pl = Plates(X, ((g["top"], -1.0, 0.0), (g["bottom"], 0.0, 0.0)))
    pr = Problem(h, free_map(h.asm.ndof, pl.dofs()), pl, g["top"])
    return pr, t, w, L


def test_the_elastica_past_buckling():
    """Clamped-clamped elastica: P = 16 K(k)^2 EI / L^2 with the bending shortening
    Delta / L = 2 (1 - E(k) / K(k)); the FE's shortening less its axial part P L / (E A)."""
    pr, t, w, L = _column(0.005)
    E, I, A = RESIN.youngs, w * t**3 / 12, w * t
    P_cr = 4 * math.pi**2 * E * I / L**2
    shorten = [0.006 * L, 0.02 * L]
    states, _steps = follow(
        pr,
        shorten,
        lambda prev, c: pr.solve(c, 0.0, prev),
        pr.rest(),
        first=0.001 * L,
        largest=0.004 * L,
    )
    got = {round(s.control, 9): s for s in states}
    for d in shorten:
        st = got[round(d, 9)]
        P = st.force_z
        bend = d - P * L / (E * A)
        m = brentq(lambda m, b=bend: 2 * (1 - ellipe(m) / ellipk(m)) - b / L, 1e-12, 0.99)
        P_el = 16 * ellipk(m) ** 2 * E * I / L**2
        assert P > P_cr * 0.97
        assert P == pytest.approx(P_el, rel=0.02)


def test_arc_length_follows_the_elastica_and_stays_on_its_plane():
    """The torque-free arc length (the rheometer's path past the onset) on the imperfect
    clamped column, its top free to turn about the axis: from two strain-controlled states
    past the buckling, arc steps of 0.05 % of L in (dz, theta) along the buckled branch.
    Every state is converged and lies on the plane through its predictor normal to the
    predictor's direction (the secant's or the tangent's, whichever starts nearer
    equilibrium); the last one's force is the elastica's at its shortening within 2 %."""
    pr0, t, w, L = _column(0.005)
    g = {"top": pr0.top}
    X = pr0.plates.nodes
    bottom = np.flatnonzero(np.isclose(X[:, 2], 0.0))
    pl = Plates(X, ((g["top"], -1.0, 1.0), (bottom, 0.0, 0.0)))
    pr = Problem(pr0.hyper, free_map(pr0.hyper.asm.ndof, pl.dofs()), pl, g["top"], True)
    E, I, A = RESIN.youngs, w * t**3 / 12, w * t
    states, _ = follow(
        pr,
        [0.006 * L, 0.007 * L],
        lambda prev, c: pr.solve(c, prev.theta, prev),
        pr.rest(),
        first=0.001 * L,
        largest=0.004 * L,
    )
    prev = states[-1]
    radius = 1.0
    while prev.dz < 0.012 * L:
        sec = np.array([prev.dz - prev.before.dz, radius * (prev.theta - prev.before.theta)])
        norm, ds = np.linalg.norm(sec), 0.0005 * L
        tdir, _q, dz0, theta0, _x = pr._arc_predict(
            prev, prev.before, sec / norm, ds / norm, ds, radius
        )
        assert tdir @ sec > 0 and np.hypot(dz0 - prev.dz, radius * (theta0 - prev.theta)) == (
            pytest.approx(ds)
        )
        st = pr.solve_arc(prev, prev.before, ds, radius)
        assert st.residual < 1e-5
        off = np.array([st.dz - dz0, radius * (st.theta - theta0)])
        assert abs(off @ tdir) < 1e-9 * L  # on the plane through the predictor
        st.before, prev.before = prev, None
        prev = st
    P = prev.force_z
    bend = prev.dz - P * L / (E * A)
    m = brentq(lambda m: 2 * (1 - ellipe(m) / ellipk(m)) - bend / L, 1e-12, 0.99)
    assert P == pytest.approx(16 * ellipk(m) ** 2 * E * I / L**2, rel=0.02)
    # nothing turns a column about its axis but the box mesh's chiral cut (measured 9e-6 rad)
    assert abs(prev.theta) < 1e-4


def test_the_arc_parabola_extrapolates_a_path_to_third_order():
    """The arc corrector's third predictor: through three states of a path, in its chord
    length. A straight path (q linear too) comes out exactly; on a circle of radius 1 in
    (dz, weight theta) the start's error falls as the cube of the step, its direction's at
    least as the square."""
    from metagen.fe.nonlinear import _parabola

    line = [
        SimpleNamespace(dz=0.6 * s, theta=0.4 * s, q=np.array([s, -2 * s])) for s in (-2, -1, 0)
    ]
    t, q, dz, theta = _parabola(line, 0.5, 2.0)
    assert np.allclose(t, [0.6, 0.8]) and np.allclose(q, [0.5, -1.0])
    assert (dz, theta) == (pytest.approx(0.3), pytest.approx(0.2))

    def errors(h):
        a = (-2 * h, -h, 0.0)
        arc = [
            SimpleNamespace(dz=math.sin(x), theta=(1 - math.cos(x)) / 2, q=np.array([x])) for x in a
        ]
        t, q, dz, theta = _parabola(arc, h, 2.0)
        at = float(q[0])  # the angle it extrapolates to: the path's point there is exact
        return (
            math.hypot(dz - math.sin(at), 2 * theta - (1 - math.cos(at))),
            math.hypot(t[0] - math.cos(at), t[1] - math.sin(at)),
        )

    (e1, d1), (e2, d2) = errors(0.1), errors(0.05)
    assert e1 < 1e-3 and 6 < e1 / e2 < 10
    assert d1 < 1e-2 and d1 / d2 > 3.5


def _held(pr, t):
    """The column held on its straight path: its displacement mirror-symmetric about the
    mid-plane x = t / 2, by ties."""
    X = pr.plates.nodes
    key = {tuple(np.round(p, 9)): i for i, p in enumerate(X)}
    ties = []
    for i, p in enumerate(X):
        j = key[tuple(np.round([t - p[0], p[1], p[2]], 9))]
        if j == i:
            ties.append((i, i, np.eye(3)[:, 1:]))  # on the mid-plane: no u_x
        elif p[0] > t / 2:
            ties.append((i, j, np.diag([-1.0, 1.0, 1.0])))
    return Problem(pr.hyper, free_map(pr.hyper.asm.ndof, pr.plates.dofs(), ties), pr.plates, pr.top)


def test_the_tangents_inertia_turns_negative_at_eulers_load():
    """A perfect column held on its straight path (its displacement mirror-symmetric about
    the mid-plane, by ties) is stable below Euler's strain and not above: the factor's
    inertia of the unconstrained tangent goes from no negative eigenvalue to one."""
    pr, t, w, L = _column(0.0)
    I, A = w * t**3 / 12, w * t
    eps_cr = 4 * math.pi**2 * I / (A * L**2)
    held = _held(pr, t)
    negatives = {}
    for f in (0.9, 1.1):
        states, _ = follow(
            held,
            [f * eps_cr * L],
            lambda prev, c: held.solve(c, 0.0, prev),
            held.rest(),
            first=0.3 * eps_cr * L,
            largest=0.3 * eps_cr * L,
        )
        st = states[-1]
        K = pr.T.T @ pr.hyper.tangent(st.u) @ pr.T
        negatives[f] = factor(K).negative
    assert negatives == {0.9: 0, 1.1: 1}


def test_a_state_that_takes_its_last_iterates_factor_has_its_own_inertia():
    """The factor of the last fresh Newton iterate, where its residual was below REUSE_BELOW,
    is the converged state's (one assembly and factorisation fewer a step): along the
    elastica, through its buckling and on past it, every state's inertia is the one its own
    tangent has, and states took it that way."""
    from metagen.fe.nonlinear import REUSE_BELOW

    pr, t, w, L = _column(0.005)
    states, _ = follow(
        pr,
        [0.02 * L],
        lambda prev, c: pr.solve(c, 0.0, prev),
        pr.rest(),
        first=0.001 * L,
        largest=0.004 * L,
    )
    assert pr.stats.get("reused", 0) >= 2 and 0.0 < REUSE_BELOW < 1e-2
    own = [factor(pr.reduced_tangent(pr.hyper.tangent(s.u), s.dz, 0.0, None)).negative
           for s in states[1:]]  # fmt: skip
    assert [s.negative_eigenvalues for s in states[1:]] == own
    assert max(s.residual for s in states) < 1e-5


def test_a_stale_direction_that_climbs_the_energy_is_refused_and_the_tangent_refreshed():
    """Modified Newton steps along an older factor's direction. Where that direction climbs
    the energy at every step the line search tries, down to the shortest (1/32), it is not
    taken: the tangent is refreshed at the same point. (Taking the shortest step anyway had
    doubled the residual, in 50 of the 493 iterations of the paper's coarse torque-free
    path.) Given a state whose factor is of -K, whose every direction climbs (and no
    tangent, so that the step starts from the state itself), the next step's first
    iteration taken is a fresh one, and the step converges. Far below Euler's strain."""
    from dataclasses import replace

    pr, t, w, L = _column(0.005)
    st = pr.solve(0.0002 * L, 0.0, pr.rest())
    K = pr.reduced_tangent(pr.hyper.tangent(st.u), st.dz, 0.0, None)
    climbing = replace(st, factor=factor(-K), tangent=None)
    pr.trace = []
    nxt = pr.solve(0.0004 * L, 0.0, climbing)
    dz, _res, fresh, _step = pr.trace[0]
    assert fresh and dz == 0.0004 * L
    assert nxt.residual < 1e-5 and nxt.refreshes >= 1


def test_a_stale_step_that_raised_the_residual_is_taken_back():
    """A modified-Newton step that lowers the energy can still raise the residual: past the
    onset an older factor's direction runs along the stiff modes (on the paper's coarse
    path the first stale step of a strain step took the residual from 1 to 3-30). Such a
    step is taken back and the tangent refreshed where it started. The stale factor here
    is the state's own tangent's plus a push along its stiffest mode, sized so that the
    full step still lowers the energy but leaves a residual larger than the start's: the
    next iteration is a fresh one at the start's residual, and the step converges."""
    from dataclasses import replace

    from scipy.sparse.linalg import eigsh

    pr, t, w, L = _column(0.005)
    st = pr.solve(0.0002 * L, 0.0, pr.rest())
    K = pr.reduced_tangent(pr.hyper.tangent(st.u), st.dz, 0.0, None)
    own, dz = factor(K), 0.0004 * L
    r = pr.T.T @ pr.hyper.force(pr.displacement(st.q, dz, 0.0))
    lam, V = eigsh(K, k=1, which="LA")
    v = V[:, 0] - (V[:, 0] @ r) / (r @ r) * r
    v /= np.linalg.norm(v)
    # the push a along v raises the residual past |r| where a lam > |r|, and leaves the
    # energy lower where a^2 lam < r . K^-1 r: between the two bounds
    a = math.sqrt(np.linalg.norm(r) / lam[0] * math.sqrt(r @ own.solve(r) / lam[0]))

    class Pushed:
        negative = 0

        def solve(self, b):
            return own.solve(b) - a * v

    pr.trace = []
    nxt = pr.solve(dz, 0.0, replace(st, factor=Pushed(), tangent=None))
    (_d0, r0, fresh0, step0), (_d1, r1, fresh1, _s1) = pr.trace[:2]
    assert (fresh0, step0) == (False, 1.0)  # the stale step was taken whole
    assert fresh1 and r1 == r0 and pr.stats["undone"] == 1
    assert nxt.residual < 1e-5


def test_an_arc_corrector_that_crawls_hands_its_step_back_at_once(monkeypatch):
    """Fresh tangents whose directions the line search cuts to its shortest step, a 1-2 %
    residual an iteration, have never finished an arc step of the paper's coarse path: all
    four such tries ran ten fresh tangents into the iteration limit. After CRAWL of them in a
    row the step is handed back to be cut, saying so. Here no trial point ever lowers the
    residual's norm (each is scored at 1e300), so every iteration is a fresh one taken at
    1/32 of its step; the old loop ran them to the limit."""
    from metagen.fe.nonlinear import CRAWL, MAX_ITER

    pr0, t, w, L = _column(0.005)
    X = pr0.plates.nodes
    bottom = np.flatnonzero(np.isclose(X[:, 2], 0.0))
    pl = Plates(X, ((pr0.top, -1.0, 1.0), (bottom, 0.0, 0.0)))
    pr = Problem(pr0.hyper, free_map(pr0.hyper.asm.ndof, pl.dofs()), pl, pr0.top, True)
    before = pr.solve(0.0002 * L, 0.0, pr.rest())
    prev = pr.solve(0.0004 * L, before.theta, before)
    prev.before = before
    monkeypatch.setattr(pr, "_residual", lambda q, dz, theta: 1e300)
    pr.trace = []
    with pytest.raises(FESolveError, match="fresh tangents in a row") as err:
        pr.solve_arc(prev, before, 0.0002 * L, 1.0)
    # the first iteration, on prev's factor, is refused (a stale direction that never
    # descends); then CRAWL fresh ones
    assert err.value.iterations == CRAWL + 1 < MAX_ITER
    assert [(fresh, step) for _dz, _r, fresh, step in pr.trace] == [(True, 1 / 32)] * CRAWL


def test_the_tangent_summed_straight_into_csr_is_the_block_sum():
    """The hyperelastic tangent's element matrices go straight into the dof-level CSR
    values; the same matrices through the block pattern (the linear tier's path) give the
    same matrix to round-off, with the same pattern, sorted."""
    m, h = _cube(3)
    a = h.asm
    rng = np.random.default_rng(4)
    E = len(a.tets)
    M = rng.standard_normal((E, 10, 3, 10, 3))
    chunks = [slice(0, E // 3), slice(E // 3, E)]
    K = a._csr((sl, M[sl]) for sl in chunks)
    B = a._blocks((sl, np.ascontiguousarray(M[sl].transpose(0, 1, 3, 2, 4))) for sl in chunks)
    assert K.has_sorted_indices and np.array_equal(K.indptr, B.indptr)
    assert np.array_equal(K.indices, B.indices)
    assert np.abs(K.data - B.data).max() <= 1e-13 * np.abs(B.data).max()


def test_the_positive_definite_factor_solves_without_refinement_and_refuses_an_indefinite():
    """The linear tier's K_ff is SPD: PARDISO's Cholesky. Its solves run no refinement step
    (iparm[6]: the steps taken; two on every solve was pypardiso's default and tripled a
    solve's time) and still solve to round-off; an indefinite matrix is refused."""
    pytest.importorskip("pypardiso")
    n = PARDISO_FROM + 1
    lap = sp.diags([-np.ones(n - 1), 2.0 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1], format="csr")
    f = factor(lap + 0.01 * sp.eye(n, format="csr"), spd=True)
    assert f.kind == "PARDISO" and f.negative == 0
    b = np.random.default_rng(1).standard_normal(n)
    x = f.solve(b)
    assert np.linalg.norm(lap @ x + 0.01 * x - b) < 1e-12 * np.linalg.norm(b)
    assert f._an.iparm[6] == 0
    with pytest.raises(FESolveError, match="could not factor"):
        factor(lap - 0.5 * sp.eye(n, format="csr"), spd=True)


def test_mkl_threads_holds_the_calling_thread_to_its_count_and_gives_the_old_one_back():
    """The calibration's two mesh levels run side by side on one MKL thread each: inside the
    block MKL (PARDISO with it) sees that count, after it the process's own again, also when
    the block raises; and a factor made inside still solves."""
    pytest.importorskip("pypardiso")
    from metagen.fe.factor import _mkl_runtime, mkl_threads

    lib = _mkl_runtime()
    before = lib.MKL_Get_Max_Threads()
    lib.MKL_Set_Num_Threads(2)  # the tests' workers run one: give it something to restore
    try:
        with pytest.raises(RuntimeError), mkl_threads(1):
            assert lib.MKL_Get_Max_Threads() == 1
            raise RuntimeError
        assert lib.MKL_Get_Max_Threads() == 2
        n = PARDISO_FROM + 1
        A = sp.diags([-np.ones(n - 1), 2.1 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1])
        A = A.tocsr()
        b = np.ones(n)
        with mkl_threads(1):
            x = factor(A, spd=True).solve(b)
        assert np.linalg.norm(A @ x - b) < 1e-12 * np.linalg.norm(b)
    finally:
        lib.MKL_Set_Num_Threads(before)


_THREADS_CHANGE = """
import numpy as np, scipy.sparse as sp
from metagen.fe.factor import Patterns, factor, mkl_threads_here
m = 15  # a 3D Laplacian, shifted to be indefinite: PARDISO parallelises its analysis
D = sp.diags([-np.ones(m - 1), 2 * np.ones(m), -np.ones(m - 1)], [-1, 0, 1])
I = sp.identity(m)
A = (sp.kron(sp.kron(D, I), I) + sp.kron(sp.kron(I, D), I) + sp.kron(sp.kron(I, I), D)
     - 0.3 * sp.identity(m**3)).tocsr()
b = np.ones(m**3)
patterns = Patterns()
first = factor(A, patterns)
shared = patterns.analysis(sp.triu(A, format="csr"))
# down, back up (0: the process's two), the same two again, down: a new count, a new analysis
for n, new in ((1, True), (0, True), (2, False), (1, True)):
    mkl_threads_here(n)
    f = factor(A, patterns)
    assert (patterns.analysis(sp.triu(A, format="csr")) is not shared) == new
    shared = patterns.analysis(sp.triu(A, format="csr"))
    for g in (f, first):  # a factor made at another count still solves
        assert np.linalg.norm(A @ g.solve(b) - b) < 1e-9 * np.linalg.norm(b)
    assert f.negative == first.negative > 0
print("ok")
"""


def test_a_thread_count_changed_mid_path_gets_its_own_analysis():
    """A path run beside another process factors on one MKL thread and, once alone, on two;
    PARDISO's analysis fixes the count it runs on, and factoring on fewer threads than it
    was made for killed the process (a segmentation fault, on this very script before the
    analysis was keyed by the count). Run in a child process so such a crash is a failure
    and not a lost worker."""
    pytest.importorskip("pypardiso")
    env = {**os.environ, "MKL_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"}
    res = subprocess.run(
        [sys.executable, "-c", _THREADS_CHANGE],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0 and res.stdout.strip() == "ok", (res.returncode, res.stderr[-2000:])


def test_factors_sharing_one_analysis_each_solve_their_own_matrix_and_count_its_inertia():
    """PARDISO's analysis is kept per pattern and shared by every factor of it, up to its
    slots and beyond (a factor past the last slot analyses on its own): each factor alive
    at once still solves its own matrix and counts its own negative eigenvalues. The
    matrices: tridiag(-1, 2, -1) - s, whose eigenvalues 2 - 2 cos(k pi / (n + 1)) - s are
    known, so is the inertia."""
    pytest.importorskip("pypardiso")
    n = PARDISO_FROM + 1
    lam = 2.0 - 2.0 * np.cos(np.arange(1, n + 1) * np.pi / (n + 1))
    lap = sp.diags([-np.ones(n - 1), 2.0 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1], format="csr")
    patterns = Patterns()
    shifts = [0.0137 * (i + 1) for i in range(Analysis.SLOTS + 3)]
    factors = [factor(lap - s * sp.eye(n, format="csr"), patterns) for s in shifts]
    assert {f.kind for f in factors} == {"PARDISO"}
    b = np.random.default_rng(0).standard_normal(n)
    for s, f in zip(shifts, factors, strict=True):
        assert f.negative == int(np.sum(lam < s))
        x = f.solve(b)
        assert np.linalg.norm((lap @ x - s * x) - b) < 1e-8 * np.linalg.norm(b)
    # the slots come back as the factors go: a new factor of the pattern uses the shared one
    shared = patterns.analysis(sp.triu(lap, format="csr"))
    assert shared.free_slots == 0
    del factors, f
    assert shared.free_slots == Analysis.SLOTS


def _point(c):
    return SimpleNamespace(
        control=c,
        iterations=3,
        residual=1e-7,
        negative_eigenvalues=0,
        passed_negative=0,
        refreshes=1,
        before=None,
        drop_tangent=lambda: None,
    )


def test_a_failed_step_is_handed_on_where_the_caller_asks_and_cut_where_not():
    """follow's on_failure: True ends the path at the failed try (recorded with the solver's
    own iteration count and "handed on"), False lets the step be cut as before."""

    def state_at(prev, c):
        if c > 0.25:
            err = FESolveError(f"no equilibrium at {c}")
            err.residual, err.iterations = 0.3, 5
            raise err
        return _point(c)

    seen = []
    states, steps = follow(
        None,
        [1.0],
        state_at,
        _point(0.0),
        first=0.1,
        largest=0.1,
        on_failure=lambda sts, exc: seen.append((len(sts), str(exc))) or True,
    )
    assert [round(s.control, 9) for s in states] == [0.0, 0.1, 0.2]
    assert seen == [(3, "no equilibrium at 0.30000000000000004")]
    assert not steps[-1].converged and steps[-1].iterations == 5
    assert "handed on" in steps[-1].note and steps[-1].residual == 0.3
    # without the hand-off the step is cut until the path gives up, each try recorded
    with pytest.raises(FESolveError, match="the path stopped at 0.2"):
        follow(None, [1.0], state_at, _point(0.0), first=0.1, largest=0.1)


class _FakePath:
    """A torque-free path for the rheometer's past-the-onset loop (fe.rheometer._arc): an arc
    step moves the gap by half its length and the twist by its length; strain control at a
    fixed gap converges where ``strain_ok`` says (else it fails as Newton would)."""

    def __init__(self, strain_ok, arc_refreshes=1, strain_refreshes=1):
        self.strain_ok, self.calls, self.arc_refreshes = strain_ok, [], arc_refreshes
        self.strain_refreshes = strain_refreshes

    @staticmethod
    def state(dz, theta, before=None, refreshes=1):
        return SimpleNamespace(
            dz=dz,
            theta=theta,
            refreshes=refreshes,
            iterations=3,
            residual=1e-7,
            negative_eigenvalues=0,
            passed_negative=0,
            before=before,
            control=0.0,
            drop_tangent=lambda: None,
        )

    def solve_arc(self, prev, before, ds, w):
        self.calls.append("arc")
        return self.state(prev.dz + 0.5 * ds, prev.theta + ds / w, prev, self.arc_refreshes)

    def solve(self, dz, theta, prev, patience=None, watch_iterates=True):
        assert not watch_iterates  # past the onset the iterates' inertia is not the path's
        self.calls.append("strain")
        if not self.strain_ok(dz):
            err = FESolveError(f"Newton did not converge at dz = {dz}")
            err.residual, err.iterations = 1e-3, 9
            raise err
        return self.state(dz, prev.theta + 0.1, prev, self.strain_refreshes)


def _past_onset(path, delta_max=1.0, largest=0.1):
    from metagen.fe.rheometer import _arc

    before = path.state(0.0, 0.0)
    prev = path.state(0.01, 0.02, before)
    steps, seen = [], []
    s = SimpleNamespace(delta_max=delta_max, largest_step=largest)
    _arc(path, before, prev, 1.0, 1.0, s, steps, lambda d, st: seen.append(d), lambda: False)
    return steps, seen


def test_past_the_onset_strain_control_takes_the_path_back_where_it_converges():
    """After an easy arc step the next is tried at a fixed gap; where that converges, strain
    control goes on (its step grown by GROW to the largest), says so once in the steps,
    and lands on delta_max exactly."""
    from metagen.fe.nonlinear import GROW

    path = _FakePath(lambda dz: True)
    steps, seen = _past_onset(path)
    assert path.calls[0] == "arc" and set(path.calls[1:]) == {"strain"}
    assert seen[-1] == pytest.approx(1.0, abs=1e-12) and all(s.converged for s in steps)
    gaps = np.diff(seen)
    assert gaps[1] == pytest.approx(min(GROW * gaps[0], 0.1))  # grown after an easy step
    assert max(gaps) <= 0.1 + 1e-12
    notes = [s.note for s in steps if "strain control takes the path back" in s.note]
    assert len(notes) == 1 and "takes the path back" in steps[1].note


def test_past_the_onset_a_strain_step_grows_after_up_to_four_fresh_tangents():
    """Past the onset a strain step takes 3-5 fresh tangents whatever its length, so one of
    up to STRAIN_EASY grows the next by GROW; one of more keeps its length."""
    from metagen.fe.nonlinear import GROW
    from metagen.fe.rheometer import STRAIN_EASY

    def gaps(refreshes):
        path = _FakePath(lambda dz: True, strain_refreshes=refreshes)
        _steps, seen = _past_onset(path, delta_max=0.2, largest=0.1)
        return np.diff(seen)

    grown, kept = gaps(STRAIN_EASY), gaps(STRAIN_EASY + 1)
    assert grown[2] == pytest.approx(GROW * grown[1]) and STRAIN_EASY == 4
    assert kept[2] == pytest.approx(kept[1])


@pytest.mark.parametrize("arc_refreshes", [1, 4], ids=["easy-arc-steps", "hard-arc-steps"])
def test_a_failed_strain_try_hands_its_step_to_arc_length_and_the_next_waits_twice_as_long(
    arc_refreshes,
):
    """Where strain control never converges, each try is recorded as failed ("arc length
    takes the step") and the tries come after 1, 2, 4, ... arc steps, hard ones (four fresh
    tangents) counted as easy ones are; the path still reaches delta_max by arc length."""
    path = _FakePath(lambda dz: dz >= 3.0, arc_refreshes)  # (it lands on delta_max by strain)
    steps, seen = _past_onset(path, delta_max=3.0, largest=0.02)
    arcs_before_try, run = [], 0
    for c in path.calls:
        if c == "arc":
            run += 1
        else:
            arcs_before_try.append(run)
            run = 0
    assert arcs_before_try[:4] == [1, 2, 4, 8]
    failed = [s for s in steps if not s.converged]
    assert len(failed) == len(arcs_before_try) - 1  # the last: the landing on delta_max
    assert all("arc length takes the step" in s.note for s in failed)
    assert seen[-1] == pytest.approx(3.0, abs=1e-12)


def test_past_the_onset_the_loop_follows_the_elastica_by_both_methods():
    """The rheometer's loop past the onset on the torque-free imperfect column: arc length
    first, then strain control where it converges, to 1.2 % of L. Every state it reports is
    converged, the last on delta_max exactly, with the elastica's force within 2 %, and no
    stability is said lost (the states' inertia stays that of a minimum)."""
    from metagen.fe.rheometer import _arc

    pr0, t, w, L = _column(0.005)
    X = pr0.plates.nodes
    bottom = np.flatnonzero(np.isclose(X[:, 2], 0.0))
    pl = Plates(X, ((pr0.top, -1.0, 1.0), (bottom, 0.0, 0.0)))
    pr = Problem(pr0.hyper, free_map(pr0.hyper.asm.ndof, pl.dofs()), pl, pr0.top, True)
    states, _ = follow(
        pr,
        [0.007 * L],
        lambda prev, c: pr.solve(c, prev.theta, prev),
        pr.rest(),
        first=0.002 * L,
        largest=0.004 * L,
    )
    steps, seen = [], []
    s = SimpleNamespace(delta_max=0.012, largest_step=0.002)
    _arc(pr, states[-2], states[-1], 1.0, L, s, steps, lambda d, st: seen.append(st), lambda: False)
    assert any("strain control takes the path back" in x.note for x in steps)
    assert all(x.residual < 1e-5 for x in steps if x.converged)
    assert not any("lost" in x.note for x in steps)
    last = seen[-1]
    assert last.dz == pytest.approx(0.012 * L, abs=1e-12) and last.negative_eigenvalues == 0
    E, I, A = RESIN.youngs, w * t**3 / 12, w * t
    bend = last.dz - last.force_z * L / (E * A)
    m = brentq(lambda m: 2 * (1 - ellipe(m) / ellipk(m)) - bend / L, 1e-12, 0.99)
    assert last.force_z == pytest.approx(16 * ellipk(m) ** 2 * E * I / L**2, rel=0.02)


def test_once_strain_control_has_converged_a_later_failure_waits_as_after_the_first():
    """The wait doubles only while strain control keeps failing: it fails below a gap of
    0.06 (tries after 1, 2 and 4 easy arc steps), converges from there, and fails again
    where the gap crosses 0.3-0.33, where the next try waits 2 arc steps again, not 8."""
    path = _FakePath(lambda dz: dz > 0.06 and not 0.3 < dz < 0.33)
    _past_onset(path, delta_max=1.0, largest=0.02)
    runs, run = [], 0
    for c in path.calls:
        if c == "arc":
            run += 1
        elif run:
            runs.append(run)
            run = 0
    assert runs[:4] == [1, 2, 4, 2]
