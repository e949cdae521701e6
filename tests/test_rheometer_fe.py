"""The nonlinear FE rheometer on a design: its wedge, its contact gap, a short real run through
the CLI (files true to the JSON, the cache, the resume), and its refusals."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from metagen.cli import app
from metagen.design import Design
from metagen.fe.errors import FEError
from metagen.fe.nonlinear import Congruence
from metagen.fe.rheometer import Settings, _record, body, compress
from metagen.rheometer import fe as R

runner = CliRunner()
SMALL = Design(layers=2)  # a short part: a cheap real wedge (the CLI run takes one layer)
SHORT = Settings(
    delta_max=0.002, torsion_deltas=(0.002,), phis=(0.1,), first_step=0.002, largest_step=0.002
)


def _small_body():
    return body(SMALL, SHORT)


@pytest.fixture(scope="module")
def small_body(shared):
    # once a run, not once a module visit: work stealing moves this file's tests between
    # the workers, and a module fixture was built again on each arrival (3 times, 3 s each)
    return shared("rheometer_small_body", _small_body)


def test_the_wedge_pairs_its_cut_faces_by_the_half_turn(small_body):
    """Every tie maps a node to its partner at the mirrored height on the same cut, and the
    seeded mode obeys the half-turn itself (so the imperfect part is C2-symmetric)."""
    w = small_body.wedge
    X, z0 = w.nodes, w.z_mid
    for slave, master, R_ in w.ties:
        if slave == master:
            assert abs(X[slave, 2] - z0) < 1e-9
            continue
        assert np.allclose(X[slave, :2], X[master, :2], atol=1e-9)
        assert X[slave, 2] == pytest.approx(2 * z0 - X[master, 2], abs=1e-9)
        assert np.allclose(w.mode[slave], R_ @ w.mode[master], atol=1e-9)
    assert abs(np.abs(w.mode).max() - 1.0) < 1e-12
    assert w.delta_b_linear > 0


def test_the_reduced_tangent_is_t_transpose_k_t_to_round_off(small_body):
    """The precomputed congruence (the wedge's ties, its self-tied axis nodes and the plates'
    prescribed dofs) gives scipy's T^T K T, on two tangents of one pattern and on a matrix
    of another pattern (which rebuilds the map)."""
    b = small_body
    C = Congruence(b.T)
    rng = np.random.default_rng(3)
    for scale in (1e-3, 2e-3):
        K = b.hyper.tangent(scale * rng.standard_normal(3 * len(b.X)))
        want = b.T.T @ K @ b.T
        assert abs(C(K) - want).max() <= 1e-13 * abs(want).max()
    n = K.shape[0]
    ij = rng.integers(0, n, (2, 20000))
    other = sp.csr_matrix((rng.standard_normal(20000), (ij[0], ij[1])), shape=(n, n))
    assert abs(C(other) - b.T.T @ other @ b.T).max() <= 1e-14


def test_the_contact_gap_closes_under_a_uniform_squeeze(small_body):
    """Scaling the part's height by 0.9 about mid-height brings facing walls 10 % closer
    vertically: the gap must shrink, never grow."""
    b = small_body
    g0 = b.gap(b.X)
    assert 0 < g0 < math.inf
    x = b.X.copy()
    x[:, 2] = b.wedge.z_mid + 0.9 * (x[:, 2] - b.wedge.z_mid)
    assert b.gap(x) < g0


ONE = Design(layers=1)


def _both_domains():
    return {dom: body(ONE, replace(SHORT, domain=dom)) for dom in ("wedge", "sector")}


@pytest.fixture(scope="module")
def both_domains(shared):
    """The one-layer part on the wedge and on the sector, with the same seeded (odd) mode."""
    return shared("rheometer_both_domains", _both_domains)


def test_the_sector_pairs_its_cuts_by_the_turn_and_holds_both_families(both_domains):
    """Every cyclic tie maps a node of one cut to its partner turned by 2 pi / n, and the
    seeded mode of either family repeats by that turn; the odd one is the wedge's."""
    b = both_domains["sector"]
    w = b.wedge
    assert w.copies == ONE.pores and len(w.ties) > 0
    R_ = w.images[0][1]
    assert np.allclose(R_ @ R_.T, np.eye(3)) and R_[2, 2] == 1.0
    for slave, master, Rt in w.ties:
        assert np.allclose(Rt, R_)
        assert np.allclose(w.nodes[slave], R_ @ w.nodes[master], atol=1e-9)
        assert np.allclose(w.mode[slave], R_ @ w.mode[master], atol=1e-9)
    sector_even = body(ONE, replace(SHORT, domain="sector", seed="even")).wedge
    for slave, master, _R in sector_even.ties:
        assert np.allclose(sector_even.mode[slave], R_ @ sector_even.mode[master], atol=1e-9)
    # the families differ in how the mode behaves under the mirror at mid-height
    lo = sector_even.nodes[:, 2] < sector_even.z_mid - 1e-9
    assert not np.allclose(sector_even.mode[lo], w.mode[lo])
    assert w.delta_b_linear == both_domains["wedge"].wedge.delta_b_linear


