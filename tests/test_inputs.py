"""Bad input gets a clear answer, the same through the CLI, a template and the API; outputs
are atomic and reproducible."""

import json
import os
import stat

import pytest
from typer.testing import CliRunner

from metagen.cli import app
from metagen.design import Design
from metagen.errors import ParameterError
from metagen.io.templates import template_design

runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


# (CLI flags, the same as template TOML lines, the same as API keywords, what the message names)
TABLE = [
    (["--c", "nan"], "c = nan", {"c": float("nan")}, "c"),
    (["--c", "inf"], "c = inf", {"c": float("inf")}, "c"),
    (["--r-outer", "-12.5"], "r_outer = -12.5", {"r_outer": -12.5}, "r_outer"),
    (["--r-inner", "0"], "r_inner = 0.0", {"r_inner": 0.0}, "r_inner"),
    (["--pitch-z", "0"], "pitch_z = 0.0", {"pitch_z": 0.0}, "pitch_z"),
    (["--clamp-height", "-3"], "clamp_height = -3.0", {"clamp_height": -3.0}, "clamp_height"),
    (["--r-inner", "12.5"], "r_inner = 12.5", {"r_inner": 12.5}, "r_inner"),
    (["--r-inner", "20"], "r_inner = 20.0", {"r_inner": 20.0}, "r_inner"),
    (["--pores", "2"], "pores = 2", {"pores": 2}, "pores"),
    (["--layers", "0"], "layers = 0", {"layers": 0}, "layers"),
    (["--layers", "1000000"], "layers = 1000000", {"layers": 1000000}, "layers"),
    (["--c", "6"], "c = 6.0", {"c": 6.0}, "c"),
    (["--a", "0.5", "--b", "0.5"], "a = 0.5\nb = 0.5", {"a": 0.5, "b": 0.5}, "a, b"),
    (["--tolerance", "0"], "tolerance = 0.0", {"tolerance": 0.0}, "tolerance"),
    (["--tolerance", "-1"], "tolerance = -1.0", {"tolerance": -1.0}, "tolerance"),
    (["--tolerance", "1e-6"], "tolerance = 1e-6", {"tolerance": 1e-6}, "tolerance"),
    (["--min-beam", "0"], "min_beam = 0.0", {"min_beam": 0.0}, "min_beam"),
]


@pytest.mark.parametrize("flags,toml,kwargs,name", TABLE)
def test_cli_refuses_with_status_2_and_writes_nothing(tmp_path, flags, toml, kwargs, name):
    out = tmp_path / "out"
    res = run("build", *flags, "--out", out)
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output and "expected" in res.output and name in res.output
    assert not out.exists()


@pytest.mark.parametrize("flags,toml,kwargs,name", TABLE)
def test_template_refuses_naming_file_and_key(tmp_path, flags, toml, kwargs, name):
    path = tmp_path / "t.toml"
    path.write_text(toml + "\n")
    with pytest.raises(ParameterError) as err:
        template_design(str(path))
    msg = str(err.value)
    assert str(path) in msg and name.split(",")[0] in msg


@pytest.mark.parametrize("flags,toml,kwargs,name", TABLE)
def test_api_refuses_with_parameter_error(flags, toml, kwargs, name):
    with pytest.raises(ParameterError) as err:
        Design(**kwargs)
    assert err.value.name == name


@pytest.mark.parametrize(
    "args,expected",
    [
        (["--layers", "four"], "an integer"),
        (["--c", "big"], "a number"),
        (["--pores", "8.5"], "an integer"),
        (["--c=big"], "a number"),
    ],
)
def test_strings_where_numbers_go(tmp_path, args, expected):
    res = run("build", *args, "--out", tmp_path / "o")
    assert res.exit_code == 2 and "Traceback" not in res.output
    opt, value = args if len(args) == 2 else args[0].split("=")
    assert f"metagen: error: invalid {opt} = '{value}': expected {expected}." in res.output
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "args,needle",
    [
        (["design", "--top", "0"], "--top = '0': expected an integer in [1, 20]"),
        (["design", "--verify", "all"], "--verify = 'all': expected one of fe, none"),
        (["bench", "model", "--repeats", "0"], "--repeats = '0': expected an integer >= 1"),
        (["map", "--tier", "exact"], "--tier = 'exact': expected one of screen, fe"),
        (["predict", "--a", "0.1", "--a", "x"], "--a = 'x': expected a number"),  # the last one
    ],
)  # fmt: skip
def test_a_setting_that_does_not_parse_is_named_with_its_value_and_range(args, needle):
    """Every command answers a value of the wrong type or outside its range as metagen answers
    any bad value: the option, the value given, what it had to be (typer 0.29 drops the
    value: "Input should be greater than or equal to 1")."""
    res = run(*args)
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert f"metagen: error: invalid {needle}." in res.output, res.output


@pytest.mark.parametrize("value", ["'four'", "true", "[4]"])
def test_template_wrong_types(tmp_path, value):
    path = tmp_path / "t.toml"
    path.write_text(f"layers = {value}\n")
    with pytest.raises(ParameterError) as err:
        template_design(str(path))
    assert "layers" in str(err.value) and "an integer" in str(err.value)


