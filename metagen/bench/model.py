"""Benchmarks of the spring model: its solution methods against each other and a 30-digit
reference, the paper's formulas, the screen, and the commands' floors."""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time

from ..design import Design
from . import fresh, say

# ------------------------------------------------------------------------------- model
MODEL_METHODS = ("chain", "newton", "lbfgs", "nelder-mead", "nelder-mead-penalty")


def _penalty_nm(p, ld, start, mu: float = 1e6):
    """Nelder-Mead on (theta, e) with the held lengths as a quadratic penalty mu c^2: the
    variant the paper's setup suggests when constraints are not eliminated."""
    import numpy as np
    from scipy.optimize import minimize

    from ..model.equilibrium import energy, lengths
    from ..model.state import State

    B, l = start.theta.shape
    out_t, out_e = np.zeros((B, l)), np.zeros((B, l))
    ok = np.zeros(B, bool)
    ref = p.k * p.a0**2
    for i in range(B):

        def f(z, i=i):
            th, e = z[:l][None], z[l:][None]
            H, X = lengths(p, th, e)
            c = np.array([(H[0] - ld.height[i]) / p.a0, (X[0] - ld.travel[i]) / p.a0])
            return energy(p, th, e)[0] / ref + mu * (c @ c)

        z0 = np.concatenate([start.theta[i], start.e[i]])
        res = minimize(
            f,
            z0,
            method="Nelder-Mead",
            options={
                "xatol": 1e-10,
                "fatol": 1e-16,
                "maxiter": 20000,
                "maxfev": 20000,
                "adaptive": True,
            },
        )
        out_t[i], out_e[i], ok[i] = res.x[:l], res.x[l:], bool(res.success)
    # its forces: the penalty's multipliers, -2 mu c (scaled back to N)
    H, X = lengths(p, out_t, out_e)
    P = 2 * mu * ref / p.a0 * (H - ld.height) / p.a0
    S = -2 * mu * ref / p.a0 * (X - ld.travel) / p.a0
    return State(
        out_t, out_e, P, S, energy(p, out_t, out_e), np.full(B, np.nan), ok, np.full(B, np.nan), 0
    )


def _follow(p, method, d, gammas, start):
    """A fixed-gap path by one method; returns (F, Fs, converged, seconds, solves)."""
    import numpy as np

    from ..model.solve import solve
    from ..model.state import Loading

    st, F, Fs, conv = start, [p.n * start.P], [p.n * start.S], [start.converged]
    t0 = time.perf_counter()
    for g in gammas[1:]:
        ld = Loading.gap(p, d, g)
        st = (
            _penalty_nm(p, ld, st)
            if method == "nelder-mead-penalty"
            else solve(p, ld, method=method, start=st)
        )
        F.append(p.n * st.P)
        Fs.append(p.n * st.S)
        conv.append(st.converged)
    sec = time.perf_counter() - t0
    return np.array(F), np.array(Fs), np.array(conv), sec, (len(gammas) - 1) * len(d)


