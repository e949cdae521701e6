import json

import pytest
from typer.testing import CliRunner

from metagen.cli import app

runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_canonical_build_writes_everything(tmp_path):
    res = run("build", "--layers", 4, "--a", -0.21, "--b", 0.28, "--out", tmp_path)
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["part.3mf", "part.json", "part.png", "part.stl"]
    rep = json.loads((tmp_path / "part.json").read_text())
    assert rep["mesh"]["genus"] == 49 and rep["mesh"]["watertight"]
    assert rep["mesh"]["winding_consistent"]
    assert rep["derived"]["h0"] == pytest.approx(40.1)
    assert rep["printability"]["verdict"] == "warning"
    assert {"geometry", "export"} <= set(rep["timings_s"])
    assert rep["metagen_version"]
    assert (tmp_path / "part.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "genus 49" in res.output


def test_format_and_name_and_template(tmp_path):
    res = run(
        "build",
        "--template",
        "circular",
        "--format",
        "stl",
        "--no-png",
        "--tolerance",
        0.1,
        "--out",
        tmp_path,
        "--name",
        "ctrl",
    )
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ctrl.json", "ctrl.stl"]
    rep = json.loads((tmp_path / "ctrl.json").read_text())
    assert rep["design"]["a"] == 0.0 and rep["design"]["tolerance"] == 0.1


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--c", 6.0], "c"),
        (["--a", 0.5, "--b", 0.5], "a, b"),
        (["--r-inner", 13.0], "r_inner"),
        (["--layers", 0], "layers"),
        (["--pores", 2], "pores"),
        (["--tolerance", 0], "tolerance"),
        (["--layers", 16], "at most 15 layers"),
        (["--name", "../evil"], "--name"),
        (["--name", "a/b"], "--name"),
        (["--c", 4.0, "--min-beam", 0.8], "only one"),
        (["--min-beam", 0.6], "will not print"),
        (["--template", "nope"], "template"),
    ],
)
def test_bad_input_exits_2_without_traceback_or_files(tmp_path, args, needle):
    out = tmp_path / "out"
    res = run("build", *args, "--out", out)
    assert res.exit_code == 2, res.output
    assert needle in res.output
    assert "Traceback" not in res.output
    assert not out.exists() or not any(out.iterdir())


def test_force_writes_an_unprintable_part(tmp_path):
    res = run(
        "build", "--min-beam", 0.6, "--force", "--no-png", "--tolerance", 0.1, "--out", tmp_path
    )
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "part.json").read_text())
    assert rep["printability"]["verdict"] == "error"


def test_failed_rebuild_keeps_the_old_outputs(tmp_path):
    assert run("build", "--no-png", "--tolerance", 0.1, "--out", tmp_path).exit_code == 0
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    res = run("build", "--no-png", "--c", 6.0, "--out", tmp_path)
    assert res.exit_code == 2
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_unwritable_out_exits_1(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    res = run("build", "--no-png", "--tolerance", 0.1, "--out", blocker / "sub")
    assert res.exit_code == 1
    assert "cannot create" in res.output and "Traceback" not in res.output


def test_help_and_version():
    assert run("--help").exit_code == 0
    assert "metagen" in run("--version").output


def test_predict_json_has_the_stable_keys():
    res = run("predict", "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    for key in (
        "delta_b",
        "delta_c",
        "delta_b_formula",
        "delta_c_formula",
        "twist_coefficient",
        "twist_coefficient_formula",
        "moduli",
        "regimes",
    ):
        assert key in out
    assert {"delta", "G_n_over_Y", "G_s_over_Y"} <= set(out["moduli"][0])
    assert all(r["G_n_sign"] in "-0+" and r["from"] <= r["to"] for r in out["regimes"])
    assert out["model"]["extrapolation"] is False and out["solver"]["converged"]
    assert len(out["moduli"]) == 51 and out["moduli"][-1]["delta"] == pytest.approx(0.25)


def test_predict_delta_list_range_and_overrides():
    res = run("predict", "--json", "--delta", "0.05,0.13")
    assert [m["delta"] for m in json.loads(res.output)["moduli"]] == [0.05, 0.13]
    res = run("predict", "--json", "--delta", "0:0.02:0.01", "--kb", 4.2e-4, "--youngs", 3.0)
    out = json.loads(res.output)
    assert [m["delta"] for m in out["moduli"]] == [0.0, 0.01, 0.02]
    assert out["model"]["constants"]["kb_N_m"] == 4.2e-4
    assert out["model"]["source"]["kb"] == "override"
    assert out["delta_b"] < 0.0127  # softer hinges buckle sooner


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--k", -5], "--k"),
        (["--alpha", 0.9], "--alpha"),
        (["--delta", "1.2"], "delta"),
        (["--delta", "0:0.2:-1"], "--delta"),
        (["--delta", "abc"], "--delta"),
        (["--method", "magic"], "--method"),
        (["--c", 7.0], "c"),
    ],
)
def test_predict_bad_input_exits_2(args, needle):
    res = run("predict", *args)
    assert res.exit_code == 2, res.output
    assert needle in res.output and "Traceback" not in res.output


def test_build_report_carries_the_prediction(tmp_path):
    res = run("build", "--no-png", "--format", "stl", "--tolerance", 0.1, "--out", tmp_path)
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "part.json").read_text())
    assert rep["prediction"]["delta_b"] == pytest.approx(0.0127, abs=3e-4)
    assert "delta_c" in res.output and "G_n" in res.output


def test_virtual_harness_writes_every_experiment(tmp_path):
    res = run("test", "--out", tmp_path, "--delta", "0:0.2:0.02")
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in (tmp_path / "part").iterdir())
    assert names == sorted(
        f"{e}.{x}"
        for e in ("compression", "fixed_gap", "fixed_load", "large_torsion")
        for x in ("csv", "png")
    )
    head = (tmp_path / "part" / "fixed_gap.csv").read_text().splitlines()[0]
    assert "G_n_over_Y" in head and "converged" in head and "residual_N_m" in head


def test_build_skips_the_model_for_very_tall_parts_and_says_so(tmp_path):
    res = run(
        "build",
        "--layers",
        201,
        "--force",
        "--no-png",
        "--format",
        "stl",
        "--tolerance",
        0.3,
        "--out",
        tmp_path,
    )
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "part.json").read_text())
    assert "skipped" in rep["prediction"] and "up to 200 layers" in rep["prediction"]["skipped"]
    assert rep["printability"]["verdict"] == "error"  # 201 layers do not fit the Form 2
