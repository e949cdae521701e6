"""metagen design (inverse design): what it returns meets the targets by its own forward
prediction and every constraint; an unreachable target says which constraint binds; invalid
targets exit 2."""

import json
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from metagen.cli import app
from metagen.design import Design, PrinterProfile, check_fits
from metagen.io.templates import load_template
from metagen.model import params_from_design, predict
from metagen.model.predict import ZERO_THRESHOLD
from metagen.part.printability import ligament_findings
from metagen.search.inverse import DEFAULT_BOUNDS, Space, search, sign_target, value_target

runner = CliRunner()


def _space(base: Design, free=("a", "b", "c")) -> Space:
    d = base.to_dict()
    fixed = {k: d[k] for k in ("a", "b", "c", "pores", "layers", "pitch_z", "r_outer", "r_inner")}
    fixed = {k: v for k, v in fixed.items() if k not in free}
    fixed["clamp_height"] = d["clamp_height"]
    return Space(free, DEFAULT_BOUNDS, fixed, {"tolerance": d["tolerance"], "clamps": d["clamps"]})


def _sign(g):
    return 0 if abs(g) < ZERO_THRESHOLD else (1 if g > 0 else -1)


def _known_targets(design: Design):
    """delta_c of the design's own prediction, and its G_n sign inside its widest window."""
    pr = predict(params_from_design(design)).to_dict()
    assert pr["delta_c"] is not None
    w = max(pr["regimes"], key=lambda r: r["to"] - r["from"])
    at = round(0.5 * (w["from"] + w["to"]), 3)
    return [
        value_target("delta_c", "--delta-c", f"{pr['delta_c']:.4f}"),
        sign_target(f"{w['G_n_sign']}@{at}"),
    ]


def _assert_meets(entry: dict, targets):
    printer = PrinterProfile()
    d = Design(**entry["design"])  # builds as is: a valid design
    errors, _, _ = ligament_findings(d, printer)
    assert not errors, errors
    check_fits(d, printer)  # raises if it does not fit
    # the design's own forward prediction, fresh, at the asked pre-compressions
    asked = sorted({t.at for t in targets if t.kind == "gn_sign"})
    pr = predict(params_from_design(d), np.array(asked or [0.0]))
    for t in targets:
        if t.kind == "delta_c":
            assert abs(pr.delta_c - t.value) <= t.tol + 1e-12, (pr.delta_c, t)
        elif t.kind == "delta_b":
            assert abs(pr.delta_b - t.value) <= t.tol + 1e-12, (pr.delta_b, t)
        elif t.kind == "gn_sign":
            g = pr.G_n_over_Y[asked.index(t.at)]
            assert _sign(g) == t.sign, (g, t)


def _template_design(name):
    fields, _, _ = load_template(name)
    return Design(**fields)


CASES = [
    Design(),
    _template_design("fine-beams"),
    Design(a=-0.2, b=0.24, c=4.55, pitch_z=10.5),
]


@pytest.mark.parametrize("base", CASES, ids=["paper", "fine-beams", "random"])
def test_round_trip_every_returned_design_meets_the_targets(base):
    targets = _known_targets(base)
    res = search(targets, _space(base), verify="none")
    assert res["reachable"], res["binding"]
    assert res["designs"] and len(res["designs"]) <= 3
    for e in res["designs"]:
        assert e["meets_targets"] and "meets every target" in e["verdict"]
        _assert_meets(e, targets)
        assert set(e) >= {"design", "prediction", "margins", "verdict"}
        assert set(e["design"]) == set(Design().to_dict())
        for t in targets:
            assert e["margins"][t.key]["met"] and e["margins"][t.key]["margin"] >= 0
    assert res["candidates_evaluated"] > 1000


