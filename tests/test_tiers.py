"""Where the model's constants come from (metagen.calibration) and `metagen calibrate`."""

import json
import math
from dataclasses import replace

import pytest
from typer.testing import CliRunner

import metagen.calibration as tiers
from metagen.cli import app
from metagen.design import Design
from metagen.model import predict
from metagen.model.params import MODEL_LIMITS, PAPER_ALPHA, PAPER_K, PAPER_KB, PAPER_R_MM

runner = CliRunner()
pytest.importorskip("gmsh")
pytest.importorskip("skfem")


class _Fake:
    """A calibration with chosen constants (the FE numbers themselves are tested in
    tests/test_fe.py); this tests the arithmetic of the tiers."""

    def __init__(self, k, kb, alpha, r_mm):
        from metagen.fe.analysis import FEAnalysis, MeshStats

        self.constants = {
            "k_N_per_m": k,
            "kb_N_m": kb,
            "alpha_rad": alpha,
            "arm_radius_mm": r_mm,
        }
        self.contact_error = None
        self.convergence = {"Yeff_over_Y": 0.01, "kb_N_m": 0.02}
        mesh = MeshStats(10, 20, 60, (0.1, 1.0), 0, 0.0)
        self.result = FEAnalysis(
            "default", "reduced", 0.1, 1.0, k, 7e-4, 1.0, kb, 0.005, "twist", (), mesh, {}, 1.0
        )


def _with(monkeypatch, table):
    def fake(design, level="default", *, cached_only=False, progress=None):
        key = (design.a, design.b, design.c)
        return (table[key], True) if key in table else None

    monkeypatch.setattr(tiers, "fe_calibration", fake)


PAPER = (Design().a, Design().b, Design().c)


def test_anchored_constants_at_the_paper_design_are_the_papers(monkeypatch):
    _with(monkeypatch, {PAPER: _Fake(1380.0, 5.4e-4, 0.46, 3.68)})
    p, info = tiers.params_for(Design(), "fe-anchored")
    assert info["used"] == "fe-anchored"
    assert p.k == pytest.approx(PAPER_K) and p.kb == pytest.approx(PAPER_KB)
    assert p.alpha == pytest.approx(PAPER_ALPHA) and p.r == pytest.approx(PAPER_R_MM * 1e-3)
    ratio = info["anchor"]["fe_over_paper_at_paper_design"]
    assert ratio["kb"] == pytest.approx(5.4e-4 / PAPER_KB)


def test_a_contour_without_teeth_takes_fe_stiffness_and_has_no_contact(monkeypatch):
    # the FE tier measures no contact arms on a toothless contour, nor does the surrogate
    # give it any: k and k_b come from FE (anchored), alpha is the model's floor (no
    # self-contact), and the sources and the hint say so
    round_ish = replace(Design(), a=-0.18, b=0.36, c=4.6)
    toothless = _Fake(2000.0, 3.0e-3, None, None)
    toothless.contact_error = "the contour has no teeth"
    _with(
        monkeypatch,
        {PAPER: _Fake(1380.0, 5.4e-4, 0.46, 3.68), (-0.18, 0.36, 4.6): toothless},
    )
    mapped, _ = tiers.params_for(round_ish, "mapped")
    for source in ("fe-anchored", "auto"):
        p, info = tiers.params_for(round_ish, source)
        assert info["used"] == "fe-anchored"
        assert p.kb == pytest.approx(PAPER_KB * 3.0e-3 / 5.4e-4)
        assert p.alpha == mapped.alpha and p.r == mapped.r
        assert p.alpha == MODEL_LIMITS["alpha"][0]  # the floor: no contact arms
        assert p.source["alpha"].startswith("surrogate") and "no teeth" in p.source["r"]
        assert "no contact geometry" in info["hint"]
        assert predict(p, [0.05]).to_dict()["delta_c"] is None


def test_anchored_constants_carry_the_fe_ratio(monkeypatch):
    other = replace(Design(), c=4.5)
    _with(
        monkeypatch,
        {
            PAPER: _Fake(1380.0, 5.4e-4, 0.46, 3.68),
            (other.a, other.b, 4.5): _Fake(1840.0, 1.9e-3, 0.47, 3.66),
        },
    )
    p, _ = tiers.params_for(other, "fe-anchored")
    assert p.k == pytest.approx(PAPER_K * 1840 / 1380)
    assert p.kb == pytest.approx(PAPER_KB * 1.9e-3 / 5.4e-4)
    theta_p = math.pi / 2 - 2 * PAPER_ALPHA
    want = theta_p * (math.pi / 2 - 0.94) / (math.pi / 2 - 0.92)
    assert math.pi / 2 - 2 * p.alpha == pytest.approx(want)
    fe, _ = tiers.params_for(other, "fe")
    assert fe.k == pytest.approx(1840.0) and fe.r == pytest.approx(3.66e-3)
    assert fe.source["kb"].startswith("fe:")


