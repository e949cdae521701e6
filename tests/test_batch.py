"""The vectorised cheap tier equals the per-design one (Design, ligament checks, mapping,
screen) to round-off, on hundreds of random candidates."""

import numpy as np
import pytest

from metagen.design import Design, PrinterProfile
from metagen.errors import ParameterError
from metagen.model import params_from_design
from metagen.model.predict import screen_designs
from metagen.part.printability import ligament_findings
from metagen.search.screen import evaluate, gn_sign_at

N = 240


@pytest.fixture(scope="module")
def cands():
    rng = np.random.default_rng(11)
    kw = dict(
        a=rng.uniform(-0.35, 0.05, N),
        b=rng.uniform(-0.05, 0.45, N),
        c=rng.uniform(3.5, 5.3, N),
        pitch_z=rng.uniform(8.0, 13.0, N),
        layers=rng.integers(1, 9, N),
        pores=rng.integers(5, 12, N),
    )
    return kw, evaluate(**kw)


def _design(kw, i):
    return Design(
        **{k: (int(v[i]) if k in ("layers", "pores") else float(v[i])) for k, v in kw.items()}
    )


def _sign_from_regimes(regimes, d):
    for w in regimes:
        if w["from"] <= d and (w["to"] is None or d < w["to"]):
            return {"-": -1, "0": 0, "+": 1}[w["G_n_sign"]]
    return None


def test_validity_ligaments_mapping_and_screen_match_the_per_design_path(cands):
    kw, res = cands
    printer, checked = PrinterProfile(), 0
    for i in range(N):
        try:
            d = _design(kw, i)
        except ParameterError:
            assert not res.valid[i] and res.invalid[i]
            continue
        assert res.valid[i], res.invalid[i]
        checked += 1
        lo, li = d.ligaments_outer, d.ligaments_inner
        want = [lo.circumferential_hinge, li.circumferential_hinge, lo.axial_hinge, li.axial_hinge]
        got = [res.circ_outer[i], res.circ_inner[i], res.axial_outer[i], res.axial_inner[i]]
        np.testing.assert_allclose(got, want, rtol=1e-12)
        errors, warnings, _ = ligament_findings(d, printer)
        assert res.printable[i] == (
            not errors and printer.fits((2 * d.r_outer,) * 2 + (d.total_height,))
        )
        assert res.warning[i] == bool(warnings)
        try:
            p = params_from_design(d)
        except ParameterError:
            assert not res.model_ok[i] and res.model_error[i]
            continue
        assert res.model_ok[i]
        # the surrogate's kernel products sum in an order that depends on how many
        # candidates are predicted at once: round-off of order 1e-13, not 1e-16
        np.testing.assert_allclose(
            [res.k[i], res.kb[i], res.theta_c[i], res.r_mm[i]],
            [p.k, p.kb, p.theta_c, p.r * 1e3],
            rtol=1e-10,
        )
        assert res.extrapolation[i] == bool(p.source["extrapolation"])
        s = screen_designs([d])[0]
        for key in ("delta_b", "delta_c"):
            v, g = s[key], res.row(i)[key]
            assert (v is None) == (g is None), (i, key)
            if v is not None:
                assert g == pytest.approx(v, rel=1e-10, abs=1e-15)
        for delta in np.linspace(0.0, 0.25, 26):
            want_sign = _sign_from_regimes(s["regimes"], delta)
            if want_sign is not None:
                assert gn_sign_at(res, delta)[i] == want_sign, (i, delta)
    assert checked > 100  # the comparison is not vacuous


def test_invalid_candidates_say_why_and_carry_no_numbers():
    res = evaluate([-0.21, 0.9, -0.21], [0.28, 0.9, 0.28], [4.7, 4.7, 6.0])
    assert res.valid.tolist() == [True, False, False]
    assert "move a, b toward 0" in res.invalid[1] and "touch" in res.invalid[2]
    row = res.row(1)
    assert row["delta_b"] is None and row["thinnest_mm"] is None and not row["printable"]


def test_the_paper_design_gets_the_paper_constants_exactly():
    res = evaluate(-0.21, 0.28, 4.7)
    p = params_from_design(Design())
    assert (res.k[0], res.kb[0], res.theta_c[0]) == (p.k, p.kb, p.theta_c)
    assert not res.extrapolation[0]


def test_min_beam_sets_c_as_a_design_does():
    res = evaluate(-0.21, 0.28, min_beam=np.array([2.0, 3.0]))
    for i, mb in enumerate((2.0, 3.0)):
        assert res.c[i] == Design(min_beam=mb).c


def _compliance_one(a, b, c, pores, r_outer, r_inner, pitch_z):
    """The beams' axial compliance of one design the plain way: the sector's material angle
    on the tangent-plane grid by s(u) itself, np.interp onto (rho, z), two trapezoids."""
    import math

    from metagen.part.contour import s_of_u

    psi = np.linspace(-math.pi / pores, math.pi / pores, 121)
    zeta = np.linspace(-0.5 * pitch_z / r_inner, 0.5 * pitch_z / r_inner, 161)
    material = np.empty(len(zeta))
    for j, zj in enumerate(zeta):
        x = r_outer * np.tan(psi)
        y = zj * np.hypot(r_outer, x)
        solid = np.hypot(x, y) >= s_of_u(np.arctan2(y, x), a, b, c)
        material[j] = solid.mean() * 2.0 * math.pi / pores
    rho = np.linspace(r_inner, r_outer, 17)
    z = np.linspace(-0.5 * pitch_z, 0.5 * pitch_z, 161)
    area = [np.trapezoid([np.interp(zk / r, zeta, material) * r for r in rho], rho) for zk in z]
    return np.trapezoid(1.0 / np.asarray(area), z)


def test_the_screens_compliance_is_the_plain_integral():
    """compliance_rows (grouped by grid, the contour by one matrix product, the angle to
    area map folded into one matrix) against the integral computed design by design."""
    from metagen.part.features import compliance_rows

    rng = np.random.default_rng(11)
    n = 90  # two grids, each with more than one block of designs (CHUNK)
    cols = (
        rng.uniform(-0.3, 0.0, n),
        rng.uniform(0.0, 0.4, n),
        rng.uniform(3.0, 4.0, n),
        np.repeat([8.0, 10.0], n // 2),
        np.full(n, 12.5),
        np.full(n, 7.5),
        np.full(n, 10.025),
    )
    # and designs with a grid each (the pitch and the pore count free, as a search has them)
    m = 8
    cols = tuple(
        np.concatenate([col, more])
        for col, more in zip(
            cols,
            (
                rng.uniform(-0.3, 0.0, m),
                rng.uniform(0.0, 0.4, m),
                rng.uniform(3.0, 3.6, m),
                rng.integers(6, 10, m).astype(float),
                np.full(m, 12.5),
                np.full(m, 7.5),
                rng.uniform(9.0, 13.0, m),
            ),
            strict=True,
        )
    )
    got = compliance_rows(*cols)
    want = [_compliance_one(*row) for row in zip(*cols, strict=True)]
    assert np.allclose(got, want, rtol=1e-12, atol=0.0)
