"""The cheap tier's contact geometry is the FE tier's construction, vectorised: theta_c and r
of every swept design as the FE tier measured them, the same designs without contact, and
the shipped report's figures recomputed."""

import json
from pathlib import Path

import numpy as np
import pytest

from metagen.design import Design
from metagen.fe.contact import contact_geometry
from metagen.fe.errors import FEError
from metagen.io.sweep import read_csv
from metagen.model import params_from_design
from metagen.model.params import CONTACT_SD_ABS_RAD, CONTACT_SD_ARM
from metagen.part.features import contact_rows
from metagen.search import surrogate_fit as sf

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "docs" / "fe_domain"


def _swept():
    rows = []
    for name in ("space-filling.csv", "adaptive.csv", "holdout.csv"):
        rows += [r for r in read_csv(DATA / name)[1] if not r["fe_error"]]
    return rows


def test_every_swept_design_has_the_fe_tiers_contact_angle_and_arm():
    rows = _swept()
    g = {k: np.array([float(r[k]) for r in rows]) for k in ("a", "b", "c", "pores")}
    got = contact_rows(g["a"], g["b"], g["c"], g["pores"], 12.5)
    fe = np.array([float(r["fe_theta_c_rad"] or "nan") for r in rows])
    arm = np.array([float(r["fe_arm_radius_mm"] or "nan") for r in rows])
    assert np.array_equal(np.isnan(got["theta_c"]), np.isnan(fe))  # the same designs meet
    has = ~np.isnan(fe)
    assert has.sum() >= 70
    assert np.abs(got["theta_c"][has] - fe[has]).max() <= CONTACT_SD_ABS_RAD
    assert np.abs(np.log(got["arm_mm"][has] / arm[has])).max() <= 1.645 * CONTACT_SD_ARM


@pytest.mark.parametrize("seed", range(4))
def test_one_random_design_against_the_fe_construction(seed):
    rng = np.random.default_rng(seed)
    while True:
        kw = dict(a=rng.uniform(-0.35, 0.0), b=rng.uniform(0.15, 0.42), c=rng.uniform(3.5, 5.4))
        kw.update(pores=int(rng.integers(6, 13)))
        try:
            d = Design(**kw)
        except Exception:  # noqa: BLE001 - an invalid draw: draw again
            continue
        break
    got = contact_rows(d.a, d.b, d.c, d.pores, d.r_outer)
    try:
        g = contact_geometry(d)
    except FEError:
        assert np.isnan(got["theta_c"][0])
        return
    assert got["theta_c"][0] == pytest.approx(g.theta_c, abs=CONTACT_SD_ABS_RAD)
    assert got["arm_mm"][0] == pytest.approx(g.arm_radius_mm, rel=2 * CONTACT_SD_ARM)
    p = params_from_design(d)
    assert p.source["alpha"].startswith("contour geometry")
    assert p.theta_c / params_from_design(Design()).theta_c == pytest.approx(
        g.theta_c / contact_geometry(Design()).theta_c, rel=1e-3
    )


def test_the_shipped_report_states_what_the_rows_give():
    d = json.loads((ROOT / "metagen" / "model" / "surrogate.json").read_text())
    stated = d["info"]["report"]["contact_geometry"]
    train = read_csv(DATA / "space-filling.csv")[1] + read_csv(DATA / "adaptive.csv")[1]
    now = {"held_out": sf.contact_measure(read_csv(DATA / "holdout.csv")[1])}
    now["fitted"] = sf.contact_measure(train)
    for part in ("held_out", "fitted"):
        for name in ("theta_c", "r"):
            for key in ("median", "max", "coverage_90", "designs"):
                assert now[part][name][key] == pytest.approx(stated[part][name][key], rel=1e-9)
    assert now["held_out"]["theta_c"]["same_none"] and now["fitted"]["theta_c"]["same_none"]


def test_the_readme_states_the_contact_rows_as_measured():
    import re

    d = json.loads((ROOT / "metagen" / "model" / "surrogate.json").read_text())
    stated = d["info"]["report"]["contact_geometry"]["held_out"]
    readme = (ROOT / "README.md").read_text()
    for name in ("theta_c", "r"):
        head = rf"^\| {name} \(contour geometry, not fitted\) "
        row = re.search(head + r"\| (\d+) \| ([\d.]+) % \| ([\d.]+) % \| (\d+) % \|", readme, re.M)
        assert row, f"the README's held-out table has no contact row for {name}"
        assert int(row[1]) == stated[name]["designs"]
        assert float(row[2]) == pytest.approx(100 * stated[name]["median"], rel=0.05, abs=5e-4)
        assert float(row[3]) == pytest.approx(100 * stated[name]["max"], rel=0.05, abs=5e-4)
        assert int(row[4]) == round(100 * stated[name]["coverage_90"])
