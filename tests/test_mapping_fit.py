"""The cheap tier's mapping is the fit of the FE data shipped beside it, and says its error."""

import csv
from pathlib import Path

import pytest

from metagen.design import Design
from metagen.model import params_from_design, predict
from metagen.model.params import (
    MAPPING_ERROR,
    MAPPING_LAWS,
    PAPER_ALPHA,
    PAPER_K,
    PAPER_KB,
    PAPER_R_MM,
    extrapolation,
)
from metagen.search.mapping_fit import fit

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _rows(name):
    with open(DOCS / name) as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def result():
    return fit(_rows("fe_sweep.csv"), _rows("fe_sweep_holdout.csv"))


def test_the_shipped_laws_are_the_fit_of_the_shipped_data(result):
    for name, law in MAPPING_LAWS.items():
        got = result[name]["exponents"]
        assert set(got) == set(law)
        for x, beta in law.items():
            assert got[x] == pytest.approx(beta, rel=2e-3, abs=2e-4), (name, x)


def test_the_stated_error_is_the_held_out_error(result):
    for name, stated in MAPPING_ERROR.items():
        held = result[name]["held_out_error"]
        assert held["designs"] == stated["designs"]
        assert held["median"] == pytest.approx(stated["median"], abs=1e-3)
        assert held["max"] == pytest.approx(stated["max"], abs=1e-3)
        # and the shipped (rounded) exponents do as well as the fit on the held-out designs
        assert result[name]["held_out_shipped_error"]["median"] == pytest.approx(
            held["median"], abs=2e-3
        )


def test_the_fit_beats_the_rules_of_thumb_it_replaced(result):
    for name in ("k", "kb", "theta_c", "r"):
        assert result[name]["fit_error"]["median"] < result[name]["unfitted_error"]["median"]
        assert (
            result[name]["leave_one_out_error"]["median"] < result[name]["unfitted_error"]["median"]
        )
    assert result["k"]["held_out_error"]["median"] < 0.1  # k: a few percent
    assert result["theta_c"]["held_out_error"]["max"] < 0.1


def test_the_paper_design_keeps_the_paper_constants_exactly():
    p = params_from_design(Design())
    assert (p.k, p.kb, p.alpha, p.r) == (PAPER_K, PAPER_KB, PAPER_ALPHA, PAPER_R_MM * 1e-3)
    assert "mapping_error" not in p.source
    assert extrapolation(Design()) == []


def test_a_mapped_prediction_says_its_law_and_its_error():
    d = Design(a=-0.2, b=0.27, c=4.6)
    m = predict(params_from_design(d), [0.05]).to_dict()["model"]
    assert m["source"]["k"].startswith("fitted to FE")
    assert set(m["source"]["mapping_error"]) == set(MAPPING_ERROR)
    assert "held out" in m["source"]["mapping_error"]["kb"]
    assert m["extrapolation"] is False  # inside the fitted range
    far = params_from_design(Design(a=-0.05, b=0.1))
    assert any(r.startswith("a = -0.05 (fitted") for r in far.source["extrapolation"])


def test_the_a_term_is_not_extended_beyond_the_data():
    # kb's exp(beta a) is clipped to the fitted a range: a round pore's k_b is the edge's law
    edge = params_from_design(Design(a=-0.12, b=0.2))
    beyond = params_from_design(Design(a=-0.05, b=0.2))
    assert beyond.kb / edge.kb < 2.0
