"""The surrogate: the shipped fit against the FE data it states, smooth in every variable,
honest away from its data, and one record of geometric features behind every path."""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from metagen.design import Design
from metagen.errors import ParameterError
from metagen.io.sweep import read_csv
from metagen.model import params_from_design
from metagen.model.params import PAPER_K, PAPER_KB
from metagen.model.surrogate import OUTSIDE_SD, Z90, load, matern52
from metagen.part.features import Features, toothed_rows
from metagen.search import surrogate_fit as sf
from metagen.search import verify
from metagen.search.screen import evaluate

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "docs" / "fe_domain"


def _rows(name):
    return read_csv(DATA / name)[1]


@pytest.fixture(scope="module")
def shipped():
    return load()


def test_the_held_out_measures_are_recomputed_from_the_csv(shipped):
    """The README's held-out figures and the shipped report are what the held-out rows at
    the fit's mesh give now: errors and the 90 % band's coverage, recomputed."""
    anchor = shipped.info["anchor"]
    now = sf.measure(shipped, _rows("holdout-default.csv"), anchor, shipped.info["mesh_sd"])
    stated = shipped.info["report"]["held_out"]
    readme = (ROOT / "README.md").read_text()
    for name in ("k", "kb"):
        for key in ("median", "max", "coverage_90", "coverage_90_with_mesh"):
            assert now[name][key] == pytest.approx(stated[name][key], rel=1e-9)
        row = re.search(
            rf"^\| {name} \| (\d+) \| ([\d.]+) % \| ([\d.]+) % \| (\d+) % \| (\d+) % \|",
            readme,
            re.M,
        )
        assert row, f"the README's held-out table has no row for {name}"
        assert int(row[1]) == now[name]["designs"]
        assert float(row[2]) == pytest.approx(100 * now[name]["median"], abs=0.051)
        assert float(row[3]) == pytest.approx(100 * now[name]["max"], abs=0.051)
        assert int(row[4]) == round(100 * now[name]["coverage_90"])
        assert int(row[5]) == round(100 * now[name]["coverage_90_with_mesh"])


def test_the_fit_never_saw_the_held_out_designs(shipped):
    held = sf.dataset(_rows("holdout-default.csv"), shipped.info["anchor"], with_anchor=False)[0]
    X = shipped.processes["kb"].X
    d = np.sqrt(((held[:, None, :] - X[None, :, :]) ** 2).sum(-1))
    assert d.min() > 1e-9


def test_the_paper_design_keeps_the_paper_constants():
    p = params_from_design(Design())
    assert (p.k, p.kb, p.alpha) == (PAPER_K, PAPER_KB, 0.54)
    assert "uncertainty_sd" not in p.source


def test_the_surrogate_is_smooth_in_every_variable():
    """No step between designs 1e-3 apart in any variable (the fitted laws' notch measure
    stepped 1.8x where the notch switched lobes; its replacement does not). A change above
    5 % over 1e-3 is allowed only where it is a slope, not a step: the half-step change is
    half of it (a step would put all of it in one half). Thin hinges are that steep: at a
    0.29 mm hinge, a 1e-3 change of a widens it 4 %, and k_b follows ~w^3. The contact arm r
    is compared where the walls meet on both sides: where contact first appears (at a tilt
    near a right angle) the model has no self-contact on the other side, and no arm."""
    rng = np.random.default_rng(3)
    checked = steep = 0
    while checked < 40:
        kw = {
            "a": float(rng.uniform(-0.35, 0.0)),
            "b": float(rng.uniform(0.0, 0.42)),
            "c": float(rng.uniform(3.5, 5.4)),
            "pitch_z": float(rng.uniform(8.0, 13.0)),
        }
        try:
            base = params_from_design(Design(**kw))
        except ParameterError:
            continue
        for key in kw:
            try:
                half = params_from_design(Design(**{**kw, key: kw[key] + 5e-4}))
                moved = params_from_design(Design(**{**kw, key: kw[key] + 1e-3}))
            except ParameterError:
                continue
            for const in ("k", "kb", "r"):
                if const == "r" and any("none" in q.source["r"] for q in (base, half, moved)):
                    continue  # no contact on one side: r is no constant there (see below)
                r1 = math.log(getattr(moved, const) / getattr(base, const))
                r2 = math.log(getattr(half, const) / getattr(base, const))
                if abs(r1) > math.log(1.05):
                    steep += 1
                    assert abs(r1 - 2 * r2) < 0.2 * abs(r1), (kw, key, const, r1, r2)
        checked += 1
    assert steep < 0.1 * 40 * 4 * 3  # steep slopes are the exception (thin hinges)