def test_auto_uses_the_cache_when_both_calibrations_are_there(monkeypatch):
    _with(monkeypatch, {})
    p, info = tiers.params_for(Design(c=4.5), "auto")
    assert info["used"] == "mapped" and "metagen calibrate" in info["hint"]
    _with(
        monkeypatch,
        {
            PAPER: _Fake(1380.0, 5.4e-4, 0.46, 3.68),
            (-0.21, 0.28, 4.5): _Fake(1840, 1.9e-3, 0.47, 3.66),
        },
    )
    p, info = tiers.params_for(Design(c=4.5), "auto")
    assert info["used"] == "fe-anchored" and info["hint"] is None


def test_paper_constants_on_another_design_are_not_called_mapped():
    p, info = tiers.params_for(Design(c=4.5), "paper")
    assert p.kb == PAPER_KB and all(p.source[k] == "paper" for k in ("k", "kb", "alpha", "r"))
    assert not any("mapped" in r for r in p.source["extrapolation"])
    # ... and say that they are the paper design's, off its shape
    assert p.source["extrapolation"] == ["c = 4.5 (the paper's constants are its, 4.7)"]
    assert tiers.params_for(Design(layers=6), "paper")[0].source["extrapolation"] == []


def test_predict_says_which_tier_gave_its_constants(monkeypatch):
    _with(monkeypatch, {PAPER: _Fake(1380.0, 5.4e-4, 0.46, 3.68)})
    out = json.loads(runner.invoke(app, ["predict", "--json", "--constants", "fe"]).output)
    assert out["model"]["source"]["constants"] == "fe"
    assert out["model"]["calibration"]["mesh"]["dofs"] == 60
    assert out["model"]["constants"]["kb_N_m"] == pytest.approx(5.4e-4)
    res = runner.invoke(app, ["predict", "--constants", "nope"])
    assert res.exit_code == 2 and "--constants" in res.output


def test_calibrate_reports_the_stable_keys_and_caches(tmp_path, monkeypatch):
    monkeypatch.setenv("METAGEN_CACHE", str(tmp_path))
    # the default level: both meshes for real (side by side on two cores), and the change
    # between them as the convergence
    args = ["calibrate", "--layers", "1", "--mesh", "default", "--json"]
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    out = json.loads(first.output)
    assert set(out["constants"]) == {"k_N_per_m", "kb_N_m", "alpha_rad", "arm_radius_mm"}
    for key in ("Yeff_over_Y", "Gs0_over_Y", "delta_b_fe", "convergence", "seconds"):
        assert key in out
    conv = out["convergence"]
    assert {"k_N_per_m", "kb_N_m", "delta_b"} <= set(conv)
    assert all(0.0 < abs(conv[q]) < 0.2 for q in ("k_N_per_m", "kb_N_m", "delta_b"))
    assert {"elements", "dofs", "size_mm"} <= set(out["mesh"]) and out["mesh"]["dofs"] > 1000
    assert out["cached"] is False and 0.05 < out["Yeff_over_Y"] < 0.2
    sv = out["sensitivity"]  # a thinner hinge buckles sooner
    assert sv["thinner_neck"]["delta_b"] < sv["delta_b"] < sv["thicker_neck"]["delta_b"]
    assert sv["thinner_neck"]["hinge_mm"] == pytest.approx(
        Design(layers=1).thinnest_ligament - 0.05, abs=0.005
    )
    again = json.loads(runner.invoke(app, args + ["--no-sensitivity"]).output)
    assert again["cached"] is True and again["constants"] == out["constants"]
    # the index now knows the design: a cached-only lookup finds it
    found, cached = tiers.fe_calibration(Design(layers=1), "default", cached_only=True)
    assert cached and found.constants == out["constants"]
    assert tiers.fe_calibration(Design(layers=2), "default", cached_only=True) is None


def test_a_cached_lookup_of_an_uncalibrated_design_imports_no_fe(tmp_path):
    import subprocess
    import sys

    from metagen.calibration import _light_key, _same_shape

    paper = _light_key(_same_shape(Design()), "default")  # the anchor is cached, this one not
    (tmp_path / "index.json").write_text(f'{{"{paper}": true}}')
    (tmp_path / "fe-0123.json").write_text("{}")
    code = (
        "import sys; import metagen.calibration as c; from metagen.design import Design; "
        "print(c.params_for(Design(c=4.5), 'auto')[1]['used'], 'metagen.fe' in sys.modules)"
    )
    env = {**__import__("os").environ, "METAGEN_CACHE": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.stdout.split() == ["mapped", "False"], out.stderr