@pytest.mark.parametrize(
    "text,needle",
    [
        ("layers = = 4\n", "valid TOML"),
        ("colour = 'red'\n", "'colour'"),
        ("[model]\nstiffness = 3.0\n", "'model.stiffness'"),
    ],
)
def test_template_syntax_and_unknown_keys_through_the_cli(tmp_path, text, needle):
    path = tmp_path / "t.toml"
    path.write_text(text)
    res = run("build", "--template", path, "--out", tmp_path / "o")
    assert res.exit_code == 2 and needle in res.output and str(path) in res.output
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("name", ["../x", "a/b", "..", ".hidden", "a\\b", "", "x" * 200])
def test_names_never_escape_the_output_folder(tmp_path, name):
    res = run("build", "--name", name, "--out", tmp_path / "o", "--no-png")
    assert res.exit_code == 2, res.output
    assert not (tmp_path / "o").exists() and not (tmp_path / "x.stl").exists()


def test_out_that_cannot_be_created_or_written(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = run("build", "--no-png", "--tolerance", 0.2, "--out", blocker / "sub")
    assert res.exit_code == 1 and "cannot create" in res.output
    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(stat.S_IRUSR | stat.S_IXUSR)
        res = run("build", "--no-png", "--tolerance", 0.2, "--out", ro)
        assert res.exit_code == 1 and "not writable" in res.output


def test_a_kernel_failure_exits_1(tmp_path, monkeypatch):
    from metagen.errors import GeometryError
    from metagen.part import carve

    def broken(design):
        raise GeometryError("the boolean kernel failed while carving the pores: test")

    monkeypatch.setitem(carve.STRATEGIES, "symmetric", broken)
    res = run("build", "--no-png", "--out", tmp_path)
    assert res.exit_code == 1 and "kernel failed" in res.output and "Traceback" not in res.output
    assert not any(tmp_path.iterdir())


def test_an_export_that_fails_midway_leaves_the_old_files_intact(tmp_path, monkeypatch):
    assert run("build", "--no-png", "--tolerance", 0.2, "--out", tmp_path).exit_code == 0
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    from metagen.io import meshfiles

    def fail(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(meshfiles, "threemf_bytes", fail)
    res = run("build", "--no-png", "--tolerance", 0.1, "--out", tmp_path)
    assert res.exit_code != 0
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_a_write_that_fails_midway_leaves_no_partial_file(tmp_path, monkeypatch):
    assert run("build", "--no-png", "--tolerance", 0.2, "--out", tmp_path).exit_code == 0
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    from metagen.io import atomic

    real = atomic.os.replace
    calls = []

    def flaky(src, dst):
        calls.append(dst)
        if len(calls) == 2:  # the second file's rename fails, as a full disk would
            raise OSError(28, "No space left on device")
        real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", flaky)
    res = run("build", "--no-png", "--tolerance", 0.1, "--out", tmp_path)
    assert res.exit_code == 1 and "cannot write" in res.output
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert set(after) == set(before)  # no temporary left behind
    for name, data in after.items():  # every file is whole: the old one or the new one
        assert data == before[name] or name == os.path.basename(str(calls[0]))


def test_same_inputs_give_identical_files(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        assert run("build", "--tolerance", 0.1, "--out", d).exit_code == 0
    for ext in ("stl", "3mf", "png"):
        assert (a / f"part.{ext}").read_bytes() == (b / f"part.{ext}").read_bytes()
    ja, jb = (json.loads((d / "part.json").read_text()) for d in (a, b))
    from metagen.io.report import VOLATILE_KEYS

    for j in (ja, jb):
        for key in VOLATILE_KEYS:  # the documented volatile fields
            j.pop(key)
        j["files"] = [os.path.basename(f) for f in j["files"]]
    assert ja == jb


def _typed_options():
    """(command, option, a value it cannot take) for every number and choice option of every
    command, read from the commands themselves (a new option is covered when it is added)."""
    import enum

    import typer.main

    root = typer.main.get_command(app)
    for name, cmd in sorted(root.commands.items()):
        for p in cmd.params:
            opts = [o for o in getattr(p, "opts", []) if o.startswith("--")]
            kind = getattr(getattr(p, "type_descriptor", None), "annotation", None)
            type_name = getattr(getattr(p, "type", None), "name", "") or ""
            numeric = kind in (int, float) or type_name.split(" ")[0] in ("integer", "float")
            choice = (
                isinstance(kind, type) and issubclass(kind, enum.Enum)
            ) or type_name == "choice"
            if opts and (numeric or choice):
                yield name, opts[0], "1e" if numeric else "no-such-choice"


@pytest.mark.parametrize("command,option,value", list(_typed_options()))
def test_every_typed_option_names_a_value_it_cannot_take(command, option, value):
    res = run(command, option, value)
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    assert f"metagen: error: invalid {option} = '{value}': expected " in res.output, res.output