def test_the_band_widens_away_from_the_fe_data(shipped):
    """Far from every FE point the predictive sd returns to the prior's, and such a design
    is labelled outside the data; among the data it is a fraction of it."""
    p = shipped.processes["kb"]
    near = p.predict(p.X[:5] + 1e-6)[1]
    far = p.predict(p.X[:1] + 50.0 * p.lengthscale)[1]
    assert np.all(near < 0.5 * p.prior_sd())
    assert far[0] == pytest.approx(p.prior_sd(), rel=1e-6)
    assert params_from_design(Design(r_outer=14.0)).source["extrapolation"] == [
        "r_outer = 14 (the FE data has the paper's 12.5)"
    ]
    assert shipped.domain_sd(p.X[:5]).max() < OUTSIDE_SD


def test_the_gp_recovers_a_known_function_with_honest_bands():
    """On synthetic data the fitted process predicts held-out points within its bands about
    as often as it says (90 %), and its leave-one-out is the refit's."""
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (80, 3))
    f = lambda x: np.sin(2 * x[:, 0]) + 0.5 * x[:, 1] ** 2 - 0.3 * x[:, 2]  # noqa: E731
    y = f(X) + 0.02 * rng.standard_normal(80)
    p = sf.fit_process("kb", np.column_stack([X, np.zeros((80, 6))]), y, starts=2)
    Xt = rng.uniform(-1, 1, (200, 3))
    m, sd = p.predict(np.column_stack([Xt, np.zeros((200, 6))]))
    inside = np.abs(m - f(Xt)) <= Z90 * sd
    assert 0.8 <= inside.mean() <= 1.0
    assert np.median(np.abs(m - f(Xt))) < 0.05
    e, _ = p.loo()
    i = 7
    q = sf.Process(
        "kb", np.delete(p.X, i, 0), np.delete(p.y, i), p.beta, p.lengthscale, p.signal, p.noise
    )
    assert q.predict(p.X[i : i + 1])[0][0] - p.y[i] == pytest.approx(e[i], abs=1e-8)


def test_the_matern_kernel_is_the_closed_form():
    A = np.array([[0.0, 0.0], [1.0, 2.0]])
    K = matern52(A, A, np.array([1.0, 2.0]), 1.5)
    r = math.sqrt(1.0 + 1.0)
    assert K[0, 1] == pytest.approx(
        2.25 * (1 + math.sqrt(5) * r + 5 * r * r / 3) * math.exp(-math.sqrt(5) * r)
    )
    assert K[0, 0] == pytest.approx(2.25)


def test_the_teeth_test_is_the_fe_tiers_on_every_swept_design():
    """The cheap tier's teeth are the FE tier's: every swept design the FE tier found
    toothless is toothless here, and the other way round. (Two toothed designs of the sweep,
    adaptive-0042 and holdout-0029, have walls that never meet below a right angle of tilt:
    the FE tier gives them no contact angle, the surrogate one; the README says so.)"""
    rows = _rows("space-filling.csv") + _rows("adaptive.csv") + _rows("holdout.csv")
    rows = [r for r in rows if not r["fe_error"]]
    a, b, c = (np.array([float(r[k]) for r in rows]) for k in ("a", "b", "c"))
    has_teeth = np.array(
        [r["fe_theta_c_rad"] != "" or "do not meet" in r["fe_contact_error"] for r in rows]
    )
    assert np.array_equal(toothed_rows(a, b, c, 12.5), has_teeth)
    never_meet = [r["key"] for r in rows if "do not meet" in r["fe_contact_error"]]
    assert never_meet == ["adaptive-0042", "holdout-0029"]


def test_one_record_of_features_feeds_the_design_and_the_batch():
    d = Design(a=-0.2, b=0.3, c=4.4, pitch_z=11.0, pores=7, layers=6)
    f = Features.of(d)
    res = evaluate(d.a, d.b, d.c, pitch_z=d.pitch_z, pores=d.pores, layers=d.layers)
    p = params_from_design(d)
    assert res.k[0] == pytest.approx(p.k, rel=1e-12)
    assert res.kb[0] == pytest.approx(p.kb, rel=1e-12)
    assert res.circ_outer[0] == pytest.approx(f.hinge_mm, rel=1e-9)
    assert res.sd_kb[0] == pytest.approx(p.source["uncertainty_sd"]["kb"], rel=1e-9)


