"""``metagen map`` and the sweep runner: the map agrees with the per-design screen cell by
cell, its CSV holds no NaN and says why each empty cell is empty, Dask and a resumed sweep give
the rows of a plain local run, and bad options exit 2 writing nothing."""

import io
import math
import re
import threading

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from metagen.cli.map import map_command
from metagen.design import Design
from metagen.errors import ParameterError
from metagen.model.predict import screen_designs
from metagen.search import maps as M

# 9 x 9 grids holding the paper's a = -0.21, b = 0.28 as grid points (step 0.04)
PAPER_GRID = dict(x_range=(-0.37, -0.05), y_range=(0.12, 0.44), nx=9, ny=9)
# c across the pores' touching limit and the never-buckling small pores: every kind of row
MIXED_GRID = dict(x_axis="c", x_range=(2.0, 6.0), y_axis="b", y_range=(0.0, 0.4), nx=12, ny=7)

app = typer.Typer()
app.command()(map_command)
runner = CliRunner()


def sign_from_regimes(regimes, delta):
    for r in regimes:
        if r["from"] <= delta and (r["to"] is None or delta < r["to"]):
            return r["G_n_sign"]
    raise AssertionError(f"no regime holds {delta}")


@pytest.fixture(scope="module")
def paper_rows():
    g = M.grid(**PAPER_GRID)
    return g, M.map_rows(g, chunk_points=20)


# ----------------------------------------------------------------- (a) the paper's cell
def test_paper_design_is_a_grid_point_with_the_screens_values(paper_rows):
    g, rows = paper_rows
    ref = screen_designs([Design()])[0]
    (cell,) = [r for r in rows if r["a"] == -0.21 and r["b"] == 0.28]
    assert cell["c"] == 4.7 and cell["valid"]
    assert cell["delta_b"] == pytest.approx(ref["delta_b"], rel=1e-12)
    assert cell["delta_c"] == pytest.approx(ref["delta_c"], rel=1e-12)
    assert cell["G_n_sign"] == sign_from_regimes(ref["regimes"], M.DEFAULT_DELTA)
    s = M.summary(g, M.arrays(g, rows), M.DEFAULT_DELTA)
    assert s["paper"]["exact"] and s["paper"]["delta_b"] == cell["delta_b"]
    assert s["paper"]["G_n_sign"] == cell["G_n_sign"] and s["paper"]["c"] == 4.7


def test_the_streamed_table_is_the_rows(paper_rows):
    """map_table (what the CLI writes, a chunk at a time) holds exactly map_rows' rows, and
    the arrays read back from its CSV text are the arrays of the rows."""
    g, rows = paper_rows
    table, A = M.map_table(g, chunk_points=20)
    assert table == M.csv_bytes(rows)
    B = M.arrays(g, M.read_csv_text(table.decode())[1])
    for k, v in M.arrays(g, rows).items():
        assert np.array_equal(A[k], v, equal_nan=v.dtype.kind == "f"), k
        assert np.array_equal(B[k], v, equal_nan=v.dtype.kind == "f"), k


def test_paper_cell_sign_in_every_regime():
    """At the middle of each of the paper's G_n windows the map's cell has that sign."""
    ref = screen_designs([Design()])[0]
    g = M.grid(**PAPER_GRID)
    k = int(np.flatnonzero(g.x == -0.21)[0]) + g.nx * int(np.flatnonzero(g.y == 0.28)[0])
    for r in ref["regimes"]:
        mid = 0.5 * (r["from"] + (r["to"] if r["to"] is not None else r["from"] + 0.1))
        (row,) = M.evaluate_points(g, k, k + 1, delta=mid)
        assert row["G_n_sign"] == r["G_n_sign"], (mid, r)


def test_every_cell_agrees_with_the_per_design_path(paper_rows):
    """Cell by cell (so the grid's indexing is right, not only one point): validity as a
    Design has it, and the screen's delta_b, delta_c and G_n sign."""
    g, rows = paper_rows
    assert len(rows) == len(g) == 81
    for r in rows:
        assert (r["a"], r["b"]) == (g.x[r["ix"]], g.y[r["iy"]])
        try:
            d = Design(a=r["a"], b=r["b"], c=r["c"])
        except ParameterError:
            assert not r["valid"] and r["delta_b"] is None and r["G_n_sign"] is None
            continue
        assert r["valid"], r
        ref = screen_designs([d])[0]
        for key in ("delta_b", "delta_c"):
            if ref[key] is None:
                assert r[key] is None and key in r["reason"]
            else:
                assert r[key] == pytest.approx(ref[key], rel=1e-9)
        if ref["regimes"]:
            assert r["G_n_sign"] == sign_from_regimes(ref["regimes"], M.DEFAULT_DELTA)


