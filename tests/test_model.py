"""The model against the paper's numbers and against the mathematics."""

import math
from dataclasses import replace

import numpy as np
import pytest

from metagen.design import Design
from metagen.errors import ParameterError
from metagen.model import METHODS, ModelParams, chain, params_from_design, predict, solve
from metagen.model import experiments as X
from metagen.model.equilibrium import energy, newton
from metagen.model.state import Loading


@pytest.fixture(scope="module")
def p():
    return ModelParams()


@pytest.fixture(scope="module")
def pred(p):
    return predict(p)


def test_paper_constants_come_from_the_paper_design():
    q = params_from_design(Design())
    assert (q.n, q.l, q.k, q.kb, q.alpha, q.youngs) == (8, 4, 1331.0, 8.4e-4, 0.54, 3.63e6)
    assert q.r == pytest.approx(4.7e-3) and q.a0 == pytest.approx(10.025e-3)
    assert q.source["extrapolation"] == []
    assert params_from_design(Design(layers=6)).l == 6


def test_onsets_and_their_formulas(p, pred):
    assert pred.delta_b == pytest.approx(0.0127, abs=3e-4)  # paper: 0.012
    assert pred.delta_b * (1 - pred.delta_b) == pytest.approx(2 * p.kb / (p.k * p.a0**2), rel=1e-12)
    assert pred.delta_b_formula == pytest.approx(0.01256, abs=1e-5)
    assert pred.delta_c == pytest.approx(0.13, abs=0.005)  # paper: 0.13
    # the paper's delta_c formula overestimates the model's onset by a few thousandths
    assert 0.001 < pred.delta_c_formula - pred.delta_c < 0.005
    assert pred.twist_coefficient_formula == pytest.approx(5.67, abs=0.01)  # paper: 5.7
    assert pred.twist_coefficient == pytest.approx(5.7, abs=0.25)


def test_compression_regimes(p, pred):
    st = pred.stiffness
    assert st["pre_buckling"] == pytest.approx(0.095, rel=0.03)  # paper: 0.095 Y
    assert 0 < st["buckling"] < 0.01 * st["pre_buckling"]  # a near-flat plateau
    assert 0.03 < st["self_contact"] < 0.15  # stiff again (paper: 0.06 Y)


def test_series_springs_before_buckling(p):
    d = np.array([0.0, 0.004, 0.008, 0.012])
    comp = X.compression(p, d, clamped=True)
    assert np.allclose(comp.F, p.n * p.k * p.a0 * d, rtol=1e-12, atol=1e-15)
    assert np.all(comp.theta == 0.0)


def test_clamped_equals_torsion_free_for_even_l_only(p):
    d = np.linspace(0.02, 0.2, 10)
    free = X.compression(p, d, clamped=False)
    clamped = X.compression(p, d, clamped=True)
    assert np.allclose(free.F, clamped.F, rtol=1e-10)
    assert np.all(np.abs(clamped.gamma) < 1e-12) and np.all(np.abs(free.gamma) > 0.1)
    odd = replace(p, l=3)
    f3 = X.compression(odd, d, clamped=False).F
    c3 = X.compression(odd, d, clamped=True).F
    assert np.abs(c3 - f3).max() > 1e-3  # no balanced +- pairing with three beams


def test_chain_closed_form_agrees_with_newton(p):
    d = np.linspace(0.02, 0.24, 12)
    th, e, P = chain.uniform_state(p, d, np.tile([1.0, 1.0, -1.0, -1.0], (len(d), 1)))
    st = newton(p, Loading.gap(p, d, 0.0), th + 1e-3, e, P)
    assert st.converged.all() and st.stable.all()
    assert np.allclose(st.theta, th, atol=1e-10)
    assert np.allclose(st.P, P, rtol=1e-10)


def test_square_root_law_near_the_onset(p):
    db = chain.delta_b(p)
    for eps in (1e-6, 1e-5):
        comp = X.compression(p, [db + eps], clamped=False)
        ratio = abs(comp.phi[0]) / math.sqrt(eps)
        assert ratio == pytest.approx(chain.twist_coefficient_formula(p), rel=0.01)