def test_the_sector_and_the_wedge_agree_where_the_state_keeps_the_half_turn(both_domains):
    """Seeded with the same (odd) mode, the sector's state is the wedge's extended by its
    symmetry: the same contact gap at rest, and one compression step gives the same plate
    force (per part) and ring rotations."""
    w, s = both_domains["wedge"], both_domains["sector"]
    assert s.gap(s.X) == pytest.approx(w.gap(w.X), rel=1e-9)
    got = {}
    for dom, b in both_domains.items():
        pr = b.problem(False)
        st = pr.solve(0.001 * ONE.h0, 0.0, pr.rest())
        rec = _record(b, st, 0.001, 0.0)
        got[dom] = (rec["force_N"], rec["ring_rotation_rad"])
    assert got["sector"][0] == pytest.approx(got["wedge"][0], rel=1e-6)
    assert got["sector"][1] == pytest.approx(got["wedge"][1], rel=2e-3)


def test_g_s_is_the_torques_slope_from_the_pre_compressed_state():
    """A buckled state clamped at its gap already carries a torque at phi = 0 (the
    compression's own twist, held by the plates; 0.028 N mm at delta = 0.06 on the paper's
    default wedge). G_s is the slope of the torque the twist adds, by the paper's F_s = tau
    / R = G_s J phi / (R h), as G_n is of the normal force's rise: the same torsion curve with
    any torque at rest gives the same moduli. Fitted through the origin, the torque at rest
    had made G_s 2.8x the slope there."""
    from metagen.fe.rheometer import moduli

    d, s = Design(), Settings()
    J, h, Y = d.polar_moment, d.h0 * (1 - 0.06), s.material.youngs
    phi = np.linspace(0.0, 0.1, 5)
    G_n, G_s = 0.0009 * Y, 0.00017 * Y  # the slope and curvature the moduli stand for
    Fn = 0.75 + G_n * J * (phi / h) ** 2 + 0.002 * phi
    got = []
    for tau0 in (0.0, 0.028, -0.05):
        tau = tau0 + G_s * J * phi / h - 0.25 * phi**2
        recs = [
            {"phi_rad": p_, "force_N": f, "torque_N_mm": t}
            for p_, f, t in zip(phi, Fn, tau, strict=True)
        ]
        m = moduli(d, s, recs, 0.06)
        assert m["G_s_over_Y"] == pytest.approx(0.00017, rel=1e-9)
        assert m["G_n_over_Y"] == pytest.approx(0.0009, rel=1e-9)
        assert m["torque_at_rest_N_mm"] == tau0
        got.append(m["G_s_over_Y"])
    assert max(got) - min(got) < 1e-15


def test_the_wedge_refuses_the_even_family_by_name(tmp_path):
    from metagen.cli.predict import Family, FEDomain
    from metagen.fe.rheometer import DOMAINS, SEEDS

    # the CLI's choices are the mechanics' own
    assert {m.value for m in FEDomain} == set(DOMAINS) and {m.value for m in Family} == set(SEEDS)
    with pytest.raises(FEError, match="even"):
        Settings(seed="even")
    res = runner.invoke(
        app, ["test", "--tier", "fe", "--imperfection-mode", "both", "--out", str(tmp_path)]
    )
    assert res.exit_code == 2 and "--imperfection-mode" in res.output
    assert "--domain sector" in res.output and not any(tmp_path.iterdir())


def _no_nan(token):
    raise AssertionError(f"{token} in the JSON")


