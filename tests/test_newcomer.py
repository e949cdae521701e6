"""What a newcomer tripped over in the first hour (issue 8): each defect, through the CLI."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from metagen.api import build
from metagen.cli import app
from metagen.design import Design
from metagen.errors import ParameterError
from metagen.part.printability import mesh_stats

runner = CliRunner()
FAST = ("--no-png", "--format", "stl", "--tolerance", "0.1")


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def _walk(obj, path=""):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _walk(v, f"{path}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _walk(v, f"{path}[{i}]")
    else:
        yield path, obj


# ----------------------------------------------------------- every accepted layer count
@pytest.mark.parametrize("command", ["build", "predict", "test"])
def test_one_layer_is_answered_by_every_command(tmp_path, command):
    extra = FAST if command == "build" else ()
    out = ("--out", tmp_path) if command != "predict" else ()
    delta = ("--delta", "0:0.2:0.05") if command != "build" else ()
    res = run(command, "--layers", 1, *extra, *out, *delta)
    assert res.exit_code == 0, res.output
    assert "Traceback" not in res.output and "nan" not in res.output.lower()
    if command == "build":
        rep = json.loads((tmp_path / "part.json").read_text())
        assert "error" not in rep["prediction"], rep["prediction"]


def test_a_failed_prediction_never_costs_the_part(tmp_path, monkeypatch):
    import metagen.model

    def broken(*a, **k):
        raise RuntimeError("solver exploded on purpose")

    monkeypatch.setattr(metagen.model, "predict", broken)
    res = run("build", *FAST, "--out", tmp_path)
    assert res.exit_code == 0, res.output
    assert "NO PREDICTION" in res.output and "exploded" in res.output
    rep = json.loads((tmp_path / "part.json").read_text())
    assert "exploded" in rep["prediction"]["error"]
    assert (tmp_path / "part.stl").stat().st_size > 0


# ------------------------------------------------------------------------ no bare NaN
@pytest.mark.parametrize("flags", [["--c", 4], ["--pores", 6]])
def test_designs_without_an_onset_say_why(tmp_path, flags):
    res = run("predict", *flags, "--json")
    assert res.exit_code == 0, res.output
    pr = json.loads(res.output)
    for path, value in _walk(pr):
        assert not (isinstance(value, float) and not math.isfinite(value)), path
    for key in ("delta_b", "delta_c", "twist_coefficient"):
        if pr[key] is None:
            assert pr["reasons"][key], key
    text = run("predict", *flags)
    assert text.exit_code == 0 and "nan" not in text.output.lower()
    built = run("build", *flags, *FAST, "--out", tmp_path)
    assert built.exit_code == 0, built.output
    assert "nan" not in built.output.lower()


# -------------------------------------------------------- the report is true of the file
def _reloaded_stats(path):
    mesh = trimesh.load(str(path), force="mesh", process=False)
    mesh.merge_vertices(digits_vertex=6)
    return mesh_stats(mesh)


@pytest.mark.parametrize(
    "flags",
    [[], ["--clamp-height", 0.4], ["--layers", 2, "--pores", 5, "--c", 3.5], ["--no-clamps"]],
)
def test_the_report_is_true_of_the_file_as_written(tmp_path, flags):
    res = run("build", "--no-png", "--tolerance", 0.1, *flags, "--out", tmp_path)
    assert res.exit_code == 0, res.output
    rep = json.loads((tmp_path / "part.json").read_text())
    for ext in ("stl", "3mf"):
        s = _reloaded_stats(tmp_path / f"part.{ext}")
        m = rep["mesh"]
        assert (s.genus, s.bodies, s.cavities) == (m["genus"], m["bodies"], m["cavities"])
        assert s.watertight == m["watertight"] and s.triangles == m["triangles"]
        assert s.volume_mm3 == pytest.approx(m["volume_mm3"], rel=1e-6)
        np.testing.assert_allclose(s.bbox_min, m["bbox_min"], atol=1e-4)


def test_the_part_stands_on_the_build_plate(tmp_path):
    res = run("build", *FAST, "--out", tmp_path)
    assert res.exit_code == 0
    mesh = trimesh.load(str(tmp_path / "part.stl"), force="mesh")
    lo, hi = mesh.bounds
    assert lo[2] == 0.0
    assert hi[2] == pytest.approx(Design().total_height, abs=1e-4)
    assert abs(lo[0] + hi[0]) < 0.2 and abs(lo[1] + hi[1]) < 0.2
    rep = json.loads((tmp_path / "part.json").read_text())
    assert rep["frame"]["z_offset_mm"] == pytest.approx(-Design().z_bottom, abs=1e-5)


@pytest.mark.parametrize("h", [1e-9, 1e-6, 0.01])
def test_clamps_too_thin_to_exist_are_bad_input(tmp_path, h):
    res = run("build", *FAST, "--clamp-height", h, "--out", tmp_path / "o")
    assert res.exit_code == 2, res.output
    assert "clamp_height" in res.output and not (tmp_path / "o").exists()


def test_clamps_thinner_than_the_printer_takes_are_a_printability_error(tmp_path):
    res = run("build", *FAST, "--clamp-height", 0.1, "--out", tmp_path / "o")
    assert res.exit_code == 2, res.output
    assert "clamp" in res.output and "will not print" in res.output
    res = run("build", *FAST, "--clamp-height", 0.3, "--out", tmp_path / "w")
    assert res.exit_code == 0 and "clamp" in res.output


def test_a_thin_shell_wall_is_a_printability_error(tmp_path):
    res = run("build", *FAST, "--r-inner", 12.35, "--c", 3, "--out", tmp_path / "o")
    assert res.exit_code == 2, res.output
    assert "shell" in res.output


# ----------------------------------------------------------------- model overrides
@pytest.mark.parametrize(
    "flag,value",
    [
        ("--k", 1e-320),
        ("--k", 1e-30),
        ("--k", 1e300),
        ("--arm-radius", 1e160),
        ("--arm-radius", 1e150),
        ("--youngs", 1e300),
        ("--kb", 1e-300),
    ],
)
@pytest.mark.parametrize("command", ["predict", "build"])
def test_extreme_constants_are_refused_naming_the_flag(tmp_path, command, flag, value):
    extra = (*FAST, "--out", tmp_path) if command == "build" else ()
    res = run(command, flag, value, *extra)
    assert res.exit_code == 2, res.output
    assert flag in res.output and "Traceback" not in res.output
    assert not any(tmp_path.iterdir())


def test_youngs_is_reported_in_the_users_unit():
    res = run("predict", "--youngs", -1)
    assert res.exit_code == 2
    assert "--youngs = -1" in res.output and "MPa" in res.output
    assert "-1000000" not in res.output


# ------------------------------------------------------------------ templates, printers
def test_a_template_that_is_not_utf8_names_the_file(tmp_path):
    path = tmp_path / "t.toml"
    path.write_bytes(b"\xff\xfe")
    for args in (["build", "--template", path], ["build", "--printer", path]):
        res = run(*args, *FAST, "--out", tmp_path / "o")
        assert res.exit_code == 2, res.output
        assert "t.toml" in res.output and "UTF-8" in res.output


def test_an_unknown_printer_is_called_a_printer():
    res = run("build", "--printer", "nosuch")
    assert res.exit_code == 2 and "--printer" in res.output and "template" not in res.output


@pytest.mark.parametrize("command", ["build", "predict", "test"])
@pytest.mark.parametrize("line", ["kb = -1", "alpha = nan", "youngs = inf"])
def test_every_command_reads_the_templates_model_table(tmp_path, command, line):
    path = tmp_path / "m.toml"
    path.write_text(f"[model]\n{line}\n")
    res = run(command, "--template", path, *(FAST if command == "build" else ()))
    assert res.exit_code == 2, res.output
    key = line.split()[0]
    assert f"model.{key}" in res.output and "m.toml" in res.output


def test_build_and_predict_give_one_answer_for_one_template(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text("[model]\nkb = 4.2e-4\n")
    res = run("build", "--template", path, *FAST, "--out", tmp_path)
    assert res.exit_code == 0, res.output
    built = json.loads((tmp_path / "part.json").read_text())["prediction"]
    predicted = json.loads(run("predict", "--template", path, "--json").output)
    assert built["model"]["constants"]["kb_N_m"] == 4.2e-4
    assert built["delta_b"] == predicted["delta_b"]


def test_a_template_with_c_and_min_beam_is_refused(tmp_path):
    path = tmp_path / "both.toml"
    path.write_text("c = 4.5\nmin_beam = 0.8\n")
    res = run("build", "--template", path, *FAST)
    assert res.exit_code == 2 and "min_beam" in res.output and "both.toml" in res.output


# ----------------------------------------------------------------------- the API
def test_api_strategy_errors_are_parameter_errors():
    with pytest.raises(ParameterError, match="strategy"):
        build(Design(tolerance=0.1), strategy="bogus")


@pytest.mark.parametrize("tolerance", [0.05, 0.1])
def test_the_naive_baseline_is_sound_where_manifold3d_3_left_half_pores_open(tolerance):
    # 2 layers: the clamp union's plane held a half pore's equator edges exactly, and
    # manifold3d 3.x left those half pores open (genus 35, not 33); the docstring says so
    assert "2, 16 and 17 layers" in build.__doc__
    d = Design(layers=2, tolerance=tolerance)
    naive = build(d, strategy="naive").stats
    assert naive.genus == d.expected_genus == 33
    assert naive.watertight and naive.bodies == 1


# -------------------------------------------------------------------- messages
def test_a_huge_delta_range_gets_a_one_line_message():
    res = run("predict", "--delta", "-0.0001:0.9998:0.0001")
    assert res.exit_code == 2
    assert len(res.output) < 400 and res.output.count("\n") <= 1, res.output
    assert "-0.0001" in res.output


def test_a_bad_delta_value_is_shown_as_the_user_wrote_it():
    res = run("predict", "--delta", "2")
    assert res.exit_code == 2 and "np.float64" not in res.output and "2" in res.output


def test_an_internal_error_is_one_line_and_leaves_nothing(tmp_path, monkeypatch):
    import metagen.api

    def boom(*a, **k):
        raise ZeroDivisionError("on purpose")

    monkeypatch.setattr(metagen.api, "build", boom)
    out = tmp_path / "new" / "deeper"
    res = run("build", "--layers", 3, "--out", out)
    assert res.exit_code == 1
    assert "Traceback" not in res.output and res.output.count("\n") == 1
    assert "ZeroDivisionError" in res.output and "layers=3" in res.output
    assert "--debug" in res.output and "METAGEN_DEBUG" in res.output
    assert not (tmp_path / "new").exists()
    # with --debug the exception itself comes through
    res = run("--debug", "build", "--out", out)
    assert isinstance(res.exception, ZeroDivisionError)
    from metagen.cli import common

    common.DEBUG["on"] = False


def test_a_closed_pipe_ends_quietly():
    cmd = f"{sys.executable} -m metagen.cli predict --delta 0:0.25:0.005 | head -1"
    proc = subprocess.run(
        ["bash", "-o", "pipefail", "-c", cmd], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""


def test_nothing_stray_on_stderr_without_a_terminal(tmp_path):
    env = {**os.environ, "COLUMNS": "100"}
    proc = subprocess.run(
        [sys.executable, "-m", "metagen.cli", "test", "--delta", "0:0.2:0.1", "--out", tmp_path],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""


# ------------------------------------------------------------------------ help
def _flat(text: str) -> str:
    """Help text without rich's box and line wrapping."""
    return " ".join(text.replace("\u2502", " ").split())