def test_min_beam_sets_c_as_a_design_does():
    g = M.grid(fixed={"min_beam": 0.826}, nx=3, ny=3)
    c = g.candidates()["c"]
    assert np.allclose(c, Design(min_beam=0.826).c, rtol=1e-12)


# ----------------------------------------------------------------- (b) no NaN, reasons
def test_csv_has_no_nan_and_every_empty_cell_has_a_reason():
    g = M.grid(**MIXED_GRID)
    rows = M.map_rows(g, delta=0.12)
    text = M.csv_bytes(rows).decode()
    assert not re.search(r"\b(nan|inf)\b", text, re.IGNORECASE)
    header, parsed = M.read_csv_text(text)
    assert header == list(M.COLUMNS) and len(parsed) == len(g)
    kinds = set()
    for r in parsed:
        empty = [k for k in header if r[k] == "" and k not in ("invalid", "reason")]
        for k in empty:
            assert k in r["reason"], (k, r)
        if r["reason"]:
            assert empty, r  # a reason only where something is empty
        assert (r["invalid"] == "") == (r["valid"] == "true")
        kinds.add(
            "invalid" if r["valid"] == "false" else "no onset" if r["delta_b"] == "" else "full"
        )
    assert kinds == {"invalid", "no onset", "full"}  # the grid exercises every case


def test_grid_limits_match_the_design():
    """An axis range just inside the Design's bounds is taken, just outside refused."""
    for name, (lo, hi, lo_open) in M.AXIS_LIMITS.items():
        other = "b" if name != "b" else "a"
        M.grid(name, (lo + 1e-6 if lo_open else lo, hi), other, None, 2, 2)
        with pytest.raises(ParameterError, match="x_range"):
            M.grid(name, (lo - 1e-6 if not lo_open else lo, hi), other, None, 2, 2)
        with pytest.raises(ParameterError):
            Design(**{name: hi + 1e-6})


# ----------------------------------------------------------------- (c) Dask = local
@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    )
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_dask_sweep_gives_the_local_rows(tmp_path, client):
    g = M.grid(**MIXED_GRID)
    tasks = M.tasks_for(g, 10, delta=0.12, printer=None)
    res = M.run_sweep(tasks, M.screen_chunk, tmp_path / "map.csv", client=client)
    local = M.csv_bytes(M.map_rows(g, delta=0.12, chunk_points=10))
    assert (tmp_path / "map.csv").read_bytes() == local
    assert res.computed == len(tasks) and res.resumed == 0
    assert len(list(M.iter_csv(res.csv_path))) == len(g)


# ----------------------------------------------------------------- (d) resume
CALLS = []
LOCK = threading.Lock()


def counting_chunk(payload):
    with LOCK:
        CALLS.append(payload[1])  # the chunk's first point
    return M.screen_chunk(payload)


def failing_chunk(payload):
    if payload[1] >= 30:  # an interruption after the first three chunks
        raise KeyboardInterrupt
    return M.screen_chunk(payload)


@pytest.mark.parametrize("engine", ["serial", "dask"])
def test_resume_skips_the_chunks_already_written(tmp_path, engine, request):
    g = M.grid(**MIXED_GRID)
    tasks = M.tasks_for(g, 10, delta=0.06, printer=None)
    full = M.csv_bytes(M.map_rows(g, chunk_points=10))
    lines = full.split(b"\n")
    # the header, chunks 0..2 whole, chunk 3 torn after 4 rows and in mid-row
    partial = b"\n".join(lines[: 1 + 34]) + b"\n" + lines[35][:17]
    path = tmp_path / "map.csv"
    path.write_bytes(partial)
    CALLS.clear()
    kw = {"client": request.getfixturevalue("client")} if engine == "dask" else {}
    seen = []
    res = M.run_sweep(
        tasks,
        counting_chunk,
        path,
        progress=lambda d, n: seen.append((d, n)),
        check=M.grid_check(g, 10, 0.06),
        engine=engine,
        **kw,
    )
    assert path.read_bytes() == full
    assert sorted(CALLS) == list(range(30, len(g), 10))  # chunks 0..2 not recomputed
    assert (res.resumed, res.computed) == (3, len(tasks) - 3)
    assert seen[0] == (3, len(tasks)) and seen[-1] == (len(tasks), len(tasks))
    CALLS.clear()  # a rerun of a finished sweep computes nothing
    M.run_sweep(tasks, counting_chunk, path, engine="serial")
    assert CALLS == [] and path.read_bytes() == full