def test_a_short_run_through_the_cli_writes_what_its_json_says(tmp_path, monkeypatch, both_domains):
    import metagen.fe.rheometer as FR  # where body() finds wedge()

    monkeypatch.setenv("METAGEN_CACHE", str(tmp_path / "cache"))
    # the one-layer wedge the run meshes and analyses (4 s) is the fixture's, built once a
    # run by the same function (test_the_sector_pairs_... checks it)
    shared_wedge, real_wedge, used = both_domains["wedge"].wedge, FR.wedge, []

    def wedge(design, settings):
        if (design, settings.level, settings.domain, settings.material) == (
            ONE,
            SHORT.level,
            "wedge",
            SHORT.material,
        ):
            used.append(design)
            return shared_wedge
        return real_wedge(design, settings)

    monkeypatch.setattr(FR, "wedge", wedge)
    args = [
        "test",
        "--tier",
        "fe",
        "--layers",
        "1",
        "--delta-max",
        "0.002",
        "--delta",
        "0.001",
        "--phi-max",
        "0.01",
        "--out",
        str(tmp_path),
        "--name",
        "fe",
        "--json",
    ]
    # a subset first: the clamped compression and its torsion, no torque-free compression
    res = runner.invoke(app, [*args, "--experiments", "torsion,clamped"])
    assert res.exit_code == 0, res.output
    assert used  # the shared wedge, not a second one
    sub = json.loads(res.output, parse_constant=_no_nan)
    assert sub["experiments"] == ["clamped", "torsion"]
    assert sub["compression"]["delta"] == [] and "not asked for" in sub["compression"]["stopped"]
    assert sub["compression_clamped"]["delta"] == [0.0, 0.001, 0.002]
    assert (tmp_path / "fe" / "fe_compression.csv").read_text().splitlines()[1].count("not run")
    # then everything: the finished experiments are read back, only the rest is computed
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    data = json.loads(res.output, parse_constant=_no_nan)
    assert data["torsion"] == sub["torsion"]
    assert (
        data["compression_clamped"]["stress_over_Y"] == sub["compression_clamped"]["stress_over_Y"]
    )
    for key in (
        "compression",
        "Yeff_pre_over_Y",
        "Yeff_plateau_over_Y",
        "delta_b",
        "delta_c_contact",
        "twist_coefficient",
        "torsion",
        "imperfection",
        "mesh",
        "solver",
        "seconds",
        "cached",
    ):
        assert key in data
    assert set(data["compression"]) >= {"delta", "stress_over_Y", "twist_rad", "converged"}
    # what was not reached is None with a reason, never a number
    for key in ("delta_b", "delta_c_contact", "twist_coefficient", "Yeff_plateau_over_Y"):
        assert data[key] is None and data["reasons"][key]
    assert [t["delta"] for t in data["torsion"]] == [0.001]
    assert data["torsion"][0]["G_s_over_Y"] > 0
    assert "beyond --delta-max" in data["reasons"]["torsion@0.005"]
    # the files as written say what the JSON says
    folder = tmp_path / "fe"
    on_disk = json.loads((folder / "fe_rheometer.json").read_text())
    assert on_disk["torsion"] == data["torsion"]
    # the paper's protocol: each torsion starts from the clamped compression's state there
    start = {k: v[0] for k, v in on_disk["torsion_curves"]["0.001"].items()}
    cc = on_disk["compression_clamped"]
    i = cc["delta"].index(0.001)
    assert start["twist_rad"] == 0.0
    assert on_disk["torsion_curves"]["0.001"]["phi_rad"] == pytest.approx(
        [0.0, 0.0025, 0.005, 0.0075, 0.01]
    )
    assert start["force_N"] == pytest.approx(cc["force_N"][i], rel=1e-12)
    rows = (folder / "fe_compression.csv").read_text().splitlines()
    head = rows[0].split(",")
    assert {"delta", "stress_over_Y", "iterations", "residual", "negative_eigenvalues"} <= set(head)
    col = head.index("stress_over_Y")
    got = [float(r.split(",")[col]) for r in rows[1:] if r.split(",")[col]]
    assert got == pytest.approx(data["compression"]["stress_over_Y"], rel=1e-8)
    for name in ("fe_compression", "fe_compression_clamped", "fe_torsion"):
        assert (folder / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a repeat is read from the cache, and keeps the charts it drew (no drawing at all)
    import metagen.io.rheometer_fe as io_fe

    pngs = {p.name: p.read_bytes() for p in folder.glob("*.png")}
    drawn = []
    real = io_fe.charts
    monkeypatch.setattr(io_fe, "charts", lambda d: drawn.append(1) or real(d))
    again = json.loads(runner.invoke(app, args).output)
    assert again["cached"] is True and again["seconds"] < 1.0
    assert again["torsion"] == data["torsion"]
    assert drawn == [] and {p.name: p.read_bytes() for p in folder.glob("*.png")} == pngs
    # a chart changed on disk is drawn again, the same as before
    (folder / "fe_torsion.png").write_bytes(b"not the chart")
    assert runner.invoke(app, args).exit_code == 0
    assert drawn == [1] and {p.name: p.read_bytes() for p in folder.glob("*.png")} == pngs
    # the console says "none" with the reason, never a formula around a missing number
    text = runner.invoke(app, [a for a in args if a != "--json"]).output
    assert "none: no onset (see delta_b)" in text and "sqrt(delta - delta_b)" not in text
    assert "plateau none: no buckling, so no plateau" in text


@pytest.mark.slow
def test_an_interrupted_run_resumes_from_its_last_finished_experiment(tmp_path, monkeypatch):
    import metagen.fe.rheometer as FR  # where run() and _compression() find them

    calls = {"compress": 0}
    real_compress, real_twist = FR.compress, FR.twist

    def counting(*a, **k):
        calls["compress"] += 1
        return real_compress(*a, **k)

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(FR, "compress", counting)
    monkeypatch.setattr(FR, "twist", interrupted)
    # one process (the counts are this one's; on two cores the torque-free compression
    # would run in a forked one: test_beside_the_clamped_compression_... covers that)
    monkeypatch.setattr(R, "cores", lambda: 1)
    with pytest.raises(KeyboardInterrupt):
        R.run(SMALL, SHORT, cache=tmp_path)
    assert calls["compress"] == 1 and list(tmp_path.glob("*.partial.json"))
    # the clamped compression and its torsion starts must be recomputed (states are not
    # stored), the finished torsion would not be: here none finished, so both run
    monkeypatch.setattr(FR, "twist", real_twist)
    data = R.run(SMALL, SHORT, cache=tmp_path)
    assert not list(tmp_path.glob("*.partial.json")) and data["cached"] is False
    assert calls["compress"] == 3  # clamped again (the torsion needs its state), then free


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    imperfection=st.one_of(
        st.floats(allow_nan=True, allow_infinity=True).filter(lambda x: not (0.0 <= x <= 0.5)),
        st.just(0.1),
    ),
    delta_max=st.one_of(
        st.floats(allow_nan=True, allow_infinity=True).filter(lambda x: not (0.001 <= x <= 0.4)),
        st.just(0.2),
    ),
    phi_max=st.one_of(
        st.floats(allow_nan=True, allow_infinity=True).filter(lambda x: not (0.001 <= x <= 0.5)),
        st.just(0.1),
    ),
)
def test_bad_fe_settings_are_refused_by_name_before_any_work(
    tmp_path_factory, imperfection, delta_max, phi_max
):
    assume(imperfection != 0.1 or delta_max != 0.2 or phi_max != 0.1)  # at least one bad
    out = tmp_path_factory.mktemp("o")
    res = runner.invoke(
        app,
        [
            "test",
            "--tier",
            "fe",
            "--imperfection",
            repr(imperfection),
            "--delta-max",
            repr(delta_max),
            "--phi-max",
            repr(phi_max),
            "--out",
            str(out),
        ],
    )
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    assert any(f in res.output for f in ("--imperfection", "--delta-max", "--phi-max"))
    assert not any(out.iterdir())


