"""Property-based tests over the documented valid ranges (hypothesis).

Profiles (tests/conftest.py): "ci" runs a dozen examples a test, "long" 500:
HYPOTHESIS_PROFILE=long python -m pytest tests/test_properties.py
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from metagen.design import Design
from metagen.errors import ParameterError
from metagen.io.meshfiles import as_trimesh
from metagen.model import ModelParams, chain, solve
from metagen.model.equilibrium import energy, newton
from metagen.model.state import Loading
from metagen.part.carve import build_part
from metagen.part.contour import bracket_min
from metagen.part.measure import hinge_ligaments
from metagen.part.printability import mesh_stats

SLOW = settings(suppress_health_check=[HealthCheck.too_slow], deadline=None)


@st.composite
def designs(draw):
    a = draw(st.floats(-0.3, 0.3))
    b = draw(st.floats(-0.3, 0.3))
    assume(bracket_min(a, b)[0] > 0.05)
    pores = draw(st.integers(3, 12))
    r_outer = draw(st.floats(8.0, 20.0))
    r_inner = r_outer * draw(st.floats(0.3, 0.85))
    pitch_z = 2 * math.pi * r_outer / pores * draw(st.floats(0.7, 1.4))
    probe = Design(
        a=a,
        b=b,
        c=0.5,
        pores=pores,
        r_outer=r_outer,
        r_inner=r_inner,
        pitch_z=pitch_z,
        tolerance=0.5,
    )
    c = probe._c_max() * draw(st.floats(0.3, 0.95))
    return Design(
        layers=draw(st.integers(1, 5)),
        a=a,
        b=b,
        c=c,
        pores=pores,
        r_outer=r_outer,
        r_inner=r_inner,
        pitch_z=pitch_z,
        clamps=draw(st.booleans()),
        clamp_height=draw(st.floats(1.0, 5.0)),
        tolerance=draw(st.floats(0.08, 0.4)),
    )


@SLOW
@given(designs())
def test_every_valid_design_builds_a_sound_single_body(d):
    solid = build_part(d)
    mesh = solid.to_mesh()
    v = np.asarray(mesh.vert_properties, dtype=np.float32)[:, :3]
    f = np.asarray(mesh.tri_verts, dtype=np.int64)
    s = mesh_stats(as_trimesh(v, f))
    assert s.watertight and s.winding_consistent
    assert s.bodies == 1 and s.cavities == 0
    assert s.genus == d.expected_genus
    # the facets stray at most tol from the exact surfaces: the volume can differ by at most
    # the tolerance times the area
    assert abs(s.volume_mm3 - d.volume_exact) <= d.tolerance * s.surface_area_mm2
    for lig in (d.ligaments_outer, d.ligaments_inner):
        assert min(lig.circumferential_hinge, lig.axial_hinge, lig.diagonal) >= 0
        assert lig.circumferential_hinge <= lig.circumferential_mid + 1e-9
    measured = hinge_ligaments(v, f, d)
    for surface, lig in (("outer", d.ligaments_outer), ("inner", d.ligaments_inner)):
        if math.isfinite(measured[surface]):  # inscribed polygons widen a gap by <= 2 tol
            assert abs(measured[surface] - lig.circumferential_hinge) <= 2 * d.tolerance + 1e-3


FIELD_BAD = {
    "layers": [0, -3, 2.5, "4", None, True, 10**9],
    "pores": [2, -1, 8.0, "8", None, 10**6],
    "a": [float("nan"), float("inf"), 2.0, -2.0, "0.1", None],
    "b": [float("nan"), -float("inf"), 1.5, "x", None],
    "c": [float("nan"), float("inf"), -1.0, 0.0, 100.0, "4.7", None],
    "r_outer": [float("nan"), -12.5, 0.0, "12.5", None],
    "r_inner": [float("nan"), -7.5, 0.0, 12.5, 30.0, "7.5", None],
    "pitch_z": [float("nan"), 0.0, -10.0, "10", None, 1.0],
    "clamp_height": [float("nan"), -1.0, 0.0, "3", None],
    "clamps": ["yes", 1, None],
    "tolerance": [0.0, -0.1, 1e-9, 5.0, float("nan"), "0.05", None],
    "min_beam": [0.0, -1.0, float("nan"), 1e3, "0.8"],
}


@settings(deadline=None)
@given(st.sampled_from(sorted(FIELD_BAD)), st.data())
def test_every_invalid_design_raises_parameter_error_and_nothing_else(field, data):
    bad = data.draw(st.sampled_from(FIELD_BAD[field]))
    with pytest.raises(ParameterError) as err:
        Design(**{field: bad})
    assert str(err.value)  # a message, naming what was wrong
    assert field in err.value.name or err.value.name in ("c", "a, b", "min_beam")


@st.composite
def models(draw):
    return ModelParams(
        k=draw(st.floats(100.0, 5000.0)),
        kb=draw(st.floats(1e-5, 5e-3)),
        alpha=draw(st.floats(0.3, 0.7)),
        r=draw(st.floats(2e-3, 6e-3)),
        l=draw(st.sampled_from([2, 3, 4, 5])),
    )


@SLOW
@given(models(), st.floats(0.0, 0.3), st.floats(0.0, 0.05))
def test_every_solve_converges_or_says_so_and_forces_are_derivatives(p, delta, gamma):
    ld = Loading.gap(p, [delta], [gamma])
    s = solve(p, ld)
    assert np.isfinite(s.residual).all()
    assert (s.energy >= 0).all()
    if not s.stable[0]:
        return  # it said so
    assert s.residual[0] < 1e-10 * p.k * p.a0**2
    # away from the contact kink, the forces are the energy's derivatives
    assume(np.abs(np.abs(s.theta) - p.theta_c).min() > 1e-4)
    h = 1e-7

    def E(dd, gg):
        t = newton(p, Loading.gap(p, [dd], [gg]), s.theta, s.e, s.P, s.S)
        assume(t.converged[0])
        return energy(p, t.theta, t.e)[0]

    assume(delta > 2 * h)
    dP = (E(delta + h, gamma) - E(delta - h, gamma)) / (2 * h) / p.h0
    dS = (E(delta, gamma + h) - E(delta, gamma - h)) / (2 * h) / p.h0
    scale = max(abs(s.P[0]), p.k * p.a0 * 1e-3)
    assert abs(dP - s.P[0]) <= 1e-4 * scale
    assert abs(dS - s.S[0]) <= 1e-4 * scale


@settings(deadline=None)
@given(models())
def test_the_solver_finds_buckling_where_the_small_tilt_formula_puts_it(p):
    db = chain.delta_b(p)
    assume(math.isfinite(db) and 1e-3 < db < 0.3)
    before = solve(p, Loading.gap(p, [db * 0.99], [0.0]))
    after = solve(p, Loading.gap(p, [db * 1.02], [0.0]))
    assert before.stable[0] and np.all(before.theta == 0.0)  # straight, stable, just before
    assert after.stable[0] and np.abs(after.theta).max() > 0  # buckled just after
    straight = solve(p, Loading.gap(p, [db * 1.02], [0.0]), method="newton")
    assert straight.min_eig[0] < 0  # the straight state has become a saddle
    assert db * (1 - db) == pytest.approx(2 * p.kb / (p.k * p.a0**2), rel=1e-12)
