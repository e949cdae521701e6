"""Tests that sit exactly where numerical methods fail, and pin what each method does there.

A regression in any of them shows as a changed behaviour at the hard spot: the bifurcation at
delta_b, the contact kink at theta_c, the snaps of large torsion, extreme constants, and
degenerate geometry. Where a method fails, it must say so (converged False or an unstable
min_eig), never return a silently wrong number.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from metagen.design import FORM2_ELASTIC, TOUCH_GAP_MM, Design, check_fits
from metagen.errors import ParameterError
from metagen.model import ModelParams, chain, predict, solve
from metagen.model import experiments as X
from metagen.model.equilibrium import energy, newton
from metagen.model.predict import screen
from metagen.model.state import Loading
from metagen.part.carve import build_part

P = ModelParams()


# --------------------------------------------------------------------- the bifurcation
@pytest.mark.parametrize("method", ["newton", "lbfgs"])
@pytest.mark.parametrize("past", [1e-6, 1e-4])
def test_at_the_bifurcation_a_gradient_method_stays_on_the_saddle(method, past):
    d = np.array([chain.delta_b(P) + past])
    ld = Loading.gap(P, d, 0.0)
    stuck = solve(P, ld, method=method)  # started straight, as a user would
    assert np.all(stuck.theta == 0.0)
    assert stuck.min_eig[0] < 0  # it reports the negative curvature...
    # ...which 1e-6 past the onset is within the marginal floor (-1e-5 k a0^2), 1e-4 past not
    assert stuck.stable[0] == (past < 1e-5)
    best = solve(P, ld)
    assert best.stable[0] and np.abs(best.theta).min() > 0
    # the default compares energies: the buckled state is lower, by what the onset allows
    assert best.energy[0] < stuck.energy[0]


def test_the_onset_itself_is_continuous():
    db = chain.delta_b(P)
    d = np.array([db - 1e-7, db + 1e-7])
    st = solve(P, Loading.gap(P, d, 0.0))
    assert st.stable.all()
    assert abs(st.P[1] - st.P[0]) < 1e-5 * st.P[0]  # force continuous across delta_b
    assert np.all(st.theta[0] == 0.0) and np.abs(st.theta[1]).max() < 1e-3


# ----------------------------------------------------------------------- the contact kink
def test_at_the_contact_kink_newton_converges_and_forces_are_continuous():
    dc = chain.delta_c(P)
    d = np.array([dc - 1e-9, dc, dc + 1e-9])
    st = solve(P, Loading.gap(P, d, 0.0))
    assert st.converged.all() and st.stable.all()
    assert np.abs(np.abs(st.theta[1]) - P.theta_c).max() < 1e-6
    assert np.ptp(st.P) < 1e-6 * st.P.mean()


def test_across_the_kink_force_is_the_derivative_of_energy():
    dc, h = chain.delta_c(P), 1e-7
    for d0 in (dc - 3e-7, dc + 3e-7):
        st = solve(P, Loading.gap(P, [d0], 0.0))
        E = [
            energy(
                P,
                *(lambda s: (s.theta, s.e))(
                    newton(P, Loading.gap(P, [d0 + s], 0.0), st.theta, st.e, st.P, st.S)
                ),
            )[0]
            for s in (-h, h)
        ]
        assert st.P[0] == pytest.approx((E[1] - E[0]) / (2 * h) / P.h0, rel=1e-5)


# ------------------------------------------------------------------ snaps of large torsion
def test_losses_of_stability_land_on_a_stable_branch_and_flips_are_reversible():
    big = X.large_torsion(P, 0.13, phi_max=2.0, steps=200)
    path, phi = big["path"], big["phi"]
    assert path.all_converged and path.stable.all()
    q = len(phi) // 4
    flips = np.flatnonzero(big["flipped"])
    load = phi[[i for i in flips if i <= q]]
    unload = phi[[i for i in flips if q < i <= 2 * q]]
    assert len(load) == 2 and len(unload) == 2
    # the model's finding: the beams pass the vertical at the same torsion both ways
    step = phi[1] - phi[0]
    assert np.abs(np.sort(load) - np.sort(unload)).max() <= 2 * step + 1e-12
    # where stability was lost, Newton continued from the state before lands on an
    # unstable state, and the state the path took instead is stable and no higher
    for i in np.flatnonzero(big["snapped"])[:3]:
        ld = Loading.gap(P, [0.13], phi[i] * P.mean_radius / P.h0)
        before = newton(
            P, Loading.gap(P, [0.13], phi[i - 1] * P.mean_radius / P.h0), path.theta[i - 1]
        )
        cont = newton(P, ld, before.theta, before.e, before.P, before.S)
        taken = newton(P, ld, path.theta[i])
        assert taken.stable[0] and np.allclose(taken.theta, path.theta[i], atol=1e-9)
        assert not cont.stable[0]
        if cont.converged[0]:
            assert taken.energy[0] <= cont.energy[0] + 1e-12


def test_newton_without_release_follows_the_unstable_branch_and_says_so():
    d = np.array([0.13])
    start = solve(P, Loading.gap(P, d, 0.0))
    phi = np.linspace(0.0, 0.6, 31)
    path = X.follow(
        P, [Loading.gap(P, d, f * P.mean_radius / P.h0) for f in phi], start, method="newton"
    )
    assert path.converged.all()
    assert not path.stable.all()  # it crossed the snap without noticing, but reports it


# ------------------------------------------------------------------ extreme constants
@pytest.mark.parametrize(
    "kw",
    [
        dict(kb=1e-12),
        dict(kb=1e-9),
        dict(k=1e9),
        dict(k=1e-2),
        dict(alpha=0.7853),
        dict(alpha=0.01),
    ],
)
def test_extreme_constants_converge_or_say_so(kw):
    p = replace(P, **kw)
    pr = predict(p, np.linspace(0.0, 0.2, 9))
    d = pr.to_dict()
    assert all(math.isfinite(m["G_n_over_Y"]) for m in d["moduli"])
    for m in d["moduli"]:
        assert m["converged"] in (True, False) and math.isfinite(m["residual"])
    if kw.get("kb", 1) < 1e-8:
        assert pr.delta_b < 1e-6  # no bending stiffness: buckling at once


def test_no_buckling_before_half_compression_is_stated():
    p = replace(P, kb=P.k * P.a0**2)  # 2 kb / (k a0^2) = 2 > 1/4
    assert math.isnan(chain.delta_b(p))
    st = solve(p, Loading.gap(p, [0.1], 0.0))
    assert st.stable.all() and np.all(st.theta == 0)


def test_screen_matches_the_full_sweep_on_its_windows():
    for change in ({}, {"b": 0.32}, {"c": 4.5}, {"layers": 8}):
        from metagen.model import params_from_design

        p = params_from_design(replace(Design(), **change))
        fast = screen([p])[0]["regimes"]
        full = predict(p).regimes
        for sign in ("+",):
            f = next(r for r in fast if r["G_n_sign"] == sign)
            s = next(r for r in full if r["G_n_sign"] == sign)
            assert abs(f["from"] - s["from"]) <= 0.01 and abs(f["to"] - s["to"]) <= 0.01


# ---------------------------------------------------------------------- degenerate geometry
def test_ligaments_approaching_zero_build_right_or_refuse():
    c_max = Design()._c_max()
    assert Design(c=c_max * 0.999).ligaments_outer.thinnest >= TOUCH_GAP_MM - 1e-9
    d = Design(c=c_max * 0.999, tolerance=0.02)
    solid = build_part(d)  # the thinnest ligament the design allows still carves right
    assert solid.genus() == d.expected_genus
    with pytest.raises(ParameterError):
        Design(c=c_max * 1.001)


def test_s_of_u_approaching_zero():
    # a = 0.494, b = 0 leave s(u)/c at 0.012, just above the 0.01 floor
    d = Design(a=0.494, b=0.0, c=3.0, tolerance=0.02)
    solid = build_part(d)
    assert solid.genus() == d.expected_genus
    assert abs(solid.volume() - d.volume_exact) <= 0.25 * d.tolerance * solid.surface_area()
    with pytest.raises(ParameterError) as err:
        Design(a=0.4951, b=0.0, c=3.0)
    assert err.value.name == "a, b"


def test_the_tallest_part_the_printer_takes():
    d = Design(layers=15, tolerance=0.05)
    check_fits(d, FORM2_ELASTIC)
    solid = build_part(d)
    assert solid.genus() == d.expected_genus
    lo, hi = solid.bounding_box()[2], solid.bounding_box()[5]
    assert hi - lo == pytest.approx(d.total_height) and hi - lo <= 175


def test_two_hundred_layers_with_the_fit_check_off():
    d = Design(layers=200, tolerance=0.1)
    with pytest.raises(ParameterError):
        check_fits(d, FORM2_ELASTIC)
    solid = build_part(d)  # what --force builds
    assert solid.genus() == 1 + 8 * 202


@pytest.mark.slow
def test_the_paper_part_at_the_tolerance_floor():
    from metagen.design import TOLERANCE_MIN_MM

    d = Design(tolerance=TOLERANCE_MIN_MM)
    solid = build_part(d)
    assert solid.genus() == 49
    assert abs(solid.volume() - d.volume_exact) <= 0.25 * d.tolerance * solid.surface_area()


def test_the_smallest_tolerance():
    from metagen.design import TOLERANCE_MIN_MM

    d = Design(layers=1, tolerance=TOLERANCE_MIN_MM)
    solid = build_part(d)
    assert solid.genus() == d.expected_genus
    assert abs(solid.volume() - d.volume_exact) <= 0.25 * d.tolerance * solid.surface_area()
