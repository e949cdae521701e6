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