def test_an_interrupted_sweep_leaves_whole_chunks_and_resumes(tmp_path):
    g = M.grid(**MIXED_GRID)
    tasks = M.tasks_for(g, 10, delta=0.06, printer=None)
    path = tmp_path / "map.csv"
    with pytest.raises(KeyboardInterrupt):
        M.run_sweep(tasks, failing_chunk, path, engine="serial")
    header, rows = M.read_csv(path)
    assert len(rows) == 30 and {r["chunk"] for r in rows} == {"0", "1", "2"}
    res = M.run_sweep(tasks, M.screen_chunk, path, engine="serial")
    assert res.resumed == 3
    assert path.read_bytes() == M.csv_bytes(M.map_rows(g, chunk_points=10))


def test_resume_refuses_another_sweeps_csv(tmp_path):
    g = M.grid(**MIXED_GRID)
    path = tmp_path / "map.csv"
    M.run_sweep(M.tasks_for(g, 10, delta=0.06, printer=None), M.screen_chunk, path, engine="serial")
    before = path.read_bytes()
    other = M.grid(**{**MIXED_GRID, "x_range": (2.5, 6.0)})
    with pytest.raises(ParameterError, match="another sweep"):
        M.run_sweep(
            M.tasks_for(other, 10, delta=0.06, printer=None),
            M.screen_chunk,
            path,
            check=M.grid_check(other, 10, 0.06),
            engine="serial",
        )
    with pytest.raises(ParameterError, match="existing CSV"):  # other columns
        M.run_sweep(
            M.tasks_for(g, 10, delta=0.06),
            M.screen_chunk,
            path,
            columns=[*M.COLUMNS, "extra"],
            engine="serial",
        )
    assert path.read_bytes() == before


# ----------------------------------------------------------------- (e) bad input
BAD = [
    (["--x", "q"], "--x"),
    (["--x", "a", "--y", "a"], "--y"),
    (["--x-range", "0.1:0.0"], "--x-range"),
    (["--x-range", "-2:0"], "--x-range"),
    (["--y-range", "zero:1"], "--y-range"),
    (["--nx", "1"], "--nx"),
    (["--nx", "2000", "--ny", "1000"], "--nx, --ny"),
    (["--c", "2000"], "--c"),
    (["--c", "-1"], "--c"),
    (["--pores", "2"], "--pores"),
    (["--layers", "0"], "--layers"),
    (["--r-inner", "13"], "--r-inner"),
    (["--c", "4", "--min-beam", "0.8"], "--c and --min-beam"),
    (["--x", "c", "--min-beam", "0.8"], "--min-beam"),
    (["--min-beam", "50"], "--min-beam"),
    (["--x", "pitch_z", "--pitch-z", "10"], "--pitch-z"),
    (["--delta", "1.5"], "--delta"),
    (["--chunk", "0"], "--chunk"),
    (["--printer", "no-such-printer"], "printer"),
]