@pytest.mark.parametrize("method", ["newton", "lbfgs", "nelder-mead"])
def test_independent_methods_agree_on_the_same_states(p, method):
    d = np.array([0.05, 0.16, 0.2])  # away from the contact kink, where states snap
    ld = Loading.gap(p, d, 0.003)
    ref = solve(p, ld, method="chain")
    start = solve(p, Loading.gap(p, d, 0.0), method="chain")
    other = solve(p, ld, method=method, start=start)
    assert other.converged.all() and ref.stable.all()
    assert np.allclose(other.energy, ref.energy, rtol=1e-9)
    assert np.allclose(other.P, ref.P, rtol=1e-6)
    # the shear force is tiny on the plateau: compare it to the axial force's scale (N);
    # Nelder-Mead resolves the tilts to ~1e-8 rad only
    atol = 1e-6 * ref.P.max() * (100 if method == "nelder-mead" else 1)
    assert np.allclose(other.S, ref.S, rtol=1e-6, atol=atol)


def test_forces_are_derivatives_of_the_energy(p):
    d, g, h = np.array([0.005, 0.05, 0.14]), 0.003, 1e-6
    st = solve(p, Loading.gap(p, d, g))

    def E(dd, gg):
        s = newton(p, Loading.gap(p, dd, gg), st.theta, st.e, st.P, st.S)
        assert s.converged.all()
        return energy(p, s.theta, s.e)

    dEdd = (E(d + h, g) - E(d - h, g)) / (2 * h)
    dEdg = (E(d, g + h) - E(d, g - h)) / (2 * h)
    assert np.allclose(st.P, dEdd / p.h0, rtol=1e-6)  # H = h0 (1 - delta)
    assert np.allclose(st.S, dEdg / p.h0, rtol=1e-5)  # X = h0 gamma


def test_moduli_follow_the_paper(p, pred):
    d, gn, gs = pred.deltas, pred.G_n_over_Y, pred.G_s_over_Y
    pre, buck = d < pred.delta_b, (d > pred.delta_b + 0.003) & (d < pred.delta_c - 0.025)
    assert np.all(gn[pre] < -0.01)  # negative Poynting before buckling
    assert np.all(np.abs(gn[buck]) < 0.005)  # ~0 while buckling
    peak = pred.peak
    assert abs(peak["delta"] - pred.delta_c) < 0.01 and peak["G_n_over_Y"] > 0.1
    after = d > peak["delta"] + 0.05
    assert np.all(gn[after] < 0.5 * peak["G_n_over_Y"])  # decays past the peak
    assert np.all(np.abs(gs[buck]) < 1e-3)  # G_s ~ 0 while buckling
    assert gs[d > pred.delta_c + 0.02].min() > 20 * np.abs(gs[buck]).max()  # steep at contact
    signs = [r["G_n_sign"] for r in pred.regimes]
    assert signs[:3] == ["-", "0", "+"]
    assert pred.all_converged


def test_exact_limits_before_buckling(p, pred):
    pre = pred.deltas < pred.delta_b
    assert np.allclose(pred.G_n_limit[pre], pred.G_n_over_Y[pre], rtol=0.01)
    # G_s stiffens over the 0.2 rad window (by ~7e-5 Y): the limit is what a tiny window gives
    tiny = X.fixed_gap_torsion(p, pred.deltas[pre], X.phi_grid(0.002, 5))
    assert np.allclose(tiny.G_n_over_Y, pred.G_n_limit[pre], rtol=1e-3)
    assert np.allclose(tiny.G_s_over_Y, pred.G_s_limit[pre], rtol=1e-3)


def test_fixed_load_and_fixed_gap_coincide_away_from_the_transition(p):
    d = np.array([0.005, 0.05, 0.2])
    comp = X.compression(p, np.linspace(0, 0.35, 701), clamped=True)
    forces = np.interp(d, comp.delta, comp.F)
    load = X.fixed_load_torsion(p, forces)
    gap = X.fixed_gap_torsion(p, load["delta"])
    assert load["converged"].all()
    assert np.allclose(load["G_n_over_Y"], gap.G_n_over_Y, rtol=0.05, atol=2e-4)


def test_large_torsion_peaks_without_a_snap(p):
    big = X.large_torsion(p, 0.13, phi_max=3.0, steps=100)
    phi, F = big["phi"], big["F"]
    q = len(phi) // 4
    loading = np.r_[0 : q + 1, 2 * q : 3 * q + 1]
    peaks = [i for i in loading[1:-1] if F[i] > F[i - 1] and F[i] >= F[i + 1]]
    assert len(peaks) == 4  # l = 4: one normal-force peak per beam that flips
    flips = phi[big["flipped"]]
    assert len(flips) == 8  # two beams pass the vertical each way, loading and unloading
    assert all(min(abs(abs(s) - 0.48), abs(abs(s) - 1.44)) < 0.06 for s in flips)
    # the shear force falls (and turns negative) although nothing snaps: the path is
    # continuous, even where the continued state loses stability (pairs of beams split)
    assert np.min(big["Fs"][: q + 1]) < -0.5
    assert big["path"].snapped.any()
    assert big["jump"].max() < 2.0 * np.median(big["jump"][1:])
    assert big["path"].all_converged and big["path"].stable.all()