def _a_valid_selection(text: str) -> bool:
    got = [t.strip() for t in text.split(",") if t.strip()]
    return bool(got) and all(t in R.EXPERIMENTS for t in got)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    bad=st.one_of(
        st.just("twist"),
        st.just(""),
        st.just("clamped,,bogus"),
        st.text(max_size=30),
        st.lists(st.sampled_from([*R.EXPERIMENTS, "Clamped", "torsions", " ", ""])).map(",".join),
    )
)
def test_an_unknown_experiment_is_refused_by_name(tmp_path_factory, bad):
    assume(not _a_valid_selection(bad) and "\x00" not in bad)
    out = tmp_path_factory.mktemp("o")
    res = runner.invoke(app, ["test", "--tier", "fe", "--experiments", bad, "--out", str(out)])
    assert res.exit_code == 2 and "--experiments" in res.output and "Traceback" not in res.output
    assert not any(out.iterdir())


def test_compression_stops_where_the_walls_meet(monkeypatch, small_body):
    """The stop rule: a state whose gap is closed ends the path there."""
    b = small_body
    monkeypatch.setattr(type(b.gap), "__call__", lambda self, x: -1.0)
    recs, _steps, _kept, why, _st = compress(b, True)
    assert why["reason"] == "the pore walls touched" and len(recs) == 2


def test_the_headline_numbers_recover_a_known_curve():
    """sigma / Y = 0.1 delta, then a 0.005 plateau past delta_b = 0.005, and a twist
    0.7 sqrt(delta - delta_b): summarise must return exactly those, and None with a reason
    for the contact it was not given."""
    d = np.linspace(0.0, 0.01, 21)
    s = 0.1 * np.minimum(d, 0.005) + 0.005 * np.maximum(d - 0.005, 0.0)
    tw = 0.7 * np.sqrt(np.maximum(d - 0.005, 0.0))
    out = R.summarise(
        {
            "compression": {"delta": list(d), "stress_over_Y": list(s), "twist_rad": list(-tw)},
            "delta_c_contact": None,
            "torsion": [],
            # clamped: the onset at 0.007 marked by the rings' largest rotation (one ring's
            # rotation unknown, one the other's negative)
            "compression_clamped": {
                "delta": list(d),
                "stress_over_Y": list(
                    0.1 * np.minimum(d, 0.007) + 0.002 * np.maximum(d - 0.007, 0)
                ),
                "ring_rotation_rad": [
                    [math.nan, 0.3 * r, -0.5 * r] for r in np.sqrt(np.maximum(d - 0.007, 0.0))
                ],
            },
        }
    )
    cl = out["clamped"]
    assert cl["delta_b"] == pytest.approx(0.007)
    assert cl["Yeff_pre_over_Y"] == pytest.approx(0.1)
    assert cl["Yeff_plateau_over_Y"] == pytest.approx(0.002)
    assert out["Yeff_pre_over_Y"] == pytest.approx(0.1)
    assert out["Yeff_plateau_over_Y"] == pytest.approx(0.005)
    assert out["delta_b"] == pytest.approx(0.005)
    assert out["twist_coefficient"] == pytest.approx(0.7)
    assert out["reasons"]["delta_c_contact"]