@pytest.mark.parametrize(("args", "names"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_exits_2_with_one_line_and_no_files(tmp_path, args, names):
    out = tmp_path / "out"
    r = runner.invoke(app, [*args, "--out", str(out)])
    assert r.exit_code == 2, r.output
    text = r.output.strip()
    assert "Traceback" not in text and len(text.splitlines()) == 1, text
    assert names in text, text
    assert not out.exists()


# ----------------------------------------------------------------- (f) the CLI's files
def test_cli_writes_the_csv_and_a_valid_png(tmp_path):
    from PIL import Image

    out = tmp_path / "o"
    r = runner.invoke(
        app,
        [
            "--x-range",
            "-0.37:-0.05",
            "--y-range",
            "0.12:0.44",
            "--nx",
            "9",
            "--ny",
            "9",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    assert "at a = -0.21, b = 0.28" in r.output and "81 designs" in r.output
    assert sorted(p.name for p in out.iterdir()) == ["map.csv", "map.png"]  # no temp files
    data = (out / "map.png").read_bytes()
    img = Image.open(io.BytesIO(data))
    img.verify()
    w, h = Image.open(io.BytesIO(data)).size
    assert img.format == "PNG" and 1200 <= w <= 2400 and 500 <= h <= 1200
    assert len(data) > 20_000  # three filled panels, not a blank canvas
    header, rows = M.read_csv(out / "map.csv")
    assert len(rows) == 81 and header == list(M.COLUMNS)


def test_cli_json_is_one_object_without_nan(tmp_path):
    import json

    r = runner.invoke(app, ["--nx", "5", "--ny", "4", "--json", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output)
    assert s["grid"]["points"] == 20 and s["paper"] is not None
    assert all(math.isfinite(v) for v in s["seconds"].values())
    assert "NaN" not in r.output


def test_unreachable_scheduler_exits_2_and_writes_nothing(tmp_path, monkeypatch):
    from metagen.io import sweep

    monkeypatch.setattr(sweep, "SCHEDULER_TIMEOUT_S", 1)
    out = tmp_path / "out"
    r = runner.invoke(
        app, ["--nx", "3", "--ny", "3", "--scheduler", "tcp://127.0.0.1:9", "--out", str(out)]
    )
    assert r.exit_code == 2, r.output
    assert "--scheduler" in r.output and "Traceback" not in r.output
    assert not out.exists()


def test_whole_chunks_in_any_order_end_in_task_order(tmp_path):
    """As a Dask sweep finishes them: chunks appended out of order, the file ends sorted."""
    g = M.grid(**MIXED_GRID)
    tasks = M.tasks_for(g, 10, delta=0.06, printer=None)
    full = M.csv_bytes(M.map_rows(g, chunk_points=10))
    header, *body = full.split(b"\n")[:-1]
    blocks = [body[i : i + 10] for i in range(0, len(body), 10)][::-1]
    path = tmp_path / "map.csv"
    path.write_bytes(b"\n".join([header, *(ln for b in blocks for ln in b)]) + b"\n")
    res = M.run_sweep(tasks, M.screen_chunk, path, engine="serial")
    assert (res.computed, res.resumed) == (0, len(tasks))
    assert path.read_bytes() == full


# ----------------------------------------------------------------- the FE tier's map
def test_an_fe_map_uses_fe_anchored_constants_and_resumes(tmp_path, monkeypatch):
    """The FE tier's map: each valid point's constants come from params_for(fe-anchored),
    the CSV says so per row, a failing calibration leaves that point empty with the FE
    tier's reason (no fall back to the mapping), and a rerun recomputes nothing."""
    import metagen.calibration as cal
    from metagen.errors import MetagenError
    from metagen.model import params_from_design

    calls = []

    def fake(design, source="auto", *, level="default", **kw):
        calls.append((design.a, design.b, level))
        if design.a < -0.215:
            raise MetagenError("the mesher gave up (a test's stand-in for a failed FE run)")
        p = params_from_design(design)
        return p.with_overrides(kb=2.0 * p.kb), {"used": "fe-anchored"}

    monkeypatch.setattr(cal, "params_for", fake)
    out = tmp_path / "o"
    args = ["--tier", "fe", "--x-range", "-0.23:-0.19", "--y-range", "0.26:0.30"]
    args += ["--nx", "3", "--ny", "2", "--out", str(out)]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    header, rows = M.read_csv(out / "map.csv")
    assert header == list(M.FE_COLUMNS) and len(rows) == 6
    assert {row["tier"] for row in rows} == {"fe-anchored (coarse mesh)"}
    assert all(level == "coarse" for *_, level in calls) and len(calls) == 6
    for row in rows:
        d = Design(
            **{
                k: float(row[k]) if k not in ("pores", "layers") else int(row[k])
                for k in ("a", "b", "c", "pitch_z", "pores", "layers", "r_outer", "r_inner")
            }
        )
        if d.a < -0.215:  # the failed calibrations: empty, with the reason
            assert row["delta_b"] == "" and "the mesher gave up" in row["reason"]
            continue
        p = params_from_design(d)
        want = screen_designs([d])[0]["delta_b"]
        got = float(row["delta_b"])
        assert float(row["kb_N_m"]) == pytest.approx(2.0 * p.kb)
        assert got > want  # a stiffer hinge buckles later: the FE constants were used
    calls.clear()
    again = runner.invoke(app, args)
    assert again.exit_code == 0 and calls == []  # resumed: every point was in the CSV
    assert "6 resumed" in again.output


def test_a_resume_refuses_rows_another_model_made(tmp_path):
    """Rows streamed by an older metagen (another mapping) are not mixed into a resumed map."""
    g = M.grid(**PAPER_GRID)
    tasks = M.tasks_for(g, 10, delta=0.06)
    stamp = M.model_stamp()
    full = M.csv_bytes(M.map_rows(g, chunk_points=10)).decode()
    assert stamp in full
    lines = full.splitlines()
    path = tmp_path / "map.csv"
    path.write_text("\n".join(lines[:11]).replace(stamp, "metagen 0.0 0123456789") + "\n")
    with pytest.raises(ParameterError) as err:
        M.run_sweep(tasks, M.screen_chunk, path, check=M.grid_check(g, 10, 0.06), engine="serial")
    assert "model" in str(err.value)


def test_a_local_cluster_runs_one_blas_thread_a_worker():
    """The workers metagen spawns run one BLAS / OpenMP thread each, whatever the user's own
    Dask config says (n workers with a machine-wide pool each oversubscribe the cores)."""
    import os

    dask = pytest.importorskip("dask")
    from metagen.io.sweep import cluster

    with dask.config.set({"distributed.nanny.pre-spawn-environ": {"OMP_NUM_THREADS": 4}}):
        with cluster(n_workers=1) as client:
            got = client.run(os.getenv, "OMP_NUM_THREADS")
            mkl = client.run(os.getenv, "MKL_NUM_THREADS")
    assert list(got.values()) == ["1"] and list(mkl.values()) == ["1"]