# a column without contact arms and with soft hinges (the constants the fitted power laws
# gave a round pore; the FE surrogate gives round pores hinges 30x stiffer, which do not snap)
SOFT_ROUND = {"k": 1824.0, "kb": 1.267e-3, "alpha": 0.0005, "r": 2.82e-3}


def test_a_round_pore_snaps_with_hysteresis():
    circ = params_from_design(Design(a=0.0, b=0.0)).with_overrides(**SOFT_ROUND)
    big = X.large_torsion(circ, 0.13, phi_max=2.0, steps=200)
    phi, jump, snapped = big["phi"], big["jump"], big["snapped"]
    assert jump[snapped].max() > 50 * np.median(jump[1:])  # a jump of the tilts: a snap
    q = len(phi) // 4
    load = phi[[i for i in np.flatnonzero(snapped) if 0 < i <= q]]
    unload = phi[[i for i in np.flatnonzero(snapped) if q < i <= 2 * q]]
    assert unload.min() < load.min() - 0.05  # it snaps back later: hysteresis


def test_global_minimum_is_stable_where_the_continued_state_snaps(p):
    d = np.array([0.13])  # at the contact kink the clamped pairs split under shear
    ld = Loading.gap(p, d, 0.004)
    start = solve(p, Loading.gap(p, d, 0.0))
    continued = solve(p, ld, method="newton", start=start)
    assert continued.converged.all() and not continued.stable.any()
    best = solve(p, ld)
    assert best.stable.all() and best.energy[0] < continued.energy[0]


def test_newton_from_the_symmetric_state_stays_on_the_saddle(p):
    d = np.array([chain.delta_b(p) + 1e-6, 0.05])
    ld = Loading.gap(p, d, 0.0)
    naive = solve(p, ld, method="newton")  # started straight, it stays straight
    assert naive.converged.all() and np.all(naive.theta == 0.0)
    assert np.all(naive.min_eig < 0)  # and says it is unstable
    best = solve(p, ld, method="chain")
    assert best.stable.all() and np.all(np.abs(best.theta) > 0)
    assert np.all(best.energy < naive.energy)


@pytest.mark.parametrize(
    "kw,name",
    [
        (dict(k=-1.0), "k"),
        (dict(kb=float("nan")), "kb"),
        (dict(alpha=0.0), "alpha"),
        (dict(alpha=math.pi / 4), "alpha"),
        (dict(youngs=0.0), "youngs"),
        (dict(k="1"), "k"),
    ],
)
def test_bad_model_constants(kw, name):
    with pytest.raises(ParameterError) as err:
        ModelParams(**kw)
    assert err.value.name == name


@pytest.mark.parametrize("deltas", [[1.0], [-0.1], [float("nan")], []])
def test_bad_deltas(p, deltas):
    with pytest.raises(ParameterError):
        predict(p, deltas)


def test_methods_are_named():
    assert set(METHODS) == {"chain", "newton", "lbfgs", "nelder-mead"}


def test_mapping_moves_the_onsets_sensibly():
    base = params_from_design(Design())
    thin = params_from_design(Design(c=4.9))  # bigger pores: thinner beams
    assert thin.k < base.k and thin.kb < base.kb
    assert chain.delta_b(thin) < chain.delta_b(base)
    assert thin.source["extrapolation"] == []  # among the FE data
    wide = params_from_design(Design(r_outer=14.0)).source["extrapolation"]
    assert wide == ["r_outer = 14 (the FE data has the paper's 12.5)"]
    circ = params_from_design(Design(a=0.0, b=0.0))
    assert circ.theta_c > base.theta_c  # a round pore closes later (here: never)


def test_the_model_refuses_columns_it_cannot_solve_in_bounded_time():
    with pytest.raises(ParameterError) as err:
        ModelParams(l=201)
    assert err.value.name == "layers"
    tall = predict(replace(ModelParams(), l=20), [0.05, 0.13])  # beyond 12 beams: few seeds
    assert tall.all_converged