def test_a_path_that_stopped_before_the_linear_onset_has_no_onset():
    """The same square-root twist, but the linear tier says the part buckles at 0.02 and the
    path stopped at 0.01: no delta_b, no A, no plateau, each with the reason; the stiffness
    before is still there. Past the linear onset the same curve has them."""
    d = np.linspace(0.0, 0.01, 21)
    s = 0.1 * np.minimum(d, 0.005) + 0.005 * np.maximum(d - 0.005, 0.0)
    tw = 0.7 * np.sqrt(np.maximum(d - 0.005, 0.0))
    curve = {"delta": list(d), "stress_over_Y": list(s), "twist_rad": list(tw)}
    base = {"compression": curve, "delta_c_contact": None, "torsion": []}
    out = R.summarise({**base, "delta_b_linear": 0.03, "delta_b_linear_even": 0.02})
    for key in ("delta_b", "twist_coefficient", "Yeff_plateau_over_Y"):
        assert out[key] is None and out["reasons"][key]
    assert "before the linear FE onset (0.02)" in out["reasons"]["delta_b"]
    assert out["Yeff_pre_over_Y"] == pytest.approx(0.1)
    past = R.summarise({**base, "delta_b_linear": 0.0095, "delta_b_linear_even": None})
    assert past["delta_b"] == pytest.approx(0.005) and past["twist_coefficient"] == pytest.approx(
        0.7
    )
    # the clamped tier holds the top; the torque-free problem's own onset, where the run
    # found it, is the one its compression is judged by (a short part twists far earlier)
    own = {**base, "delta_b_linear": 0.03, "delta_b_linear_even": 0.02}
    own["delta_b_linear_torque_free"] = 0.004
    assert R.summarise(own)["delta_b"] == pytest.approx(0.005)
    own["delta_b_linear_torque_free"] = 0.012
    assert "before the torque-free linear onset (0.012)" in R.summarise(own)["reasons"]["delta_b"]


def test_a_twist_that_did_not_grow_past_a_lost_stability_says_so():
    """A perfect part (no imperfection) passes the bifurcation on its untwisted branch: its
    tangent turns indefinite, its twist stays zero. That is not "no buckling": the reason
    names the strain where stability was lost."""
    d = np.linspace(0.0, 0.02, 11)
    neg = [0] * 5 + [1] * 6  # indefinite from delta = 0.01
    curve = {"delta": list(d), "stress_over_Y": list(0.1 * d), "twist_rad": [0.0] * 11}
    base = {"delta_c_contact": None, "torsion": [], "delta_b_linear": 0.03}
    out = R.summarise({**base, "compression": {**curve, "negative_eigenvalues": neg}})
    assert out["delta_b"] is None
    assert "lost stability by delta = 0.01:" in out["reasons"]["delta_b"]
    plain = R.summarise({**base, "compression": {**curve, "negative_eigenvalues": [0] * 11}})
    assert "no buckling in the twist mode" in plain["reasons"]["delta_b"]


def test_the_torque_free_compression_is_seeded_with_its_own_softest_mode(small_body):
    """The clamped linear mode holds the top; the torque-free compression's seed is the
    perfect part's torque-free tangent's lowest eigenvector, which turns the top rigidly
    about the axis: the same amplitude, a different shape, a rigid turn of the top."""
    from metagen.fe.rheometer import free_seed

    b = small_body
    bf, info = free_seed(b)
    assert "softest torque-free mode" in info["mode"]
    assert info["eigenvalue"] < info["next_eigenvalue"]
    assert bf.amplitude_mm == b.amplitude_mm and bf is not b
    assert bf.congruence is b.congruence is not None  # one T^T K T map for every body of it
    m, c = bf.wedge.mode, b.wedge.mode
    assert np.abs(m).max() == pytest.approx(1.0)
    assert abs(np.sum(m * c)) / (np.linalg.norm(m) * np.linalg.norm(c)) < 0.99
    X = b.wedge.nodes[b.wedge.top]
    U = m[b.wedge.top]
    turn = np.column_stack([-X[:, 1], X[:, 0]])  # a unit rigid turn about the axis
    k = float(np.sum(U[:, :2] * turn) / np.sum(turn * turn))
    assert abs(k) > 1e-4  # the top turns
    assert np.abs(U[:, :2] - k * turn).max() < 1e-9 and np.abs(U[:, 2]).max() < 1e-12
    assert np.allclose(bf.X, b.wedge.nodes + b.amplitude_mm * m)
    # the torque-free problem's own linear onset: far below the clamped tier's on two layers
    # (0.0074 against 0.025), and where the perfect part's path turns unstable (its tangent's
    # inertia, an independent measure: none negative at 0.9 of it, one at 1.1)
    onset = info["delta_b_linear"]
    assert 0.0 < onset < 0.5 * b.wedge.delta_b_linear
    perfect = body(b.design, replace(b.settings, imperfection=0.0), b.wedge)
    perfect.congruence = b.congruence
    pr = perfect.problem(True)
    rest = pr.rest()
    below, above = (pr.solve(f * onset * b.design.h0, 0.0, rest) for f in (0.9, 1.1))
    assert below.negative_eigenvalues == 0 and above.negative_eigenvalues >= 1


