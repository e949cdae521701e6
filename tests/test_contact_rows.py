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


def _full_grid_landmarks(a, b, c, R, grid):
    """The hinge and the teeth found on every point of the grid (what the two-pass search
    must reproduce)."""
    s = c * ((1.0 - (a + b)) + a * grid.cos4 + b * grid.cos8)
    x, y = s * grid.cu, s * grid.su
    X, Z = R * np.arctan(x / R), y * R / np.hypot(R, x)
    rad2 = X * X + Z * Z
    i_h = np.argmax(X, axis=1)
    ia = np.argmin(rad2[:, : grid.nq], axis=1)
    return i_h, ia, grid.nq + np.argmin(rad2[:, grid.nq :], axis=1)


def test_the_two_pass_landmarks_are_the_full_grids():
    from metagen.part.features import TEETH_SAMPLES, _QuarterGrid

    grid = _QuarterGrid(TEETH_SAMPLES)
    rng = np.random.default_rng(7)
    n = 6000
    a, b = rng.uniform(-0.35, 0.0, (n, 1)), rng.uniform(0.0, 0.42, (n, 1))
    c, R = rng.uniform(3.5, 5.4, (n, 1)), np.full((n, 1), 12.5)
    # and the designs where the lobe's tip and the hinge nearly tie for the peak (found by
    # a 400 000-design scan; a one-window refinement took the tip for the hinge there)
    a[:2, 0], b[:2, 0] = [-0.18515936, -0.16094358], [0.25356994, 0.08069957]
    c[:2, 0] = [3.54005436, 5.10093634]
    want = _full_grid_landmarks(a, b, c, R, grid)
    got = grid.landmarks(a, b, c, R)[:3]
    for w, g in zip(want, got, strict=True):
        assert np.array_equal(w, g)


def test_the_direction_orders_points_as_their_polar_angle():
    from metagen.part.features import _direction

    rng = np.random.default_rng(3)
    x, z = rng.normal(size=5000), rng.normal(size=5000)
    x[:4], z[:4] = [1.0, -1.0, -1.0, 0.0], [0.0, 0.0, -0.0, 1.0]  # on the axes and the cut
    assert np.array_equal(np.argsort(_direction(x, z)), np.argsort(np.arctan2(z, x)))
    assert _direction(np.array([-1.0]), np.array([0.0]))[0] == 2.0  # arctan2's pi


def test_a_memo_gives_what_the_function_gives_and_computes_each_row_once():
    from metagen.part.features import RowMemo, compliance_rows

    calls = []

    def counted(*cols):
        calls.append(len(cols[0]))
        return contact_rows(*cols)

    rng = np.random.default_rng(5)
    cols = [rng.uniform(-0.35, 0.0, 60), rng.uniform(0.0, 0.42, 60), rng.uniform(3.5, 5.4, 60)]
    cols += [rng.integers(6, 13, 60).astype(float), np.full(60, 12.5)]
    memo = RowMemo(counted, limit=100)
    want = contact_rows(*cols)
    first = memo(*(c[:40] for c in cols))
    both = memo(*cols)  # 40 known rows, 20 new ones
    again = memo(*(c[::-1] for c in cols))  # all known, another order
    assert calls == [40, 20]
    for k, v in want.items():
        assert np.array_equal(first[k], v[:40], equal_nan=True)
        assert np.array_equal(both[k], v, equal_nan=True) and both[k].dtype == v.dtype
        assert np.array_equal(again[k], v[::-1], equal_nan=True)
    memo(*(c + 1e-3 for c in cols))  # past its limit: it starts over, and is still right
    assert len(memo.store) <= 100 and np.array_equal(
        memo(*cols)["theta_c"], want["theta_c"], equal_nan=True
    )
    plain = RowMemo(compliance_rows)  # an array-valued function: computed, then read back
    g = (cols[0], cols[1], cols[2], cols[3], cols[4], np.full(60, 7.5), np.full(60, 10.025))
    direct = compliance_rows(*g)
    assert np.array_equal(plain(*g), direct)
    assert np.array_equal(plain(*(v[:30] for v in g)), direct[:30]) and len(plain.store) == 60
    assert len(memo(*(c[:0] for c in cols))["theta_c"]) == 0


def test_a_memo_shared_by_threads_stays_right_while_it_starts_over():
    """A threaded Dask worker runs searches side by side on one memo: starting over (past
    the limit) must not pull rows from under a call that is reading them."""
    import threading

    from metagen.part.features import RowMemo

    memo = RowMemo(lambda x, y: {"s": x + y, "d": x - y}, limit=1500)
    rng = np.random.default_rng(0)
    pool = rng.integers(0, 3000, (40, 1000)).astype(float)
    errors = []

    def work(seed):
        r = np.random.default_rng(seed)
        try:
            for _ in range(60):
                x = pool[r.integers(len(pool))]
                got = memo(x, 2.0 * x)
                assert np.array_equal(got["s"], 3.0 * x) and np.array_equal(got["d"], -x)
        except Exception as exc:  # noqa: BLE001 - reported below, with the thread's error
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(s,)) for s in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
