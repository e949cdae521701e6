"""`metagen bench fe-sweep --convergence`: the sweep's designs again at the default mesh,
paired with their coarse rows by key, resumable; the fitted pairs measure the coarse data's
error (the bands' mesh term), the held-out ones check it."""

import json
import math
import shutil
from pathlib import Path

import pytest

from metagen.search import fe_data

DATA = Path(__file__).resolve().parent.parent / "docs" / "fe_domain"


def _first_rows(src: Path, dst: Path, n: int) -> None:
    lines = src.read_text().splitlines(keepends=True)
    dst.write_text("".join(lines[: n + 1]))


@pytest.fixture
def folder(tmp_path):
    out = tmp_path / "fe_domain"
    out.mkdir()
    _first_rows(DATA / "space-filling.csv", out / "space-filling.csv", 2)
    _first_rows(DATA / "adaptive.csv", out / "adaptive.csv", 1)
    _first_rows(DATA / "holdout.csv", out / "holdout.csv", 1)
    return out


def test_each_fitted_design_gets_its_default_mesh_row_and_the_change_is_measured(
    folder, monkeypatch
):
    calls = []
    coarse = {
        r["key"]: r
        for d in ("space-filling", "adaptive", "holdout")
        for r in fe_data.rows_of(folder / f"{d}.csv")
    }

    def stand_in(payload):  # a known mesh change: k +2 %, k_b -10 %
        calls.append(payload)
        assert payload["level"] == "default"
        key = next(
            k
            for k, r in coarse.items()
            if r["draw"] == payload["draw"]
            and all(math.isclose(float(r[f]), float(payload["design"][f])) for f in fe_data.FIELDS)
        )
        r = coarse[key]
        return [
            {
                "draw": payload["draw"],
                "level": "default",
                **payload["design"],
                "fe_k_N_per_m": float(r["fe_k_N_per_m"]) * 1.02,
                "fe_kb_N_m": float(r["fe_kb_N_m"]) * 0.9,
                "fe_delta_b": float(r["fe_delta_b"]),
            }
        ]

    monkeypatch.setattr(fe_data, "calibrate_point", stand_in)
    monkeypatch.setattr(fe_data, "anchor_of", lambda level: {"k": 1.0, "kb": 1.0, "level": level})
    rep = fe_data.convergence(folder, engine="serial")
    assert len(calls) == 4 and rep["pairs"] == 3 and rep["designs"] == 3
    assert rep["held_out"] == {"designs": 1, "pairs": 1}  # run, but not in the fitted figures
    for draw in ("space-filling", "adaptive", "holdout"):  # the same keys as the coarse rows
        keys = [r["key"] for r in fe_data.rows_of(folder / f"{draw}-default.csv")]
        assert keys == [r["key"] for r in fe_data.rows_of(folder / f"{draw}.csv")]
    ch = rep["coarse_vs_default"]
    assert ch["k"]["median"] == pytest.approx(0.02) and ch["kb"]["max"] == pytest.approx(0.1)
    assert ch["delta_b"]["max"] == pytest.approx(0.0, abs=1e-12)
    assert rep["mesh_sd"]["kb"] == pytest.approx(-math.log(0.9))
    assert set(rep["mesh_sd_shipped"]) == {"k", "kb"}
    sp = rep["spread"]["kb"]  # every design 10 % lower: a shift, no spread
    assert sp["mean"] == pytest.approx(math.log(0.9)) and sp["sd"] == pytest.approx(0, abs=1e-12)
    assert sp["lower_at_default"] == 1.0
    assert sum(b["designs"] for b in sp["by_hinge"]) == 3
    assert rep["spread"]["k"]["mean"] == pytest.approx(math.log(1.02))
    json.dumps(rep, allow_nan=False)  # the report as --json writes it: no inf, no NaN
    # it resumes: the rows already written are not computed again
    fe_data.convergence(folder, engine="serial")
    assert len(calls) == 4


def test_without_the_sweeps_csv_it_says_what_to_run(tmp_path):
    from metagen.errors import ParameterError

    with pytest.raises(ParameterError, match="run the sweep first"):
        fe_data.convergence(tmp_path, engine="serial")


def test_the_cli_refuses_a_folder_without_the_sweep(tmp_path):
    from typer.testing import CliRunner

    from metagen.cli import app

    shutil.rmtree(tmp_path, ignore_errors=True)
    res = CliRunner().invoke(app, ["bench", "fe-sweep", "--convergence", "--out", str(tmp_path)])
    assert res.exit_code != 0 and "Traceback" not in res.output
    assert "run the sweep first" in res.output