@pytest.mark.parametrize("ran", [("free",), ("clamped",), ()])
def test_the_charts_draw_any_subset_of_the_experiments(ran, monkeypatch):
    """`--experiments free` alone crashed in the chart of the rings (no clamped records):
    each compression that was not run is drawn empty with its reason, never an error. The
    charts leave matplotlib's global state alone: no pyplot, no backend switched (a caller's
    notebook keeps its own; they once called matplotlib.use("Agg"))."""
    import sys

    import matplotlib

    from metagen.io.rheometer_fe import charts

    def use(*_a, **_k):
        raise AssertionError("the charts switched matplotlib's backend")

    monkeypatch.setattr(matplotlib, "use", use)
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", None)  # importing it now fails

    d = [0.0, 0.01, 0.02]
    why = "not run: not asked for (--experiments)"

    def curve(name, on):
        if name not in on:
            return dict(delta=[], stress_over_Y=[], twist_rad=[], ring_rotation_rad=[], stopped=why)
        rings = [[0, 0], [0.1, -0.1], [0.2, -0.2]]
        return dict(delta=d, stress_over_Y=[0, 1e-3, 2e-3], twist_rad=[0, 0.1, 0.2],
                    ring_rotation_rad=rings, stopped="reached")  # fmt: skip

    data = {
        "compression": curve("free", ran),
        "compression_clamped": curve("clamped", ran),
        "torsion": [],
        "mesh": {"level": "coarse"},
        "delta_c_contact": None,
    }
    pngs = charts(data)
    assert set(pngs) == {"fe_compression", "fe_compression_clamped", "fe_torsion"}
    assert all(p.startswith(b"\x89PNG") for p in pngs.values())


@pytest.mark.parametrize(
    "values, scale",
    [
        ([-0.06, 0.0015, 0.0009, 0.00015], "symlog"),  # the paper's design, coarse: G_n
        ([-0.06, None, float("nan"), 0.0, 0.0015], "symlog"),  # gaps and a zero are skipped
        ([0.001, 0.002, -0.0015], "linear"),  # within SPREAD: a linear axis shows them
        ([0.0, None], "linear"),
        ([], "linear"),
    ],
)
def test_the_g_n_panel_goes_symmetric_log_only_where_a_linear_axis_flattens_it(values, scale):
    """Before the onset G_n is 40-400x its values past it: on a linear axis the buckled
    regime's G_n, and its sign (the result), lay flat on zero."""
    from matplotlib.figure import Figure

    from metagen.io.rheometer_fe import _spread_scale

    ax = Figure().subplots()
    label = _spread_scale(ax, values, "G_n / Y")
    assert ax.get_yscale() == scale
    assert label.startswith("G_n / Y") and (("symmetric log" in label) == (scale == "symlog"))
    if scale == "symlog":  # the linear part: the decade below the smallest magnitude
        small = min(abs(v) for v in values if v and np.isfinite(v))
        lin = ax.yaxis.get_transform().linthresh
        assert lin <= small < 10 * lin and np.log10(lin) == pytest.approx(round(np.log10(lin)))


def _turning_back(d):
    """0.7 sqrt(delta - 0.005) to a peak at 0.009, then falling linearly through zero at
    0.025 and on to the other sign (the paper's design, torque-free, does so by FE)."""
    up = 0.7 * np.sqrt(np.maximum(d - 0.005, 0.0))
    top = 0.7 * math.sqrt(0.004)
    return np.where(d <= 0.009, up, top * (0.025 - d) / 0.016)


def _slow_job(progress, save):
    import time

    save("free_so_far", [1, 2])
    progress(0.25)  # after the checkpoint: the test stops it once it sees this
    time.sleep(60.0)


def _dying_job(progress, save):
    import os

    os._exit(3)


def _failing_job(progress, save):
    raise ValueError("the child's own error")


def test_the_process_beside_shares_its_progress_and_checkpoints_and_fails_as_it_fails(tmp_path):
    """The torque-free compression's process (the fork beside the clamped side): its
    progress reaches this process, its checkpoints go to its own record, its result and its
    errors come back, and a stopped one is gone at once."""
    import time

    path = tmp_path / "key.free.partial.json"

    def job(progress, save):
        progress(0.5)
        save("free_so_far", [1])
        return {"records": [1, 2]}

    beside = R._Beside(job, path)
    assert beside.result(lambda: None) == {"records": [1, 2]}
    assert beside.finished and beside.fraction == 0.5
    assert json.loads(path.read_text()) == {"free_so_far": [1], "free": {"records": [1, 2]}}
    with pytest.raises(ValueError, match="the child's own error"):
        R._Beside(_failing_job, None).result(lambda: None)
    with pytest.raises(FEError, match="process stopped") as died:  # exit 1, no traceback
        R._Beside(_dying_job, None).result(lambda: None)
    assert died.value.exit_code == 1
    slow = R._Beside(_slow_job, tmp_path / "slow.json")
    t = time.monotonic()
    while slow.fraction < 0.25 and time.monotonic() - t < 30:
        time.sleep(0.01)
    slow.stop()
    assert time.monotonic() - t < 30 and not slow.finished
    assert json.loads((tmp_path / "slow.json").read_text()) == {"free_so_far": [1, 2]}


