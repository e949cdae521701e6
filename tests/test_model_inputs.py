"""The model's inputs at their edges: every layer count, designs that never buckle, constants
far from the paper's, a spent time budget, and what a user reads (no NaN, a reason for every
missing value, no warning)."""

import json
import math
import time
import warnings
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import metagen.model.equilibrium as EQ
from metagen.design import Design
from metagen.errors import ParameterError
from metagen.model import ModelParams, chain, params_from_design, predict, solve
from metagen.model import experiments as X
from metagen.model.equilibrium import newton, reduced_min_eig
from metagen.model.params import DIMENSIONLESS_LIMITS, MAX_MODEL_LAYERS, MODEL_LIMITS
from metagen.model.predict import screen, screen_designs
from metagen.model.state import Loading
from metagen.rheometer import spring

PROPERTY = settings(
    max_examples=6,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
TOP_LEVEL = ("delta_b", "delta_c", "twist_coefficient", "G_n_peak")


def non_finite(obj, path="") -> list[str]:
    """Paths of every float NaN or inf in a JSON-like structure."""
    if isinstance(obj, float):
        return [] if math.isfinite(obj) else [path]
    if isinstance(obj, dict):
        return [p for k, v in obj.items() for p in non_finite(v, f"{path}.{k}")]
    if isinstance(obj, (list, tuple)):
        return [p for i, v in enumerate(obj) for p in non_finite(v, f"{path}[{i}]")]
    assert not isinstance(obj, np.generic), f"{path}: a numpy scalar ({obj!r}) is not JSON"
    return []


def check_contract(d: dict):
    """What Prediction.to_dict promises a reader."""
    assert non_finite(d) == []
    json.dumps(d, allow_nan=False)  # and it is JSON as it stands
    for key in TOP_LEVEL:
        if d[key] is None:
            assert d["reasons"].get(key), key
    for key, v in d["stiffness_over_Y"].items():
        if v is None:
            assert d["reasons"].get(f"stiffness_over_Y.{key}"), key
    sv = d["solver"]
    assert {"method", "converged", "max_residual_N_m", "timed_out", "time_budget_s"} <= set(sv)
    assert isinstance(d["notes"], list) and all(isinstance(n, str) for n in d["notes"])
    assert all(r["G_n_sign"] in ("-", "0", "+") for r in d["regimes"])
    if any("not positive anywhere" in n for n in d["notes"]):  # a note true of its numbers
        assert d["G_n_peak"]["G_n_over_Y"] <= 0


def test_a_peak_inside_the_zero_band_is_not_called_negative():
    """At delta = 0.1 alone the paper's column has G_n = +0.00045 Y: inside the 0 band, so
    no sign '+', yet positive; the note says it never leaves the band, not that it is
    nowhere positive."""
    d = predict(params_from_design(Design()), [0.1]).to_dict()
    check_contract(d)
    peak = d["G_n_peak"]["G_n_over_Y"]
    assert 0 < peak < d["zero_threshold"]
    assert any("never leaves the 0 band" in n for n in d["notes"])


# ------------------------------------------------------------------------- layer counts
def test_one_beam_is_set_by_the_plates_and_trivially_stable():
    p = params_from_design(Design(layers=1))
    pr = predict(p)
    d = pr.to_dict()
    check_contract(d)
    assert pr.all_converged and d["solver"]["converged"]
    assert any("one beam" in n for n in d["notes"])
    # one beam with its height and travel held: tilt and stretch follow from the plates, the
    # forces from the beam's two equations (rotated into P, S); no mode is left to be unstable
    delta, gamma = np.array([0.05, 0.2]), 0.03
    st_ = solve(p, Loading.gap(p, delta, gamma))
    th = np.arctan2(gamma, 1.0 - delta)
    e = np.hypot(1.0 - delta, gamma) - 1.0
    T = (2.0 * p.kb * th) / (p.a0 * (1.0 + e))  # below contact: no arm force
    P = -p.k * p.a0 * e * np.cos(th) + T * np.sin(th)
    S = p.k * p.a0 * e * np.sin(th) + T * np.cos(th)
    assert np.allclose(st_.theta[:, 0], th, atol=1e-12)
    assert np.allclose(st_.P, P, rtol=1e-9) and np.allclose(st_.S, S, rtol=1e-9)
    assert np.all(st_.min_eig == np.inf) and st_.stable.all()


@pytest.mark.parametrize("layers", [2, 3, MAX_MODEL_LAYERS])
def test_short_and_the_tallest_columns_end_to_end(layers):
    t0 = time.perf_counter()
    pr = predict(params_from_design(Design(layers=layers)))
    assert time.perf_counter() - t0 < 5.0
    d = pr.to_dict()
    check_contract(d)
    assert d["solver"]["converged"] and not d["solver"]["timed_out"]
    # the surrogate gives other layer counts their own constants (clamp effects, from FE)
    assert d["delta_b"] == pytest.approx(chain.delta_b(params_from_design(Design(layers=layers))))
    assert d["twist_coefficient"] == pytest.approx(5.55 * layers / 4, rel=0.02)


def test_the_block_solver_of_tall_columns_agrees_with_the_dense_one(monkeypatch):
    p = replace(ModelParams(), l=20)
    d = np.linspace(0.0, 0.25, 11)
    rng = np.random.default_rng(0)
    th, e, P = chain.uniform_state(p, d, np.where(rng.random((11, 20)) < 0.5, 1.0, -1.0))
    th = th + rng.normal(0.0, 1e-3, th.shape)
    for ld in (Loading.gap(p, d, 0.01), Loading.torsion_free(p, d)):
        blocks = newton(p, ld, th, e, P, np.zeros(11))
        monkeypatch.setattr(EQ, "DENSE_UP_TO", 1000)
        dense = newton(p, ld, th, e, P, np.zeros(11))
        monkeypatch.setattr(EQ, "DENSE_UP_TO", 16)
        assert blocks.converged.all() and dense.converged.all()
        assert np.allclose(blocks.theta, dense.theta, atol=1e-11)
        assert np.allclose(blocks.P, dense.P, rtol=1e-10)
        assert np.allclose(blocks.min_eig, dense.min_eig, rtol=1e-9, atol=1e-12)


# ------------------------------------------------------------------ no buckling, no NaN
@pytest.mark.parametrize("change", [{"c": 3.0}, {"a": 0.0, "b": 0.0, "c": 4.2}])
def test_a_design_that_never_buckles_says_why(change):
    p = params_from_design(Design(**change))
    q = p.bending_ratio
    assert q >= 0.25
    pr = predict(p)
    d = pr.to_dict()
    check_contract(d)
    for key in ("delta_b", "delta_c", "twist_coefficient"):
        assert d[key] is None
    assert f"{q:.3g}" in d["reasons"]["delta_b"] and ">= 1/4" in d["reasons"]["delta_b"]
    assert d["stiffness_over_Y"]["buckling"] is None
    assert "stiffness_over_Y.self_contact" in d["reasons"]
    assert d["stiffness_over_Y"]["pre_buckling"] > 0
    # the regimes are the sweep's own signs, no windows made up
    signs = {"-" if g < -0.005 else "+" if g > 0.005 else "0" for g in pr.G_n_over_Y}
    assert {r["G_n_sign"] for r in d["regimes"]} == signs
    fast = screen([p])[0]
    assert non_finite(fast) == [] and fast["delta_b"] is None and "delta_b" in fast["reasons"]
    assert "never buckles" in fast["tier"] and "source" in fast
    assert fast["regimes"][0]["G_n_sign"] == d["regimes"][0]["G_n_sign"]


def test_an_onset_beyond_the_sweep_is_a_note():
    base = ModelParams()
    p = base.with_overrides(kb=0.21 * base.k * base.a0**2 / 2)  # delta_b (1 - delta_b) = 0.21
    d = predict(p, np.linspace(0.0, 0.25, 11)).to_dict()
    check_contract(d)
    assert d["delta_b"] == pytest.approx(0.3)
    assert any("delta_b = 0.3 lies beyond the sweep's largest pre-compression 0.25" in n
               for n in d["notes"])  # fmt: skip


@st.composite
def any_design(draw):
    kw = dict(
        a=draw(st.floats(-0.4, 0.4)),
        b=draw(st.floats(-0.3, 0.4)),
        c=draw(st.floats(0.5, 6.0)),
        pores=draw(st.integers(3, 16)),
        layers=draw(st.integers(1, 12)),
        pitch_z=draw(st.floats(4.0, 16.0)),
    )
    try:
        return Design(**kw)
    except ParameterError:
        assume(False)


@PROPERTY
@given(any_design())
def test_every_valid_design_predicts_without_nan(design):
    try:
        p = params_from_design(design)
    except ParameterError as exc:
        assert "mapping" in str(exc)
        return
    d = predict(p).to_dict()
    check_contract(d)
    for row in screen_designs([design]):
        assert non_finite(row) == []
        for key in ("delta_b", "delta_c"):
            assert row[key] is not None or row["reasons"].get(key)


# -------------------------------------------------------------------- model constants
def test_the_limits_table():
    assert set(MODEL_LIMITS) == {"k", "kb", "alpha", "r", "youngs"}
    paper = {"k": 1331.0, "kb": 8.4e-4, "alpha": 0.54, "r": 4.7e-3, "youngs": 3.63e6}
    for name, (lo, hi, unit) in MODEL_LIMITS.items():
        assert isinstance(unit, str) and lo < paper[name] < hi
        assert hi / lo > 1e4 or name == "alpha"  # generous: orders of magnitude
    for lo, hi, formula, movers in DIMENSIONLESS_LIMITS.values():
        assert lo < hi and formula and set(movers) <= set(MODEL_LIMITS)


@pytest.mark.parametrize(
    "kw,name",
    [
        (dict(k=1e-320), "k"),  # used to divide by zero
        (dict(k=1e-30), "k"),
        (dict(k=1e-12), "k"),  # ran 421 s
        (dict(k=1e300), "k"),  # 214 s, ending with max_residual null
        (dict(r=1e157), "r"),  # --arm-radius 1e160 (mm): eigenvalues did not converge
        (dict(r=1e147), "r"),
        (dict(youngs=1e300), "youngs"),
        (dict(kb=-1.0), "kb"),
        (dict(k=1e-5), "k"),  # in range itself, but 2 k_b/(k a0^2) = 1.7e6 with the paper's kb
    ],
)
def test_constants_out_of_range_are_refused_by_name(kw, name):
    t0 = time.perf_counter()
    with pytest.raises(ParameterError) as err:
        if "youngs" in kw:
            params_from_design(Design(), youngs=kw["youngs"])
        else:
            params_from_design(Design()).with_overrides(**kw)
    assert err.value.name == name and time.perf_counter() - t0 < 0.5
    if kw == dict(k=1e-5):
        assert "Change k" in str(err.value) and "2 k_b / (k a0^2)" in str(err.value)


def test_a_valid_design_far_from_the_fe_data_says_so():
    # three pin-prick pores a metre apart: the surrogate knows nothing there, and says so
    tiny = Design(pitch_z=1000.0, c=0.01, pores=3)
    far = params_from_design(tiny).source["extrapolation"]
    assert len(far) == 1 and far[0].startswith("outside the FE data: k_b known only to")
    # the user's Y alone moves k_b out: Y is named
    big = Design(r_outer=600, r_inner=300, pitch_z=400, c=160)
    with pytest.raises(ParameterError) as err:
        params_from_design(big, youngs=1e13)
    assert err.value.name == "youngs"
    assert screen_designs([tiny])[0]["reasons"]["delta_b"]


@pytest.mark.slow
def test_the_tallest_column_with_a_soft_hinge_is_bounded():
    # --layers 11 --kb 3.6e-9 took 15 s and did not converge
    p = params_from_design(Design(layers=11)).with_overrides(kb=3.6e-9)
    t0 = time.perf_counter()
    d = predict(p).to_dict()
    assert time.perf_counter() - t0 < 8.0
    check_contract(d)
    if not d["solver"]["converged"]:
        assert any("not converged" in n for n in d["notes"])


def test_a_hard_column_stops_at_its_time_budget_and_says_so():
    # the same column (about 1.2 s to its end here) under a 0.3 s budget: it returns what
    # it has, flagged, not a hang
    p = params_from_design(Design(layers=11)).with_overrides(kb=3.6e-9)
    t0 = time.perf_counter()
    d = predict(p, time_budget_s=0.3).to_dict()
    assert time.perf_counter() - t0 < 0.3 + 3.0  # one Newton batch may finish past it
    check_contract(d)
    assert d["solver"]["timed_out"] and not d["solver"]["converged"]
    assert any("time budget of 0.3 s ran out" in n for n in d["notes"])


def test_convergence_is_measured_against_the_terms_of_each_row():
    # a stiff hinge (k_b >> k a0^2): the tilt rows resolve to eps k_b, far above eps k a0^2;
    # measured against k a0^2 alone Newton never converged, and every state went to release
    p = ModelParams().with_overrides(kb=600.0)
    ld = Loading.gap(p, [0.05, 0.1, 0.2], 0.2)
    t0 = time.perf_counter()
    st_ = solve(p, ld)
    assert st_.converged.all() and st_.stable.all()
    assert time.perf_counter() - t0 < 0.1


def test_the_time_budget_ends_a_prediction_and_says_so():
    t0 = time.perf_counter()
    d = predict(ModelParams(), time_budget_s=0.002).to_dict()
    assert time.perf_counter() - t0 < 1.0
    check_contract(d)
    assert d["solver"]["timed_out"] and d["solver"]["time_budget_s"] == 0.002
    assert any("time budget of 0.002 s ran out" in n for n in d["notes"])
    data = spring.run(ModelParams(), large_steps=10, time_budget_s=0.002)
    assert data["solver"]["timed_out"] and spring.summary(data)["timed_out"]
    with pytest.raises(ParameterError):
        predict(ModelParams(), time_budget_s=0.0)


@st.composite
def any_constants(draw):
    """k, alpha, Y log-uniform (alpha uniform) inside MODEL_LIMITS; k_b and r either the same
    way or through their dimensionless groups (so that most draws are accepted)."""

    def log_uniform(lo, hi):
        return 10.0 ** draw(st.floats(math.log10(lo), math.log10(hi)))

    a0 = ModelParams().a0
    kw = dict(k=log_uniform(*MODEL_LIMITS["k"][:2]))
    kw["alpha"] = draw(st.floats(*MODEL_LIMITS["alpha"][:2]))
    if draw(st.booleans()):
        kw["kb"], kw["r"] = (
            log_uniform(*MODEL_LIMITS["kb"][:2]),
            log_uniform(*MODEL_LIMITS["r"][:2]),
        )
    else:
        kw["kb"] = log_uniform(*DIMENSIONLESS_LIMITS["bending_ratio"][:2]) * kw["k"] * a0 * a0 / 2
        kw["r"] = a0 * math.sqrt(log_uniform(1e-8, DIMENSIONLESS_LIMITS["arm_ratio"][1]))
    return kw, log_uniform(*MODEL_LIMITS["youngs"][:2])


@settings(
    max_examples=10, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(any_constants())
def test_any_accepted_constants_return_in_time_with_no_nan(constants):
    kw, youngs = constants
    t0 = time.perf_counter()
    try:
        p = params_from_design(Design(), youngs=youngs).with_overrides(**kw)
    except ParameterError:
        return  # the only exception allowed: a refusal that names the constant
    d = predict(p, np.linspace(0.0, 0.25, 11), time_budget_s=2.0).to_dict()
    assert time.perf_counter() - t0 < 4.0
    check_contract(d)


# ---------------------------------------------------------------------- the interface
def test_an_unknown_method_is_a_parameter_error():
    p = ModelParams()
    for call in (
        lambda: predict(p, method="bogus"),
        lambda: solve(p, Loading.gap(p, [0.1], 0.0), method="bogus"),
    ):
        with pytest.raises(ParameterError) as err:
            call()
        assert err.value.name == "method"
        assert err.value.expected == "one of chain, newton, lbfgs, nelder-mead"


def test_no_numpy_warning_leaks_from_the_model():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for p in (
            ModelParams(),
            params_from_design(Design(c=3.0)),
            params_from_design(Design(layers=1)),
            ModelParams().with_overrides(k=2e-3),
            ModelParams().with_overrides(r=0.04, alpha=1e-6),
        ):
            check_contract(predict(p, np.linspace(0.0, 0.25, 6)).to_dict())
        p = ModelParams()
        d = np.array([0.05, 0.13, 0.2])
        start = solve(p, Loading.gap(p, d, 0.0))
        for method in ("lbfgs", "nelder-mead"):  # the optimisers' far probes overflowed
            solve(p, Loading.gap(p, d, 0.004), method=method, start=start)
        data = spring.run(p, large_steps=20)
        assert non_finite(spring.summary(data)) == []
        for rows in spring.tables(data).values():
            assert non_finite(rows) == []
        big = X.large_torsion(p, 0.13, phi_max=1.0, steps=10)
        assert np.isfinite(big["G_n_over_Y"]).all() and np.isfinite(big["G_s_over_Y"]).all()
        reduced_min_eig(p, Loading.gap(p, [0.1], 0.0), *chain.uniform_state(p, [0.1], [[1] * 4]),
                        np.zeros(1))  # fmt: skip