def test_the_shipped_file_is_what_the_sweep_writes(shipped):
    d = json.loads((ROOT / "metagen" / "model" / "surrogate.json").read_text())
    assert set(d["processes"]) == {"k", "kb"}  # theta_c and r: the contour's geometry
    rep = d["info"]["report"]
    assert d["info"]["designs"]["kb"] - 1 >= 200  # FE-calibrated designs, the anchor aside
    assert rep["designs"]["holdout"] >= 40
    # fitted at the default mesh (every design has its row there), and FE-in-the-loop checks
    # at the same level, so the search's proposals and its check are one tier's numbers
    assert d["info"]["anchor"]["level"] == "default" == verify.LEVEL


def test_conditioning_on_new_fe_points_moves_the_surrogate_there_only():
    """FE in the loop feeds its calibrations back: at the new point the surrogate takes the
    FE value (to its noise) and is sure of it; far away it moves much less."""
    from metagen.model import surrogate
    from metagen.model.params import surrogate_inputs

    d = Design(a=-0.25, b=0.2, c=4.2, pitch_z=12.0, pores=7, layers=3)
    x = surrogate_inputs(d)
    before = params_from_design(d)
    far = params_from_design(Design(a=-0.1, b=0.35, c=3.8))
    y = math.log(before.kb / PAPER_KB) + 0.7  # FE says k_b is twice the surrogate's
    with surrogate.conditioned([(x, {"kb": y})]):
        after = params_from_design(d)
        far_after = params_from_design(Design(a=-0.1, b=0.35, c=3.8))
    # most of the way to the FE value (the data nearby pull, within the fitted noise)
    assert 0.3 < math.log(after.kb / before.kb) <= 0.75
    assert after.source["uncertainty_sd"]["kb"] < before.source["uncertainty_sd"]["kb"]
    assert abs(math.log(far_after.kb / far.kb)) < 0.25 * 0.7  # a design far from it
    assert params_from_design(d).kb == before.kb  # the shipped surrogate again


def test_every_band_carries_the_meshs_own_error(shipped):
    """The surrogate is fitted on default-mesh ratios and a print is the converged part: the
    k and k_b bands add the default data's own error, taken as the size of its last change (the
    root mean square of the fitted designs' anchored change from the coarse mesh; the
    shipped mesh_sd is what those CSVs give). The band without it already holds the
    held-out designs' default-mesh values at the goal's 85 %; with it, more."""
    anchors = (shipped.info["anchor_coarse"], shipped.info["anchor"])
    fitted = _rows("space-filling.csv") + _rows("adaptive.csv")
    fitted_default = _rows("space-filling-default.csv") + _rows("adaptive-default.csv")
    mesh = sf.mesh_term(fitted, fitted_default, anchors)
    assert mesh == pytest.approx(shipped.info["mesh_sd"], rel=1e-12)
    assert shipped.info["report"]["coarse_vs_default_draw"] == "fitted"
    got = sf.measure(shipped, _rows("holdout-default.csv"), anchors[1], mesh)
    for c in ("k", "kb"):
        assert got[c]["designs"] == shipped.info["report"]["designs"]["holdout"]
        assert 0.85 <= got[c]["coverage_90"] <= got[c]["coverage_90_with_mesh"]
    from metagen.model.params import surrogate_inputs

    d = Design(a=-0.25, b=0.2, c=4.2, pitch_z=12.0, pores=7, layers=3)
    sd = shipped.processes["kb"].predict(surrogate_inputs(d)[None, :])[1][0]
    got_sd = params_from_design(d).source["uncertainty_sd"]["kb"]
    assert got_sd == pytest.approx(math.hypot(sd, mesh["kb"]), rel=1e-9)


def test_the_shipped_band_draws_are_the_recipes_and_a_normal_set():
    """The bands' fixed draws are read from the package (no scipy.stats import on the
    predict path): the recipe itself on the scipy that made them, and on any scipy a
    balanced standard normal set of the stated size."""
    import scipy

    from metagen.model import band

    rec = json.loads((Path(band.__file__).parent / band.DRAWS_FILE).read_text())
    z = band._draws()
    assert z.shape == (band.BAND_DRAWS, 4) and np.all(np.isfinite(z))
    same = np.array_equal(z, band.compute_draws())
    assert same or rec["scipy"] != scipy.__version__  # the same scipy must give them again
    assert np.abs(z.mean(axis=0)).max() < 0.05 and np.abs(z.std(axis=0) - 1.0).max() < 0.1