def test_beside_the_clamped_compression_the_torque_free_one_runs_in_its_own_process(
    tmp_path, monkeypatch, small_body
):
    """On two cores the torque-free compression runs in a process beside the clamped one:
    both curves come back whole, every step of both is counted, the progress reaches 1,
    and its checkpoint is a record of its own, read back by the next run."""
    import os

    import metagen.fe.rheometer as FR

    monkeypatch.setattr(FR, "body", lambda *a, **k: small_body)  # built once a run
    # the plumbing, not the seed (test_the_torque_free_compression_is_seeded_...): 5 s less
    monkeypatch.setattr(FR, "free_seed", lambda b: (b, {"mode": "the clamped body's"}))
    monkeypatch.setattr(R, "cores", lambda: 2)
    pids, seen = set(), []
    real = R._compression

    def where(b, free_rotation, *a, **k):
        pids.add((free_rotation, os.getpid()))
        return real(b, free_rotation, *a, **k)

    monkeypatch.setattr(R, "_compression", where)
    both = R.run(
        SMALL,
        SHORT,
        cache=tmp_path,
        experiments=("clamped", "free"),
        progress=lambda f, s: seen.append(f),
    )
    assert both["compression"]["delta"] == both["compression_clamped"]["delta"] == [0.0, 0.002]
    assert both["compression"]["twist_rad"][-1] != 0.0  # the top turned: free to rotate
    assert both["solver"]["steps"] == 2 and not both["solver"]["failures"]
    assert seen[-1] == pytest.approx(1.0) and seen == sorted(seen)
    assert (True, os.getpid()) not in pids and (False, os.getpid()) in pids
    records = {p.name: json.loads(p.read_text()) for p in tmp_path.glob("*.partial.json")}
    own = next(v for k, v in records.items() if ".free." in k)
    rest = next(v for k, v in records.items() if ".free." not in k)
    assert own["free"]["records"] == rest["free"]["records"] and "clamped" not in own
    again = R.run(SMALL, SHORT, cache=tmp_path, experiments=("free",))
    assert again["cached"] and again["compression"] == both["compression"]


def test_the_onset_law_is_fitted_on_the_twists_first_rise_only():
    """A twist that peaks and turns back: A and delta_b come from its first rise, the peak
    and where the twist changes sign are reported; fitted over every point between 20 and
    80 % of |phi| (the rule before), the sign change's branch gave delta_b < 0."""
    d = np.linspace(0.0, 0.05, 201)
    tw = _turning_back(d)
    A, db = R.twist_fit(d, tw)
    assert A == pytest.approx(0.7, rel=1e-6) and db == pytest.approx(0.005, rel=1e-6)
    peak = R.twist_peak(d, tw)
    assert peak["delta"] == pytest.approx(0.009) and peak["twist_rad"] == pytest.approx(
        0.7 * math.sqrt(0.004)
    )
    assert 0.025 <= peak["reverses_at_delta"] <= 0.025 + 0.05 / 200 + 1e-12
    rise = R.twist_peak(d, 0.7 * np.sqrt(np.maximum(d - 0.005, 0.0)))
    assert rise["reverses_at_delta"] is None and rise["at_last_state"] and not peak["at_last_state"]
    assert R.twist_fit(d, np.zeros_like(d)) is None and R.twist_peak(d, np.zeros_like(d)) is None


def test_a_cached_run_reads_back_with_todays_headline_numbers(tmp_path):
    """The headline numbers are a pure function of the curves: a finished record written by
    older rules (here: a nonsense delta_b) reads back with them recomputed, and the run's own
    reasons (the torsions', the domain's) kept."""
    d = np.linspace(0.0, 0.05, 201)
    s = Settings(delta_max=0.05, torsion_deltas=())
    stale = {
        "compression": {
            "delta": list(d),
            "stress_over_Y": list(0.1 * np.minimum(d, 0.005) + 0.002 * np.maximum(d - 0.005, 0)),
            "twist_rad": list(_turning_back(d)),
        },
        "delta_c_contact": None,
        "torsion": [],
        "compression_clamped": None,
        "delta_b": -0.13,
        "twist_coefficient": 0.095,
        "reasons": {"Yeff_pre_over_Y": "no state before half the onset", "torsion@0.1": "kept"},
    }
    (tmp_path / f"{R.cache_key(Design(), s)}.json").write_text(json.dumps(stale))
    data = R.run(Design(), s, cache=tmp_path)
    assert data["cached"] and data["delta_b"] == pytest.approx(0.005)
    assert data["twist_coefficient"] == pytest.approx(0.7)
    assert data["Yeff_pre_over_Y"] == pytest.approx(0.1)
    assert data["twist_peak"]["delta"] == pytest.approx(0.009)
    assert "Yeff_pre_over_Y" not in data["reasons"] and data["reasons"]["torsion@0.1"] == "kept"
    assert data["reasons"]["delta_c_contact"]