def model_methods(quick: bool = False, progress=None) -> dict:
    """Every method on the same fixed-gap G_n/G_s sweep and large-torsion path, scored
    against the chain method's states, which are verified against a 30-digit mpmath Newton
    on sample states (the ``reference`` entry)."""
    import numpy as np

    from ..model import ModelParams
    from ..model import experiments as X
    from ..model.predict import DEFAULT_DELTAS
    from ..model.reference import refine
    from ..model.solve import solve
    from ..model.state import Loading

    p = ModelParams()
    # the sweep predict runs (51 pre-compressions x 20 steps); the penalty variant, at
    # half a second a solve, gets a few of them
    d = DEFAULT_DELTAS[::5] if quick else DEFAULT_DELTAS
    phi = X.phi_grid()
    gammas = phi * p.mean_radius / p.h0
    start = solve(p, Loading.gap(p, d, 0.0))
    # the reference, checked at 30 digits on a sample of its states
    ref_F, ref_Fs, _, ref_sec, _ = _follow(p, "chain", d, gammas, start)
    checks = []
    for i in range(0, len(d), max(1, len(d) // 10)):
        st = solve(p, Loading.gap(p, d[i : i + 1], gammas[-1:]))
        th, e, P, S, E, res = refine(p, d[i], gammas[-1], st.theta[0], st.e[0], st.P[0], st.S[0])
        checks.append(
            max(
                abs(float(P) - st.P[0]) / max(abs(float(P)), 1e-12),
                abs(float(S) - st.S[0]) / max(abs(float(P)), 1e-12),
            )
        )
    gn_ref, gs_ref = X.fit_moduli(p, d, phi, ref_F - ref_F[0], ref_Fs)
    fscale = np.abs(ref_F).max()
    rows = []
    for m in MODEL_METHODS:
        say(progress, f"model: {m}")
        if m == "nelder-mead-penalty":
            pick = [
                int(np.argmin(np.abs(d - x))) for x in ((0.13,) if quick else (0.05, 0.13, 0.2))
            ]
            dd, sub = d[pick], pick
        elif m == "nelder-mead" and quick:  # 50 ms a solve: three pre-compressions
            pick = [int(np.argmin(np.abs(d - x))) for x in (0.05, 0.13, 0.2)]
            dd, sub = d[pick], pick
        else:
            dd, sub = d, slice(None)
        s0 = start.take(np.arange(len(d))[sub])
        # --quick: the penalty variant (a quarter second a solve) walks the first 5 steps
        K = 6 if quick and m == "nelder-mead-penalty" else len(gammas)
        F, Fs, conv, sec, n = _follow(p, m, dd, gammas[:K], s0)
        rF, rFs = ref_F[:K][:, sub], ref_Fs[:K][:, sub]
        err_F = np.abs(F - rF).max() / fscale
        err_Fs = np.abs(Fs - rFs).max() / fscale
        if K == len(gammas):
            gn, gs = X.fit_moduli(p, dd, phi, F - F[0], Fs)
            err_G = np.abs(gn - gn_ref[sub]).max() / np.abs(gn_ref).max()
        else:  # too short a path to fit the moduli over
            err_G = None
        good = (np.abs(F - rF) <= 1e-6 * fscale) & (np.abs(Fs - rFs) <= 1e-6 * fscale)
        rows.append(
            {
                "name": m,
                "seconds_per_solve": sec / n,
                "sweep_seconds": sec,
                "solves": n,
                "max_force_rel_error": float(max(err_F, err_Fs)),
                "max_G_n_rel_error": None if err_G is None else float(err_G),
                "converged_rate": float(conv[1:].mean()),
                "success_rate": float(good[1:].mean()),
            }
        )
    by = {r["name"]: r for r in rows}
    # the analytic tier: formulas against the model's exact values
    from ..model import chain

    t0 = time.perf_counter()
    for _ in range(1000):
        chain.delta_b_formula(p), chain.delta_c_formula(p), chain.twist_coefficient_formula(p)
    t_formula = (time.perf_counter() - t0) / 1000
    t0 = time.perf_counter()
    for _ in range(100):
        chain.delta_b(p), chain.delta_c(p)
    t_exact = (time.perf_counter() - t0) / 100
    comp = X.compression(
        p, np.linspace(chain.delta_b(p), chain.delta_c(p), 40)[1:-1], clamped=False
    )
    A_fit = X.twist_fit(p, comp, chain.delta_c(p))
    formulas = [
        {
            "name": "delta_b formula 2kb/(k a0^2)",
            "seconds": t_formula,
            "abs_error": abs(chain.delta_b_formula(p) - chain.delta_b(p)),
        },
        {
            "name": "delta_c formula (1 - cos th_c) + delta_b",
            "seconds": t_formula,
            "abs_error": abs(chain.delta_c_formula(p) - chain.delta_c(p)),
        },
        {
            "name": "twist A = (h0/R) sqrt 2",
            "seconds": t_formula,
            "abs_error": abs(chain.twist_coefficient_formula(p) - A_fit),
        },
        {
            "name": "delta_b, delta_c exact (chain closed form)",
            "seconds": t_exact,
            "abs_error": 0.0,
        },
        _screen_tier(p),
    ]
    nm, ch = by["nelder-mead"], by["chain"]
    # per solve, on the same problems (in --quick Nelder-Mead runs a subset of the sweep)
    speedup = nm["seconds_per_solve"] / ch["seconds_per_solve"]
    return {
        "methods": rows,
        "speedup_vs_nelder_mead": speedup,
        "reference": {
            "method": "chain, checked by 30-digit mpmath Newton",
            "max_rel_difference": float(max(checks)),
            "states": len(checks),
        },
        "formulas": formulas,
        "sweep": {"deltas": len(d), "phi_steps": len(phi) - 1},
    }


def _screen_tier(p) -> dict:
    """The G_n windows from the closed forms against the full sweep's, for the paper's model:
    the largest difference of a window boundary (the sweep's grid is 0.005)."""
    from ..model.predict import predict, screen

    t0 = time.perf_counter()
    for _ in range(100):
        fast = screen([p])[0]["regimes"]
    sec = (time.perf_counter() - t0) / 100
    full = predict(p).regimes
    f = next(r for r in fast if r["G_n_sign"] == "+")
    s = next(r for r in full if r["G_n_sign"] == "+")
    return {
        "name": "G_n windows, analytic tier (screen)",
        "seconds": sec,
        "abs_error": max(abs(f["from"] - s["from"]), abs(f["to"] - s["to"])),
    }


def format_model(res: dict) -> str:
    lines = [
        f"model benchmark: fixed-gap sweep, {res['sweep']['deltas']} pre-compressions x "
        f"{res['sweep']['phi_steps']} torsion steps; reference = chain, within "
        f"{res['reference']['max_rel_difference']:.1e} of 30-digit mpmath"
    ]
    lines.append(
        f"  {'method':<20} {'ms/solve':>9} {'force err':>10} {'G_n err':>9} {'success':>8}"
    )
    for r in res["methods"]:
        lines.append(
            f"  {r['name']:<20} {r['seconds_per_solve'] * 1e3:9.3f} "
            f"{r['max_force_rel_error']:10.1e} "
            + (
                f"{r['max_G_n_rel_error']:9.1e} "
                if r["max_G_n_rel_error"] is not None
                else f"{'(short)':>9} "
            )
            + f"{r['success_rate']:8.0%}"
        )
    lines.append(
        f"  chain is {res['speedup_vs_nelder_mead']:.0f}x faster than Nelder-Mead per solve, "
        "on the same sweep"
    )
    for f in res["formulas"]:
        lines.append(f"  {f['name']:<44} error {f['abs_error']:.2e}  ({f['seconds'] * 1e6:.1f} us)")
    g = res.get("goals")
    if g:
        lines.append(
            f"  end to end, median of {g.get('repeats', 3)} fresh processes: metagen predict "
            f"--json {g['predict_seconds']:.2f} s (goal 0.35), metagen test "
            f"{g['test_seconds']:.2f} s (goal 2.5); baselines: python -c 'import numpy' "
            f"{g.get('import_numpy_seconds', float('nan')):.2f} s, metagen --version "
            f"{g.get('version_seconds', float('nan')):.2f} s"
        )
        lines.append(
            f"  {g['designs']} designs screened in {g['screen_designs_seconds']:.2f} s "
            f"({g['screen_designs_seconds_with_construction']:.2f} s with building the "
            f"Design objects; {g['screen_params_seconds'] * 1e3:.0f} ms from model "
            "constants; goal 2 s)"
        )
    return "\n".join(lines)


def model_goals(repeats: int = 5, progress=None) -> dict:
    """The speed goals, measured here: predict and test end to end in fresh processes, and
    1,000 designs' onsets and G_n windows through the API (the analytic tier)."""
    from ..model.predict import screen, screen_designs

    def cli(*args, repeats=repeats):
        times = []
        with tempfile.TemporaryDirectory() as tmp:
            for _ in range(repeats):
                cmd = [sys.executable, "-m", "metagen.cli", *args]
                if args[0] == "test":
                    cmd += ["--out", tmp]
                t0 = time.perf_counter()
                subprocess.run(cmd, check=True, capture_output=True)
                times.append(time.perf_counter() - t0)
        return statistics.median(times)

    grid = [
        (a, b, c)
        for a in (-0.23, -0.22, -0.21, -0.2, -0.19)
        for b in (0.26, 0.27, 0.28, 0.29, 0.3)
        for c in (4.5, 4.55, 4.6, 4.65, 4.7, 4.72, 4.74, 4.76)
    ]
    t0 = time.perf_counter()
    designs = [
        Design(a=a, b=b, c=c, layers=4 + i % 5) for i, (a, b, c) in enumerate((grid * 5)[:1000])
    ]
    t1 = time.perf_counter()
    screened = screen_designs(designs)
    t2 = time.perf_counter()
    from ..model.params import params_from_design

    params = [params_from_design(d) for d in designs]
    t3 = time.perf_counter()
    screen(params)
    t4 = time.perf_counter()
    say(progress, "model: predict and test end to end")
    return {
        "repeats": repeats,
        "predict_seconds": cli("predict", "--json"),
        "test_seconds": cli("test"),
        "import_numpy_seconds": fresh("import numpy", repeats),
        "version_seconds": cli("--version"),
        "designs": len(screened),
        "screen_designs_seconds": t2 - t1,
        "screen_designs_seconds_with_construction": t2 - t0,
        "screen_params_seconds": t4 - t3,
    }


def run_model(quick: bool = False, progress=None) -> dict:
    res = model_methods(quick=quick, progress=progress)
    res["goals"] = model_goals(repeats=2 if quick else 5, progress=progress)
    return res