def test_the_readmes_convergence_table_is_what_the_committed_pairs_give():
    """The README's table of the fitted designs' own convergence is recomputed from the
    committed CSVs (the coarse rows and their default-mesh rows, paired by key)."""
    import re

    from metagen.search import surrogate_fit as sf

    coarse = fe_data.rows_of(DATA / "space-filling.csv") + fe_data.rows_of(DATA / "adaptive.csv")
    default = fe_data.rows_of(DATA / "space-filling-default.csv") + fe_data.rows_of(
        DATA / "adaptive-default.csv"
    )
    assert default, "no default-mesh rows committed"
    now = sf.mesh_change(coarse, default)
    readme = (DATA.parent.parent / "README.md").read_text()
    for name, label in (("k", "k"), ("kb", "k_b"), ("delta_b", "delta_b")):
        row = re.search(
            rf"^\| {label}, fitted designs \| (\d+) \| ([\d.]+) % \| ([\d.]+) % \|", readme, re.M
        )
        assert row, f"the README's convergence table has no row for {label}"
        assert int(row[1]) == now[name]["designs"]
        assert float(row[2]) == pytest.approx(100 * now[name]["median"], abs=0.051)
        assert float(row[3]) == pytest.approx(100 * now[name]["max"], abs=0.051)


def _smooth_fe(payload):
    """A stand-in FE tier: k and k_b smooth in the design, the default mesh's k_b 5 % below
    the coarse mesh's everywhere but the paper's design (a known mesh change)."""
    from metagen.design import Design

    kw, level = payload["design"], payload["level"]
    d = Design(**kw)
    shift = 0.95 if level == "default" else 1.0
    return [
        {
            "draw": payload["draw"],
            "level": level,
            **kw,
            "hinge_mm": d.thinnest_ligament,
            "fe_k_N_per_m": 1400.0 * math.exp(2.0 * kw["a"] + kw["b"]),
            "fe_kb_N_m": 5e-4 * math.exp(3.0 * kw["b"] - kw["a"]) * shift,
            "fe_delta_b": 0.01,
            "fe_contact_error": "stand-in: no contact geometry",
        }
    ]


def test_the_fit_takes_the_default_rows_once_every_design_has_one(tmp_path, monkeypatch):
    """Without default-mesh rows the surrogate is fitted at the sweep's mesh and has no mesh
    term; with some, still there, its bands carrying the coarse data's change; once every
    design has its default row (``--convergence``) the fit and its
    held-out measures move there, anchored at the default mesh, and the bands add the
    fitted designs' change (here exactly the stand-in's 5 %)."""
    import functools

    from metagen.search import surrogate_fit as sf

    monkeypatch.setattr(fe_data, "calibrate_point", _smooth_fe)
    # one start of the likelihood's search (the fit's data are smooth), each draw made once
    monkeypatch.setattr(sf, "fit_process", functools.partial(sf.fit_process, starts=1))
    monkeypatch.setattr(fe_data, "space_filling", functools.lru_cache(fe_data.space_filling))
    paper = {"k": 1400.0, "kb": 5e-4}
    monkeypatch.setattr(fe_data, "anchor_of", lambda level: {**paper, "level": level})
    kw = dict(n_space=10, n_holdout=3, n_adaptive=0, engine="serial")
    coarse = fe_data.sweep_and_fit(tmp_path, **kw)
    assert coarse["level"] == "coarse" and "mesh_sd" not in coarse
    shipped = json.loads((tmp_path / "surrogate.json").read_text())["info"]
    assert shipped["anchor"]["level"] == "coarse" and "mesh_sd" not in shipped
    fe_data.convergence(tmp_path, engine="serial")
    # not every design refined yet (the held-out rows missing): still the coarse fit, and
    # its bands carry the coarse data's error against the default mesh
    held_default = tmp_path / "holdout-default.csv"
    kept = held_default.read_bytes()
    held_default.unlink()
    partial = fe_data.sweep_and_fit(tmp_path, **kw)
    info = json.loads((tmp_path / "surrogate.json").read_text())["info"]
    assert partial["level"] == "coarse" and info["anchor_default"]["level"] == "default"
    assert info["mesh_sd"]["kb"] == pytest.approx(-math.log(0.95), rel=1e-9)
    held_default.write_bytes(kept)
    refined = fe_data.sweep_and_fit(tmp_path, **kw)
    assert refined["level"] == "default" and refined["sweep_level"] == "coarse"
    info = json.loads((tmp_path / "surrogate.json").read_text())["info"]
    assert info["anchor"]["level"] == "default" and info["anchor_coarse"]["level"] == "coarse"
    assert info["mesh_sd"]["kb"] == pytest.approx(-math.log(0.95), rel=1e-9)
    assert info["mesh_sd"]["k"] == pytest.approx(0.0, abs=1e-12)
    assert refined["held_out"]["kb"]["designs"] == 3
    assert refined["coarse_vs_default_draw"] == "fitted"
    json.dumps(refined, allow_nan=False)