def test_a_part_without_facing_walls_has_no_contact_onset_and_strict_files(tmp_path):
    """Round pores have no walls that face each other across a void within the gap's reach,
    so the gap is undefined at every state: the run says there is no contact onset to find
    (once, not per compression), and no Infinity reaches its JSON (stdout or file) nor an
    "inf" its CSVs (an empty cell). Found by running random designs through the command."""
    args = ["test", "--tier", "fe", "--layers", "1", "--a", "0", "--b", "0", "--c", "4.2"]
    args += ["--delta-max", "0.002", "--delta", "0.001", "--phi-max", "0.01"]
    res = runner.invoke(app, [*args, "--out", str(tmp_path), "--name", "round", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output, parse_constant=_no_nan)
    assert data["delta_c_contact"] is None
    assert data["reasons"]["delta_c_contact"] == R.NO_FACING_WALLS == data["contact_reason"]
    for key in ("compression", "compression_clamped"):
        assert data[key]["gap_mm"] and all(g is None for g in data[key]["gap_mm"])
        assert data[key]["contact_reason"] == R.NO_FACING_WALLS
    folder = tmp_path / "round"
    json.loads((folder / "fe_rheometer.json").read_text(), parse_constant=_no_nan)
    for csv in folder.glob("*.csv"):
        text = csv.read_text()
        assert "inf" not in text and "nan" not in text.lower(), csv.name
    head, first = (folder / "fe_compression.csv").read_text().splitlines()[:2]
    assert first.split(",")[head.split(",").index("gap_mm")] == ""


def test_a_cached_run_without_facing_walls_reads_back_with_its_reason(tmp_path):
    """A record finished before that reason existed (its gaps inf, its reason a "smallest gap
    inf mm") reads back with the reason that is true of it."""
    d = list(np.linspace(0.0, 0.002, 3))
    s = Settings(delta_max=0.002, torsion_deltas=())
    old = "the facing pore walls did not touch by delta = 0.0020 (smallest gap inf mm of inf)"
    curve = {"delta": d, "stress_over_Y": d, "twist_rad": [0.0] * 3, "gap_mm": [math.inf] * 3}
    curve["ring_rotation_rad"] = [[0.0, 0.0]] * 3
    stale = {
        "compression": {**curve, "delta_c_contact": None, "contact_reason": old},
        "compression_clamped": {**curve, "delta_c_contact": None, "contact_reason": old},
        "delta_c_contact": None,
        "contact_reason": f"torque-free: {old}; clamped: {old}",
        "torsion": [],
        "reasons": {},
    }
    (tmp_path / f"{R.cache_key(Design(), s)}.json").write_text(json.dumps(stale))
    data = R.run(Design(), s, cache=tmp_path)
    assert data["cached"] and data["reasons"]["delta_c_contact"] == R.NO_FACING_WALLS
    assert data["compression"]["contact_reason"] == R.NO_FACING_WALLS
    assert data["compression_clamped"]["contact_reason"] == R.NO_FACING_WALLS


@pytest.mark.slow
def test_the_paper_design_buckles_at_the_linear_onset_twists_and_has_g_n_negative_before(
    tmp_path,
):
    """Issue 16's check on the paper's design at the coarse mesh: with a vanishing seed (0.5 %
    of the thinnest hinge) the clamped compression's onset (the rings' rotation) is within
    10 % of the linear tier's delta_b, G_n before buckling is negative (the torsion at
    delta = 0.002), and the torque-free compression, seeded with its own mode, twists past
    the onset and on, never turning back (to delta = 0.008)."""
    s = Settings(imperfection=0.005, delta_max=0.009, torsion_deltas=(0.002,))
    data = R.run(Design(), s, cache=tmp_path, experiments=("clamped", "torsion"))
    onset = data["compression_clamped"]["summary"]["delta_b"]
    assert onset == pytest.approx(data["delta_b_linear"], rel=0.10)
    (t,) = data["torsion"]
    assert t["delta"] == 0.002 and t["G_n_over_Y"] < 0
    from metagen.fe.rheometer import free_seed

    b, _seed = free_seed(body(Design(), replace(s, delta_max=0.008, torsion_deltas=())))
    recs, _steps, _kept, _why, _st = compress(b, True)
    delta = np.array([r["delta"] for r in recs])
    twist = np.abs([r["twist_rad"] for r in recs])
    assert twist[delta < 0.8 * onset].max() < 0.1 * twist[-1] and twist[-1] > 0.05
    assert np.all(np.diff(twist) > 0)  # on its first rise all the way: no turning back