def test_help_shows_defaults_and_no_value_for_flags():
    out = run("build", "--help").output
    flat = _flat(out)
    for needle in ("[default: 4]", "[default: -0.21]", "[default: 0.05]", "[default: part]"):
        assert needle in flat, needle
    for needle in ("--no-png", "--no-clamps", "--no-force"):
        assert needle in out, needle
    for line in out.splitlines():
        if "--json" in line or "--force" in line or "--no-png" in line:
            assert "<bool>" not in line, line
    assert "FILE" in run("check", "--help").output


@pytest.mark.parametrize(
    "command", ["", "build", "predict", "test", "check", "bench", "calibrate", "design", "map"]
)
def test_no_flag_shows_a_value_in_help(command):
    # typer 0.29 writes "<bool>" beside a flag unless its metavar is blank, --help included
    out = run(*([command] if command else []), "--help").output
    assert "--help" in out
    assert "<bool>" not in out


@pytest.mark.parametrize(
    "command", ["build", "predict", "test", "check", "bench", "calibrate", "design", "map"]
)
def test_help_writes_defaults_as_typer_does_elsewhere(command):
    # typer wraps a string default in parentheses, "[default: (4)]"; every default here
    # reads "[default: 4]" as typer prints a real one
    flat = _flat(run(command, "--help").output)
    assert "[default: (" not in flat
    assert "[default:" in flat