def test_through_the_cli_the_json_keeps_its_keys_and_the_designs_meet(tmp_path):
    out = tmp_path / "o"
    res = runner.invoke(
        app,
        [
            "design",
            "--delta-c",
            "0.10",
            "--gn-sign",
            "0@0.06",
            "--verify",
            "none",
            "--json",
            "--build",
            "--out",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.output
    r = json.loads(res.output)
    assert set(r) >= {"designs", "targets", "reachable", "candidates_evaluated", "seconds"}
    assert r["reachable"] is True
    targets = [value_target("delta_c", "--delta-c", "0.10"), sign_target("0@0.06")]
    for e in r["designs"]:
        _assert_meets(e, targets)
        assert set(e["prediction"]) >= {"model", "delta_b", "delta_c", "moduli", "regimes"}
        assert e["prediction"]["model"]["source"]["constants"] == "mapped"
    # --build wrote the winner as metagen build does, and the build found it printable
    report = json.loads((out / "design.json").read_text())
    assert report["printability"]["verdict"] in ("ok", "warning")
    assert report["design"]["a"] == r["designs"][0]["design"]["a"]
    assert (out / "design.stl").stat().st_size > 10_000


def test_an_unreachable_target_names_the_binding_constraint(tmp_path):
    res = runner.invoke(app, ["design", "--delta-c", "0.02", "--verify", "none", "--json"])
    assert res.exit_code == 1, res.output
    r = json.loads(res.output)
    assert r["reachable"] is False
    assert r["binding"]["constraint"] in ("ligament", "model", "bounds")
    assert r["binding"]["text"] and r["designs"][0]["verdict"].startswith("misses")
    # the nearest design shown obeys the printer: it is not a design that violates it
    for e in r["designs"]:
        assert not e["printability"]["errors"]
        assert e["printability"]["thinnest_mm"] >= 0.2
        assert not e["meets_targets"] and e["verdict"].startswith("misses")
    from metagen.cli.design import _lines  # the console's rows of the same answer

    rows = dict(_lines(r))
    assert rows["UNREACHABLE"] == r["binding"]["text"] and "nearest" in rows


def test_min_ligament_tightens_the_printer(tmp_path):
    targets = [value_target("delta_c", "--delta-c", "0.12")]
    res = search(targets, _space(Design()), min_ligament=0.45, verify="none")
    for e in res["designs"]:
        assert e["printability"]["thinnest_mm"] >= 0.45


@pytest.mark.parametrize(
    "args, name",
    [
        ([], "targets"),
        (["--delta-c", "2"], "--delta-c"),
        (["--delta-c", "nan"], "--delta-c"),
        (["--delta-c", "0.1+-0.2"], "--delta-c"),
        (["--gn-sign", "x@0.1"], "--gn-sign"),
        (["--gn-sign", "+@1.5"], "--gn-sign"),
        (["--gn-sign", "+@0.1", "--gn-sign", "-@0.1"], "--gn-sign"),
        (["--gn-positive", "0.2:0.1"], "--gn-positive"),
        (["--gn-positive", "0.05:0.12", "--gn-sign", "-@0.1"], "--gn-sign"),
        (["--delta-b", "0.2", "--delta-c", "0.1"], "--delta-b"),
        (["--delta-c", "0.1", "--free", "a,q"], "--free"),
        (["--delta-c", "0.1", "--a", "-0.2"], "--a"),
        (["--delta-c", "0.1", "--bounds", "a=0:-0.3"], "--bounds"),
        (["--delta-c", "0.1", "--bounds", "pitch_z=9:11"], "--bounds"),
        (["--delta-c", "0.1", "--min-ligament", "-1"], "--min-ligament"),
        (["--delta-c", "0.1", "--layers", "0", "--free", "a,b"], "layers"),
    ],
)
def test_invalid_targets_exit_2_naming_the_flag(args, name, tmp_path):
    res = runner.invoke(
        app, ["design", *args, "--verify", "none", "--build", "--out", str(tmp_path / "o")]
    )
    assert res.exit_code == 2, res.output
    assert name in res.output and "Traceback" not in res.output
    assert not (tmp_path / "o").exists()


def test_other_free_variables_and_fixed_ones_are_honoured():
    targets = [value_target("delta_c", "--delta-c", "0.12")]
    base = Design(pores=10, layers=6, c=3.6)  # the FE data's radii: answers come inside it
    res = search(targets, _space(base, free=("a", "b", "c", "pitch_z")), verify="none")
    assert res["reachable"]
    for e in res["designs"]:
        assert (e["design"]["pores"], e["design"]["layers"]) == (10, 6)
        _assert_meets(e, targets)


def test_a_finite_space_is_screened_whole_and_once():
    """Layers and pores alone: every combination once (63 designs), not thousands of draws of
    the same few, each scored as the screen scores any candidate."""
    from metagen.search.inverse import _scores, _screen_search

    targets = [value_target("delta_c", "--delta-c", "0.15")]
    space = _space(Design(), free=("pores", "layers"))
    batches, scores = _screen_search(
        targets, space, PrinterProfile(), 0.2, np.random.default_rng(0)
    )
    (b,) = batches
    pairs = set(zip(b.pores.tolist(), b.layers.tolist(), strict=True))
    lo_p, hi_p = DEFAULT_BOUNDS["pores"]
    lo_l, hi_l = DEFAULT_BOUNDS["layers"]
    assert len(pairs) == len(b.pores) == (hi_p - lo_p + 1) * (hi_l - lo_l + 1)
    assert pairs == {(p, n) for p in range(lo_p, hi_p + 1) for n in range(lo_l, hi_l + 1)}
    assert np.array_equal(scores, _scores(b, targets, 0.2)[0], equal_nan=True)
    # a continuous variable beside them: sampled and refined, as before
    mixed, _ = _screen_search(
        targets, _space(Design(), free=("c", "layers")), PrinterProfile(), 0.2,
        np.random.default_rng(0),
    )  # fmt: skip
    assert len(mixed) > 1


def _target_text():
    num = st.one_of(
        st.floats(-1, 2).map(lambda v: f"{v:g}"),
        st.sampled_from(["", "x", "0.1+-", "0.1+-0.01", "1e400", "0.05±0.01"]),
    )
    return num


@settings(
    max_examples=int(os.environ.get("METAGEN_CLI_EXAMPLES", "4")),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(
    dc=st.one_of(st.none(), _target_text()),
    sign=st.one_of(
        st.none(),
        st.tuples(st.sampled_from(["+", "-", "0", "?"]), st.floats(-0.1, 1.2)).map(
            lambda t: f"{t[0]}@{t[1]:.3f}"
        ),
    ),
    free=st.sampled_from(["a,b,c", "a,c", "b", "c,pitch_z", "a,b,c,layers", "zz"]),
)
def test_random_targets_through_the_cli_answer_without_traceback(dc, sign, free, tmp_path):
    args = ["design", "--free", free, "--verify", "none", "--json"]
    if dc is not None:
        args += ["--delta-c", dc]
    if sign is not None:
        args += ["--gn-sign", sign]
    res = runner.invoke(app, args)
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert "Traceback" not in res.output
    assert res.exit_code in (0, 1, 2), res.output
    if res.exit_code in (0, 1):
        r = json.loads(res.stdout)
        assert "nan" not in res.stdout.lower().replace("nanmedian", "")
        assert r["reachable"] is (res.exit_code == 0)
        for e in r["designs"]:
            assert not e["printability"]["errors"]
            Design(**e["design"])
    else:
        assert res.output.startswith("metagen: error:") and math.isfinite(len(res.output))


def test_a_cached_calibration_re_predicts_the_winner_and_both_answers_are_shown(monkeypatch):
    import metagen.calibration as cal

    def fake_params_for(design, source="auto", **kw):
        # what the cache would give: the mapped constants with a stiffer hinge
        p = params_from_design(design).with_overrides(kb=1.3 * params_from_design(design).kb)
        return p, {"requested": source, "used": "fe-anchored"}

    monkeypatch.setattr(cal, "params_for", fake_params_for)
    targets = [value_target("delta_c", "--delta-c", "0.12")]
    res = search(targets, _space(Design()), verify="none")
    e = res["designs"][0]
    assert e["calibrated"]["used"] == "fe-anchored"
    mapped, fe = e["prediction"], e["calibrated"]["prediction"]
    assert fe["model"]["constants"]["kb_N_m"] == pytest.approx(
        1.3 * mapped["model"]["constants"]["kb_N_m"]
    )
    assert set(e["calibrated"]["margins"]) == {t.key for t in targets}


def _delta_c_012():
    return search([value_target("delta_c", "--delta-c", "0.12")], _space(Design()), verify="none")


@pytest.fixture(scope="module")
def delta_c_012(shared):
    """One search (delta_c 0.12 over a, b, c, nothing calibrated) that several tests read."""
    return shared("search_delta_c_012", _delta_c_012)


def test_without_a_calibration_the_entry_says_how_to_get_one(delta_c_012):
    c = delta_c_012["designs"][0]["calibrated"]
    assert c["used"] is None and "metagen calibrate" in c["reason"]


def test_a_shown_design_carries_the_whole_prediction_predict_prints(delta_c_012):
    """Candidates are ranked on their onsets alone (no G_n sweep where no target asks a
    sign); what is shown has predict's whole sweep, the same numbers a fresh one gives."""
    from metagen.search.inverse import forward

    targets = [value_target("delta_c", "--delta-c", "0.12")]
    for e in delta_c_012["designs"]:
        assert "_sweep" not in e
        fresh, _ = forward(Design(**e["design"]), targets)
        assert len(e["prediction"]["moduli"]) == len(fresh["moduli"]) > 40
        assert e["prediction"]["moduli"] == fresh["moduli"]
        assert e["prediction"]["regimes"] == fresh["regimes"]


def test_every_design_says_how_far_the_mapping_error_moves_its_onsets(delta_c_012):
    for e in delta_c_012["designs"]:
        band = e["uncertainty"]
        for key in ("delta_b", "delta_c"):
            if band[key] is None:  # more than a tenth of the draws have none: said so
                assert key in band["note"]
                continue
            lo, hi = band[key]
            assert lo < e["screen"][key] < hi  # the nominal value inside its band
        assert "predictive uncertainty" in band["why"]
    from metagen.model import params_from_design
    from metagen.model.band import onset_band

    assert onset_band(params_from_design(Design()))["delta_b"] is None  # the paper's: no band
