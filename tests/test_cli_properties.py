"""Random designs and settings thrown at every command, through the CLI (hypothesis): no
traceback, no hang, no bare NaN, nothing written on refusal, and a report that is true of the
file as written (the STL is reloaded and measured again)."""

import json
import math
import os
import time

import pytest
import trimesh
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from metagen.cli import app
from metagen.part.printability import mesh_stats

runner = CliRunner()
HANG_S = 60.0  # far beyond any answer; a call this slow is a hang, not a slow answer
QUICK = settings(
    max_examples=int(os.environ.get("METAGEN_CLI_EXAMPLES", "10")),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


def invoke(*args):
    t0 = time.perf_counter()
    res = runner.invoke(app, [str(a) for a in args])
    assert time.perf_counter() - t0 < HANG_S, args
    assert "Traceback" not in res.output, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    return res


def _num(lo, hi):
    """Anything a user might type: NaN, inf, huge, negative, not a number."""
    return st.one_of(
        st.floats(lo, hi),
        st.floats(allow_nan=True, allow_infinity=True),
        st.sampled_from(["nan", "-inf", "1e309", "abc", "0"]),
    )


PLAUSIBLE = {  # ranges where most designs are valid and many printable
    "--layers": st.integers(1, 6),
    "--a": st.floats(-0.3, 0.3),
    "--b": st.floats(-0.2, 0.35),
    "--c": st.floats(2.5, 4.8),
    "--pores": st.integers(5, 12),
    "--r-outer": st.floats(10.0, 15.0),
    "--r-inner": st.floats(6.0, 9.0),
    "--pitch-z": st.floats(8.0, 12.0),
    "--clamp-height": st.floats(0.5, 5.0),
    "--tolerance": st.floats(0.05, 0.2),
}
WILD = {
    "--layers": st.integers(-3, 1000),
    "--a": _num(-0.4, 0.4),
    "--b": _num(-0.3, 0.4),
    "--c": _num(2.0, 5.5),
    "--pores": st.integers(-2, 100),
    "--r-outer": _num(8.0, 20.0),
    "--r-inner": _num(4.0, 11.0),
    "--pitch-z": _num(6.0, 16.0),
    "--clamp-height": _num(0.0, 6.0),
    "--tolerance": _num(0.05, 0.3),
}
# two plausible draws to one wild one: the valid half of the space gets explored too
design_flags = st.one_of(
    st.fixed_dictionaries({}, optional=PLAUSIBLE),
    st.fixed_dictionaries({}, optional=PLAUSIBLE),
    st.fixed_dictionaries({}, optional=WILD),
)
model_flags = st.one_of(
    st.just({}),
    st.just({}),
    st.fixed_dictionaries(
        {},
        optional={
            "--k": st.one_of(st.floats(1e-3, 1e7), st.floats(-1e300, 1e300)),
            "--kb": st.one_of(st.floats(1e-7, 1e-1), st.floats(-1.0, 1e300)),
            "--alpha": st.floats(-1.0, 1.0),
            "--arm-radius": st.one_of(st.floats(0.5, 20.0), st.floats(-1.0, 1e200)),
            "--youngs": st.one_of(st.floats(0.5, 50.0), st.floats(-1.0, 1e300)),
        },
    ),
)


def _args(flags: dict) -> list:
    out = []
    for k, v in flags.items():
        out += [k, v]
    return out


def _walk(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _walk(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _walk(v)
    else:
        yield obj


@QUICK
@given(flags=design_flags, model=model_flags)
def test_build_answers_any_design(tmp_path_factory, flags, model):
    out = tmp_path_factory.mktemp("b")
    res = invoke("build", *_args(flags), *_args(model), "--no-png", "--out", out / "o")
    assert res.exit_code in (0, 1, 2), res.output
    event(f"build exit {res.exit_code}")
    if res.exit_code != 0:
        assert not (out / "o").exists(), res.output
        return
    assert "nan" not in res.output.lower()
    rep = json.loads((out / "o" / "part.json").read_text())
    for ext in ("stl", "3mf"):
        mesh = trimesh.load(str(out / "o" / f"part.{ext}"), force="mesh", process=False)
        mesh.merge_vertices(digits_vertex=6)
        s = mesh_stats(mesh)
        m = rep["mesh"]
        assert (s.genus, s.bodies, s.cavities, s.watertight) == (
            m["genus"],
            m["bodies"],
            m["cavities"],
            m["watertight"],
        ), ext
        assert s.volume_mm3 == pytest.approx(m["volume_mm3"], rel=1e-6)
        assert s.bbox_min[2] == 0.0
    assert rep["printability"]["verdict"] in ("ok", "warning")
    pr = rep["prediction"]
    assert not any(isinstance(v, float) and not math.isfinite(v) for v in _walk(pr))
    if "error" not in pr and "skipped" not in pr:
        for key in ("delta_b", "delta_c", "twist_coefficient"):
            assert pr[key] is not None or pr["reasons"][key]


deltas = st.one_of(
    st.none(),
    st.sampled_from(["0:0.25:0.05", "0.13", "0,0.1,0.2", "0:1:0.0001", "-1", "2", "x", "0:0.1:0"]),
    st.lists(st.floats(-0.5, 1.5), min_size=1, max_size=4).map(
        lambda v: ",".join(f"{x:g}" for x in v)
    ),
)


@QUICK
@given(flags=design_flags, model=model_flags, delta=deltas)
def test_predict_answers_any_design_and_constants(flags, model, delta):
    extra = [] if delta is None else ["--delta", delta]
    res = invoke("predict", "--json", *_args(flags), *_args(model), *extra)
    assert res.exit_code in (0, 1, 2), res.output
    event(f"predict exit {res.exit_code}")
    if res.exit_code == 2:
        assert res.output.startswith("metagen: error: invalid") or "Usage" in res.output
        return
    if res.exit_code == 1:
        assert "metagen: error:" in res.output and "internal error" not in res.output
        return
    pr = json.loads(res.output)
    assert not any(isinstance(v, float) and not math.isfinite(v) for v in _walk(pr))
    for key in ("delta_b", "delta_c", "twist_coefficient"):
        assert pr[key] is not None or pr["reasons"][key]
    assert isinstance(pr["solver"]["converged"], bool)


@settings(max_examples=3, deadline=None)
@given(flags=design_flags)
def test_the_harness_answers_any_design(tmp_path_factory, flags):
    out = tmp_path_factory.mktemp("t")
    res = invoke("test", *_args(flags), "--delta", "0:0.2:0.1", "--out", out / "o")
    assert res.exit_code in (0, 1, 2), res.output
    if res.exit_code == 0:
        assert "nan" not in res.output.lower()
        assert len(list((out / "o" / "part").iterdir())) == 8
    else:
        assert not (out / "o").exists() or not any((out / "o").rglob("*.csv"))


target_flags = st.fixed_dictionaries(
    {},
    optional={
        "--delta-b": st.one_of(st.floats(0.0, 0.3).map(lambda v: f"{v:.4g}"), _num(-1, 1)),
        "--delta-c": st.one_of(st.floats(0.0, 0.5).map(lambda v: f"{v:.4g}+-0.02"), _num(-1, 1)),
        "--gn-sign": st.sampled_from(["+@0.1", "-@0.02", "0@0.06", "x@1", "+@nan"]),
        "--free": st.sampled_from(["a,b,c", "a,b", "c,pitch_z", "a,layers", "pores", "zz"]),
        "--bounds": st.sampled_from(["a=-0.3:-0.1", "c=4:5", "a=1:0", "q=0:1"]),
    },
)


@settings(max_examples=3, deadline=None)
@given(targets=target_flags, flags=st.fixed_dictionaries({}, optional=WILD))
def test_design_answers_any_targets(tmp_path_factory, targets, flags):
    """The cheap search (--verify none; the FE-verified one is the same search plus FE,
    tests/test_verify.py): exit 0 with designs, 1 with the nearest, 2 for bad input."""
    free = (targets.get("--free") or "a,b,c").split(",")
    flags = {k: v for k, v in flags.items() if k[2:].replace("-", "_") not in free}
    res = invoke("design", *_args(targets), *_args(flags), "--verify", "none", "--json")
    assert res.exit_code in (0, 1, 2), res.output
    if res.exit_code == 2:  # ours name the parameter; click's own name the option
        assert "metagen: error:" in res.output or "Invalid value" in res.output, res.output
        return
    r = json.loads(res.output)
    assert r["verified"] is False and r["reachable"] == (res.exit_code == 0)
    for e in r["designs"]:
        assert e["verified"] is False and not e["extrapolation"]
    assert not any(isinstance(v, float) and not math.isfinite(v) for v in _walk(r))


@settings(max_examples=8, deadline=None)
@given(blob=st.binary(max_size=400), suffix=st.sampled_from([".stl", ".3mf", ".STL"]))
def test_check_answers_any_file(tmp_path_factory, blob, suffix):
    path = tmp_path_factory.mktemp("c") / f"x{suffix}"
    path.write_bytes(blob)
    res = invoke("check", path)
    assert res.exit_code in (1, 2), res.output
    assert "metagen: error:" in res.output or "verdict" in res.output


@pytest.mark.slow  # each valid design is a real FE calibration (about 10 s on the coarse mesh)
@settings(
    max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(flags=design_flags)
def test_calibrate_answers_any_design(tmp_path_factory, monkeypatch, flags):
    monkeypatch.setenv("METAGEN_CACHE", str(tmp_path_factory.mktemp("cache")))
    res = invoke("calibrate", *_args(flags), "--mesh", "coarse", "--no-sensitivity", "--json")
    assert res.exit_code in (0, 1, 2), res.output
    event(f"calibrate exit {res.exit_code}")
    if res.exit_code == 0:
        out = json.loads(res.output)
        assert not any(isinstance(v, float) and not math.isfinite(v) for v in _walk(out))
        assert out["constants"]["k_N_per_m"] > 0 and out["constants"]["kb_N_m"] > 0
    elif res.exit_code == 1:
        assert "metagen: error:" in res.output and "internal error" not in res.output


MAP_FIXED = {  # the map's own fixed values: mostly plausible, sometimes wild
    "--c": st.one_of(st.floats(3.0, 5.0), st.floats(3.0, 5.0), _num(0.0, 8.0)),
    "--pores": st.one_of(st.integers(6, 10), st.integers(2, 20)),
    "--layers": st.one_of(st.integers(2, 8), st.integers(0, 12)),
    "--pitch-z": st.one_of(st.floats(8.0, 12.0), st.floats(8.0, 12.0), _num(6.0, 14.0)),
    "--delta": st.one_of(st.floats(0.0, 0.25), st.floats(0.0, 0.25), _num(0.0, 0.3)),
}


@QUICK
@given(
    axes=st.one_of(
        st.sampled_from([("a", "b"), ("c", "b"), ("pitch_z", "c"), ("b", "pitch_z")]),
        st.sampled_from([("a", "b"), ("a", "a"), ("b", "zz")]),
    ),
    ranges=st.one_of(
        st.just(None),  # each axis's default range
        st.just(None),
        st.tuples(_num(-0.4, 0.4), _num(-0.4, 0.5), _num(-0.4, 0.4), _num(-0.4, 0.5)),
    ),
    n=st.one_of(
        st.tuples(st.integers(2, 9), st.integers(2, 9)),
        st.tuples(st.integers(2, 9), st.integers(2, 9)),
        st.tuples(st.integers(-1, 9), st.integers(-1, 9)),
    ),
    fixed=st.one_of(st.just({}), st.just({}), st.fixed_dictionaries({}, optional=MAP_FIXED)),
)
def test_map_answers_any_grid(tmp_path_factory, axes, ranges, n, fixed):
    out = tmp_path_factory.mktemp("m") / "o"
    flags = dict(fixed)
    for axis in axes:
        flags.pop(f"--{axis.replace('_', '-')}", None)  # an axis is not also fixed
    span = [] if ranges is None else ["--x-range", f"{ranges[0]}:{ranges[1]}"]
    span += [] if ranges is None else ["--y-range", f"{ranges[2]}:{ranges[3]}"]
    res = invoke(
        "map",
        "--x",
        axes[0],
        "--y",
        axes[1],
        *span,
        "--nx",
        n[0],
        "--ny",
        n[1],
        *_args(flags),
        "--out",
        out,
    )
    assert res.exit_code in (0, 2), res.output
    event(f"map exit {res.exit_code}")
    if res.exit_code == 2:  # ours ("metagen: error: ...") or the parser's usage error
        assert not out.exists() and "rror" in res.output, res.output
        return
    text = (out / "map.csv").read_text()
    assert "nan" not in text.lower() and "inf" not in text.lower().replace("info", "")
    assert len(text.splitlines()) == 1 + n[0] * n[1]  # a row per grid point, the header
    assert (out / "map.png").stat().st_size > 1000
