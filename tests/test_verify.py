"""FE in the loop: metagen design answers by the FE tier's verdict, not the cheap tier's.

Most tests stand the FE calibration in with constants of a known error (a real calibration
costs 7-15 s a design here); one runs the real FE tier end to end."""

from dataclasses import replace

import pytest
from typer.testing import CliRunner

import metagen.calibration as calibration
from metagen.cli import app
from metagen.design import Design
from metagen.model import params_from_design
from metagen.search import verify as fe_verify
from metagen.search.inverse import DEFAULT_BOUNDS, Space, forward, search, value_target

runner = CliRunner()


def _space(free=("a", "b", "c"), **fixed_kw) -> Space:
    d = {**Design().to_dict(), **fixed_kw}
    fixed = {k: d[k] for k in ("a", "b", "c", "pores", "layers", "pitch_z", "r_outer", "r_inner")}
    fixed = {k: v for k, v in fixed.items() if k not in free}
    fixed["clamp_height"] = d["clamp_height"]
    return Space(free, DEFAULT_BOUNDS, fixed, {"tolerance": d["tolerance"], "clamps": d["clamps"]})


def _stand_in(monkeypatch, kb_factor: float):
    """The FE tier stood in: its constants are the surrogate's with k_b times
    ``kb_factor`` (1: FE agrees with the cheap tier); nothing is meshed."""
    calls = []

    def params_for(design, source="auto", **kw):
        calls.append(design)
        p = params_from_design(design)
        p = replace(p, kb=p.kb * kb_factor, source={**p.source, "kb": "fe-anchored (stand-in)"})
        cal = {"level": fe_verify.LEVEL, "cached": True}
        return p, {"used": "fe-anchored", "calibration": cal}

    monkeypatch.setattr(calibration, "params_for", params_for)
    monkeypatch.setattr(fe_verify, "calibrate_all", lambda designs, *a, **k: {})
    return calls


TARGETS = [
    value_target("delta_b", "--delta-b", "0.02"),
    value_target("delta_c", "--delta-c", "0.15"),
]


def test_a_returned_design_meets_its_targets_under_its_fe_prediction(monkeypatch):
    calls = _stand_in(monkeypatch, 1.0)
    res = search(TARGETS, _space())
    assert res["verified"] and res["reachable"]
    assert len(calls) == 3  # the best three distinct candidates, each verified
    for e in res["designs"]:
        assert e["verified"] is True and e["meets_targets"]
        assert all(m["met"] for m in e["fe"]["margins"].values())
        assert "FE-verified" in e["verdict"]
        assert e["cheap_tier"]["meets_targets"] in (True, False)


def test_a_design_the_fe_tier_rejects_is_not_returned_as_meeting(monkeypatch):
    """With FE's k_b four times the cheap tier's every candidate's delta_b moves out of its
    tolerance: the answer is exit 1, the nearest verified design and what binds."""
    _stand_in(monkeypatch, 4.0)
    res = search(TARGETS, _space())
    assert not res["reachable"]
    assert res["binding"]["constraint"] == "fe"
    (near,) = res["designs"]
    assert near["verified"] and not near["meets_targets"]
    assert near["cheap_tier"]["meets_targets"]
    assert "fe-anchored" in near["verdict"]
    out = runner.invoke(app, ["design", "--delta-b", "0.02", "--delta-c", "0.15"])
    assert out.exit_code == 1, out.output
    assert "UNREACHABLE" in out.output and "FE-verified" in out.output


def test_an_unreachable_target_exits_1_with_the_reason(monkeypatch):
    _stand_in(monkeypatch, 30.0)  # FE's hinges 30x stiffer than the cheap tier's
    out = runner.invoke(app, ["design", "--delta-b", "0.01", "--json"])
    assert out.exit_code == 1
    assert '"reachable": false' in out.output


def test_unverified_answers_say_so_and_never_leave_the_fe_data():
    res = search(TARGETS, _space(), verify="none")
    assert res["verified"] is False and res["search"]["verify"] == "none"
    assert all(e["verified"] is False and not e["extrapolation"] for e in res["designs"])
    # radii the FE data never had: every candidate is outside it, none is returned unverified
    far = search(TARGETS, _space(r_outer=15.0, r_inner=9.0), verify="none")
    assert far["designs"] == [] and not far["reachable"]
    out = runner.invoke(
        app, ["design", "--delta-b", "0.02", "--delta-c", "0.15", "--verify", "none"]
    )
    assert "UNVERIFIED" in out.output


def test_the_real_fe_tier_verifies_the_answer(monkeypatch):
    """One search through the real FE tier (meshed, solved, one candidate): whatever it
    answers is what a fresh fe-anchored prediction of its design says. At the coarse mesh:
    the level is a name passed down one path, and the default level's two meshes (the
    anchor's alone 16 s of CPU here) are run for real by test_tiers' calibration."""
    monkeypatch.setattr(fe_verify, "LEVEL", "coarse")
    res = search(
        [value_target("delta_b", "--delta-b", "0.01+-0.004")],
        _space(layers=2),  # two layers: half the paper's part to mesh, inside the FE data
        top=1,
        verify_top=1,
    )
    (e,) = res["designs"]
    assert e["verified"] is True
    assert e["fe"]["calibration"]["level"] == e["fe"]["level"] == fe_verify.LEVEL
    d = Design(**e["design"])
    p, info = calibration.params_for(d, "fe-anchored", level=fe_verify.LEVEL)
    assert info["calibration"]["cached"]  # the search calibrated it; this reads the cache
    met = all(m["met"] for m in forward(d, res_targets(res), params=p)[1].values())
    assert met == e["meets_targets"] == res["reachable"]


def test_a_design_asked_for_twice_is_calibrated_once(monkeypatch):
    """The anchor among the candidates (the search returned the paper's design): one
    calibration, both counted as computed now, its failure reported for both."""
    seen = []

    def fake(payload):
        seen.append(payload["design"])
        return {"error": "gmsh could not mesh it" if payload["design"]["layers"] == 3 else None}

    import metagen.fe.forked as forked

    monkeypatch.setattr(fe_verify, "_calibrate", fake)
    monkeypatch.setattr(forked, "cores", lambda: 1)  # here, in order (the stand-in is here)
    monkeypatch.setattr(calibration, "fe_calibration", lambda *a, **k: None)  # nothing cached
    paper, three = Design(), Design(layers=3)
    failed = fe_verify.calibrate_all([paper, three, paper, three], "coarse")
    assert seen == [paper.to_dict(), three.to_dict()]
    assert fe_verify.calibrate_all.computed == {0, 1, 2, 3}
    assert failed == {1: "gmsh could not mesh it", 3: "gmsh could not mesh it"}


def res_targets(res):
    return [
        value_target(t["kind"], "--delta-b", f"{t['value']}+-{t['tol']}") for t in res["targets"]
    ]


@pytest.mark.parametrize("mode", ["fe", "none"])
def test_the_json_says_whether_each_design_was_verified(monkeypatch, mode):
    _stand_in(monkeypatch, 1.0)
    out = runner.invoke(
        app, ["design", "--delta-b", "0.02", "--delta-c", "0.15", "--verify", mode, "--json"]
    )
    import json

    r = json.loads(out.output)
    assert r["verified"] is (mode == "fe")
    assert all(e["verified"] is (mode == "fe") for e in r["designs"])
    for key in ("designs", "targets", "reachable", "candidates_evaluated", "search", "binding"):
        assert key in r
