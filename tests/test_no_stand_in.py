"""A quantity the model has no physical answer for is "none" with a reason everywhere: no
command prints or writes a stand-in number (issue 14: a round pore's mapped alpha is
0.0005 rad, so contact would need a 90 degree tilt, reached on the branch only at
delta = 0.999 -- that is no self-contact, not an onset)."""

import csv
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from metagen.cli import app
from metagen.design import Design
from metagen.model import chain, params_from_design
from metagen.model.predict import screen_designs
from metagen.search.screen import evaluate, gn_sign_at

# printable and buckles, but its contour has no teeth: no contact arms, no self-contact
# (the FE surrogate gives the round pore hinges so stiff that it no longer buckles at all)
NO_TEETH = {"a": -0.18, "b": 0.3, "c": 4.7}
ROUND = ["--a", -0.18, "--b", 0.3, "--c", 4.7]
runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_a_toothless_pore_has_no_self_contact_and_says_why():
    p = params_from_design(Design(**NO_TEETH))
    assert chain.delta_b(p) < chain.ONSET_LIMIT  # it buckles
    assert chain.contact_compression(p) > 0.99  # contact only at full compression
    assert np.isnan(chain.delta_c(p)) and np.isnan(chain.delta_c_formula(p))
    assert "no teeth" in p.source["alpha"]


def test_predict_console_and_json_say_none_with_the_reason():
    res = run("predict", *ROUND, "--delta", "0:0.2:0.05")
    assert res.exit_code == 0, res.output
    line = next(x for x in res.output.splitlines() if x.startswith("delta_c"))
    assert "none: no self-contact: the contour has no teeth" in line and "(model)" not in line
    pr = json.loads(run("predict", *ROUND, "--delta", "0:0.2:0.05", "--json").output)
    assert pr["delta_c"] is None and pr["delta_c_formula"] is None
    assert "no teeth" in pr["reasons"]["delta_c"] and pr["reasons"]["delta_c_formula"]
    # the buckling regime still has its twist law and slope, over delta_b .. 1/2
    assert pr["twist_coefficient"] > 0 and pr["stiffness_over_Y"]["buckling"] > 0
    assert pr["stiffness_over_Y"]["self_contact"] is None
    assert pr["reasons"]["stiffness_over_Y.self_contact"]


def test_every_onset_the_screen_gives_lies_below_the_limit():
    rng = np.random.default_rng(5)
    n = 400
    res = evaluate(
        rng.uniform(-0.35, 0.0, n),
        rng.uniform(0.0, 0.42, n),
        rng.uniform(3.5, 5.4, n),
        pitch_z=rng.uniform(8.0, 13.0, n),
        pores=rng.integers(6, 13, n),
        layers=rng.integers(2, 11, n),
    )
    for name in ("delta_b", "delta_c"):
        v = getattr(res, name)
        assert np.all(v[np.isfinite(v)] < chain.ONSET_LIMIT), name
    # where a contact lies beyond the limit, the search sees no delta_c and G_n stays ~0
    beyond = np.isfinite(res.delta_b) & (res.contact_compression >= chain.ONSET_LIMIT)
    assert beyond.any()
    assert np.isnan(res.delta_c[beyond]).all()
    # unless a beam tilted by the shear (theta_c - gamma_max) reaches contact below it
    no_plus = beyond & np.isinf(res.delta_plus)
    assert no_plus.any()
    for d in (0.1, 0.3, 0.49):
        assert (gn_sign_at(res, d)[no_plus & (res.delta_b < d)] == 0).all()


def test_the_screen_and_the_design_band_hold_no_stand_in():
    row = screen_designs([Design(**NO_TEETH)])[0]
    assert row["delta_c"] is None and "no self-contact" in row["reasons"]["delta_c"]
    assert all(r["G_n_sign"] != "+" for r in row["regimes"])


def test_design_never_scores_a_delta_c_that_does_not_exist():
    # a delta_c target beyond the model's onsets is refused as input, naming the range
    res = run("design", "--delta-c", 0.7, "--verify", "none")
    assert res.exit_code == 2 and "(0, 0.5)" in res.output, res.output


def test_map_leaves_the_cell_empty_and_gives_the_reason(tmp_path):
    out = tmp_path / "m"
    res = run(
        "map",
        "--x",
        "a",
        "--y",
        "b",
        "--x-range",
        "-0.05:0",
        "--y-range",
        "0:0.05",
        "--nx",
        2,
        "--ny",
        2,
        "--c",
        4.2,
        "--out",
        out,
    )
    assert res.exit_code == 0, res.output
    rows = list(csv.DictReader((out / "map.csv").open()))
    empty = [r for r in rows if not r["delta_c"]]
    assert empty, rows
    for r in empty:  # round-ish pores: never buckle, or buckle without teeth
        assert "no self-contact" in r["reason"] or "never buckles" in r["reason"], r["reason"]
    for r in rows:
        if r["delta_c"]:
            assert float(r["delta_c"]) < chain.ONSET_LIMIT


@pytest.mark.parametrize("flags", [ROUND])
def test_the_harness_draws_no_contact_line_and_writes_no_nan(tmp_path, flags):
    res = run("test", *flags, "--delta", "0.05,0.2", "--out", tmp_path)
    assert res.exit_code == 0, res.output
    assert "nan" not in res.output.lower()
    for f in (tmp_path / "part").glob("*.csv"):
        assert "nan" not in f.read_text().lower(), f.name


def test_predict_and_the_rheometer_fit_one_twist_law_without_contact():
    # without a contact onset the buckling regime is fitted to the sweep's end in both
    from metagen.model import predict
    from metagen.rheometer import spring

    p = params_from_design(Design(**NO_TEETH))
    A_predict = predict(p).twist_coefficient
    A_test = spring.summary(spring.run(p, large_steps=10))["twist_coefficient"]
    assert A_predict == pytest.approx(A_test, rel=0.02)
