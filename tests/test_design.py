import math
from dataclasses import replace

import numpy as np
import pytest

from metagen.design import FORM2_ELASTIC, Design, check_fits
from metagen.errors import ParameterError
from metagen.part.contour import _min_distance, bracket_min, s_of_u, surface_points


def test_paper_derived_quantities(paper):
    assert paper.h0 == pytest.approx(40.1)
    assert paper.pitch_t == pytest.approx(9.817, abs=1e-3)
    assert paper.total_height == pytest.approx(5 * 10.025 + 6)
    assert paper.expected_genus == 49
    assert s_of_u(0.0, paper.a, paper.b, paper.c) == pytest.approx(paper.c)


def test_paper_mid_beam_is_the_papers_0_8(paper):
    # the paper: c = 4.7 "gives the minimum beam thickness of 0.8 mm at the outer surface"
    assert paper.ligaments_outer.circumferential_mid == pytest.approx(0.826, abs=0.002)
    # one row shares its apex, so its ligaments scale with the radius
    ratio = paper.r_inner / paper.r_outer
    assert paper.ligaments_inner.circumferential_mid == pytest.approx(0.826 * ratio, abs=2e-3)


def test_hinges_are_the_thinnest_and_match_brute_force(paper):
    for rho, lig in (
        (paper.r_outer, paper.ligaments_outer),
        (paper.r_inner, paper.ligaments_inner),
    ):

        def pore(phi, z0, rho=rho):
            return lambda u: surface_points(
                u, paper.a, paper.b, paper.c, paper.r_outer, rho, phi, z0
            )

        brute = _min_distance(pore(0, 0), pore(2 * math.pi / 8, 0), n=1500)[0]
        assert lig.circumferential_hinge == pytest.approx(brute, abs=1e-6)
        brute_ax = _min_distance(pore(0, 0), pore(0, paper.pitch_z), n=1500)[0]
        assert lig.axial_hinge == pytest.approx(brute_ax, abs=1e-6)
        assert lig.circumferential_hinge < lig.circumferential_mid
    # the rough figures: 0.55 outside, 0.33 inside
    assert paper.ligaments_outer.circumferential_hinge == pytest.approx(0.545, abs=0.005)
    assert paper.ligaments_inner.circumferential_hinge == pytest.approx(0.327, abs=0.005)
    assert paper.thinnest_ligament == pytest.approx(0.327, abs=0.005)


def test_min_beam_solves_c():
    d = Design(min_beam=0.7)
    assert d.ligaments_outer.circumferential_mid == pytest.approx(0.7, abs=1e-9)
    assert d.c > Design().c
    assert replace(d, layers=6).c == pytest.approx(d.c)


def test_bracket_min_matches_sampling():
    rng = np.random.default_rng(0)
    u = np.linspace(0, 2 * math.pi, 20001)
    for a, b in rng.uniform(-0.5, 0.5, size=(50, 2)):
        assert bracket_min(a, b)[0] == pytest.approx(s_of_u(u, a, b, 1.0).min(), abs=1e-6)


BAD = [
    (dict(c=6.0), "c"),
    (dict(c=-1.0), "c"),
    (dict(c=0.0), "c"),
    (dict(a=0.6, b=0.3), "a, b"),
    (dict(a=0.5, b=0.5), "a, b"),
    (dict(r_inner=12.5), "r_inner"),
    (dict(r_inner=13.0), "r_inner"),
    (dict(r_outer=-2.0), "r_outer"),
    (dict(layers=0), "layers"),
    (dict(layers=10_000), "layers"),
    (dict(pores=2), "pores"),
    (dict(tolerance=0.0), "tolerance"),
    (dict(tolerance=-0.1), "tolerance"),
    (dict(tolerance=1e-5), "tolerance"),
    (dict(pitch_z=0.0), "pitch_z"),
    (dict(pitch_z=9.0), "c"),  # pores overlap along the axis
    (dict(min_beam=0.01), "min_beam"),
    (dict(min_beam=20.0), "min_beam"),
    (dict(c=float("nan")), "c"),
    (dict(a=float("inf")), "a"),
    (dict(layers="4"), "layers"),
    (dict(layers=4.0), "layers"),
    (dict(clamps="yes"), "clamps"),
    (dict(clamp_height=0.0), "clamp_height"),
]


@pytest.mark.parametrize("kwargs,name", BAD)
def test_bad_designs_name_the_parameter(kwargs, name):
    with pytest.raises(ParameterError) as err:
        Design(**kwargs)
    assert err.value.name == name
    msg = str(err.value)
    assert name in msg and "expected" in msg


def test_too_tall_for_the_printer():
    check_fits(Design(layers=15), FORM2_ELASTIC)
    with pytest.raises(ParameterError) as err:
        check_fits(Design(layers=16), FORM2_ELASTIC)
    assert err.value.name == "layers" and "at most 15" in str(err.value)
