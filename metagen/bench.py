"""Benchmarks: timings side by side with their baselines, never part of the tests.

``geometry``: the default part by every build strategy in one run (median of repeats, kernel
time only: contour to finished solid, after imports and one warm-up), the project's build at
4, 16 and 64 layers, and ``metagen build`` end to end in a fresh process (imports included).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace

from .design import Design


def _median_time(fn, repeats: int) -> tuple[float, object]:
    fn()  # warm-up: first-call costs are start-up, not kernel
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def geometry_strategies(design: Design, repeats: int = 7) -> list[dict]:
    """Every strategy on the same design: median seconds, triangles, genus, correctness."""
    from .errors import GeometryError
    from .geometry import STRATEGIES

    rows = []
    for name, builder in STRATEGIES.items():
        try:
            sec, solid = _median_time(lambda b=builder: b(design), repeats)
            rows.append(
                {
                    "strategy": name,
                    "seconds": sec,
                    "triangles": solid.num_tri(),
                    "genus": solid.genus(),
                    "volume_mm3": solid.volume(),
                    "ok": True,
                }
            )
        except GeometryError as exc:  # a baseline that breaks is a finding, not a crash
            rows.append(
                {
                    "strategy": name,
                    "seconds": float("nan"),
                    "triangles": 0,
                    "genus": -1,
                    "volume_mm3": float("nan"),
                    "ok": False,
                    "error": str(exc),
                }
            )
    return rows


def geometry_scaling(design: Design, layer_counts=(4, 16, 64), repeats: int = 5) -> list[dict]:
    from .geometry import build_part

    rows = []
    for layers in layer_counts:
        d = replace(design, layers=layers)
        sec, solid = _median_time(lambda d=d: build_part(d), repeats)
        rows.append(
            {
                "layers": layers,
                "seconds": sec,
                "triangles": solid.num_tri(),
                "seconds_per_layer": sec / layers,
            }
        )
    return rows


def _stage(progress, stage: str, fn):
    _say(progress, stage)
    return fn()


def check_timing(repeats: int = 5) -> dict:
    """``metagen check`` of the default part: the check itself (load, mesh statistics, the
    thinnest wall), median of repeats, and the whole command in a fresh process."""
    from .api import build
    from .io.meshfiles import load_mesh, stl_bytes
    from .printability import check_file

    part = build(Design())
    with tempfile.TemporaryDirectory() as tmp:
        path = f"{tmp}/part.stl"
        with open(path, "wb") as f:
            f.write(stl_bytes(part.vertices, part.faces))
        sec, verdict = _median_time(lambda: check_file(load_mesh(path), part.printer), repeats)
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "metagen.cli", "check", path], capture_output=True, check=False
        )
        cli = time.perf_counter() - t0
    return {
        "triangles": int(part.stats.triangles),
        "seconds_median": sec,
        "command_seconds": cli,
        "thinnest_wall_mm": verdict.checks["thinnest_wall_mm"],
        "goal_seconds": 1.0,
    }


def end_to_end(args=("--layers", "4", "--a", "-0.21", "--b", "0.28"), repeats: int = 3) -> dict:
    """``metagen build`` in a fresh interpreter, imports and file writing included."""
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "metagen.cli", "build", *args, "--out", tmp]
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            times.append(time.perf_counter() - t0)
    return {
        "command": "metagen build " + " ".join(args),
        "seconds_median": statistics.median(times),
        "seconds_all": times,
    }


TOLERANCES = (0.2, 0.1, 0.05, 0.025, 0.01, 0.005, 0.002)
PRINTER_RESOLUTION_MM = 0.1


def tolerance_sweep(
    design: Design, tolerances=TOLERANCES, strategies=None, repeats: int = 3
) -> list[dict]:
    """Build time against accuracy over the chord tolerance, one row per (strategy, tol).

    Accuracy, all against the exact part: the volume against the contour integral, the
    largest sampled deviation of the mesh from the exact walls and pores, and the error of
    the thinnest vertical-beam ligament measured on the mesh (both walls).
    """
    import numpy as np

    from .errors import GeometryError
    from .geometry import STRATEGIES
    from .geometry.measure import hinge_ligaments, max_deviation

    rows = []
    for tol in tolerances:
        d = replace(design, tolerance=tol)
        exact_v = d.volume_exact
        for name in strategies or STRATEGIES:
            builder = STRATEGIES[name]
            row = {"strategy": name, "layers": d.layers, "tolerance_mm": tol}
            try:
                sec, solid = _median_time(lambda b=builder, d=d: b(d), repeats)
            except GeometryError as exc:
                rows.append(
                    {
                        **row,
                        "seconds": float("nan"),
                        "triangles": 0,
                        "stl_bytes": 0,
                        "volume_rel_error": float("nan"),
                        "max_deviation_mm": float("nan"),
                        "ligament_error_mm": float("nan"),
                        "ok": False,
                        "error": str(exc),
                    }
                )
                continue
            mesh = solid.to_mesh()
            v = np.asarray(mesh.vert_properties, dtype=np.float32)[:, :3]
            f = np.asarray(mesh.tri_verts, dtype=np.int64)
            dev = max_deviation(v, f, d)
            hinge = hinge_ligaments(v, f, d)
            lig_err = max(
                abs(hinge["outer"] - d.ligaments_outer.circumferential_hinge),
                abs(hinge["inner"] - d.ligaments_inner.circumferential_hinge),
            )
            rows.append(
                {
                    **row,
                    "seconds": sec,
                    "triangles": solid.num_tri(),
                    "stl_bytes": 84 + 50 * solid.num_tri(),
                    "volume_rel_error": abs(solid.volume() - exact_v) / exact_v,
                    "max_deviation_mm": dev["max"],
                    "ligament_error_mm": lig_err,
                    "ok": True,
                }
            )
    return rows


def _say(progress, stage: str) -> None:
    if progress is not None:
        progress(stage)


def run_geometry(repeats: int = 7, quick: bool = False, progress=None) -> dict:
    """Every geometry timing; ``progress(stage)`` is told each stage as it starts."""
    design = Design()
    if quick:
        repeats = min(repeats, 3)
    _say(progress, "geometry: strategies")
    strategies = geometry_strategies(design, repeats)
    by = {r["strategy"]: r for r in strategies}
    ratio = by["naive"]["seconds"] / by["symmetric"]["seconds"] if by["naive"]["ok"] else None
    return {
        "design": f"paper default, tolerance {design.tolerance:g} mm",
        "repeats": repeats,
        "strategies": strategies,
        "speedup_vs_naive": ratio,
        "speedup_vs_batch": by["batch"]["seconds"] / by["symmetric"]["seconds"],
        "scaling": _stage(
            progress,
            "geometry: scaling",
            lambda: geometry_scaling(design, (4, 16) if quick else (4, 16, 64)),
        ),
        "end_to_end": _stage(
            progress, "geometry: build end to end", lambda: end_to_end(repeats=1 if quick else 5)
        ),
        "check": _stage(progress, "check: the default part", lambda: check_timing(repeats)),
        "points": _stage(
            progress,
            "geometry: tolerance sweep",
            lambda: [
                *tolerance_sweep(
                    design, TOLERANCES[:4] if quick else TOLERANCES, repeats=1 if quick else 3
                ),
                *tolerance_sweep(
                    replace(design, layers=16),
                    TOLERANCES[:3] if quick else TOLERANCES,
                    strategies=("symmetric", "batch"),
                    repeats=1 if quick else 3,
                ),
            ],
        ),
        "printer_resolution_mm": PRINTER_RESOLUTION_MM,
        "default_tolerance_mm": design.tolerance,
    }


def format_geometry(res: dict) -> str:
    lines = [f"geometry benchmark: {res['design']}, median of {res['repeats']} (kernel only)"]
    lines.append(f"  {'strategy':<10} {'ms':>9} {'triangles':>10} {'genus':>6}")
    for r in res["strategies"]:
        ms = f"{r['seconds'] * 1000:9.1f}" if r["ok"] else "   failed"
        lines.append(f"  {r['strategy']:<10} {ms} {r['triangles']:>10} {r['genus']:>6}")
    if res["speedup_vs_naive"]:
        lines.append(
            f"  symmetric is {res['speedup_vs_naive']:.1f}x faster than naive, "
            f"{res['speedup_vs_batch']:.1f}x faster than batch"
        )
    lines.append(f"  {'layers':>6} {'ms':>9} {'triangles':>10} {'ms/layer':>9}")
    for r in res["scaling"]:
        lines.append(
            f"  {r['layers']:>6} {r['seconds'] * 1000:9.1f} {r['triangles']:>10} "
            f"{r['seconds_per_layer'] * 1000:9.2f}"
        )
    e = res["end_to_end"]
    lines.append(f"  end to end: {e['command']}: {e['seconds_median']:.2f} s (median)")
    c = res.get("check")
    if c:
        lines.append(
            f"  check of the default part ({c['triangles']} triangles): "
            f"{c['seconds_median']:.2f} s (goal {c['goal_seconds']:g} s), the command "
            f"{c['command_seconds']:.2f} s; thinnest wall {c['thinnest_wall_mm']:.3f} mm"
        )
    return "\n".join(lines)


# ------------------------------------------------------------------------------- model
MODEL_METHODS = ("chain", "newton", "lbfgs", "nelder-mead", "nelder-mead-penalty")


def _penalty_nm(p, ld, start, mu: float = 1e6):
    """Nelder-Mead on (theta, e) with the held lengths as a quadratic penalty mu c^2: the
    variant the paper's setup suggests when constraints are not eliminated."""
    import numpy as np
    from scipy.optimize import minimize

    from .model.equilibrium import State, energy, lengths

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

    from .model.equilibrium import Loading
    from .model.solve import solve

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

    from .model import ModelParams
    from .model import experiments as X
    from .model.equilibrium import Loading
    from .model.predict import DEFAULT_DELTAS
    from .model.reference import refine
    from .model.solve import solve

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
        _say(progress, f"model: {m}")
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
    from .model import chain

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
    from .model.predict import predict, screen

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
    from .design import Design
    from .model.predict import screen, screen_designs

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
    from .model.params import params_from_design

    params = [params_from_design(d) for d in designs]
    t3 = time.perf_counter()
    screen(params)
    t4 = time.perf_counter()
    _say(progress, "model: predict and test end to end")
    return {
        "repeats": repeats,
        "predict_seconds": cli("predict", "--json"),
        "test_seconds": cli("test"),
        "import_numpy_seconds": _fresh("import numpy", repeats),
        "version_seconds": cli("--version"),
        "designs": len(screened),
        "screen_designs_seconds": t2 - t1,
        "screen_designs_seconds_with_construction": t2 - t0,
        "screen_params_seconds": t4 - t3,
    }


def _fresh(code: str, repeats: int) -> float:
    """Median seconds of ``python -c code`` in fresh processes (the floor under any command)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def run_model(quick: bool = False, progress=None) -> dict:
    res = model_methods(quick=quick, progress=progress)
    res["goals"] = model_goals(repeats=2 if quick else 5, progress=progress)
    return res


# ------------------------------------------------------------------------------ FE tier
def run_fe(quick: bool = False, progress=None) -> dict:
    """The FE tier on the paper's design at each mesh level: time, dofs, memory and each
    quantity's change against the finest level run; then a cached repeat of the calibration
    (the cost a second predict pays)."""
    import tempfile

    from .fe import FECalibration, analyze, contact_geometry
    from .fe.cache import cached_calibrate, store

    levels = ("coarse",) if quick else ("coarse", "default", "fine", "finest")
    results = []
    for level in levels:
        _say(progress, f"fe: {level} mesh")
        results.append(analyze(Design(), level))
    ref = results[-1].quantities()
    rows = []
    for res in results:
        q = res.quantities()
        rows.append(
            {
                "level": res.level,
                "seconds": res.seconds["total"],
                "dofs": res.mesh.dofs,
                "elements": res.mesh.elements,
                "peak_memory_mb": res.peak_memory_mb,
                **q,
                **{f"{k}_change": abs(q[k] - ref[k]) / abs(ref[k]) for k in q},
            }
        )
    _say(progress, "fe: a cached repeat")
    with tempfile.TemporaryDirectory() as tmp:
        # the coarse analysis just run, stored as its calibration (no second FE run)
        d = Design()
        cal = FECalibration(d.to_dict(), results[0], None, None, contact_geometry(d))
        store(cal, d, tmp, "coarse")
        t0 = time.perf_counter()
        _, hit = cached_calibrate(Design(), tmp, "coarse")
        repeat = time.perf_counter() - t0
    return {
        "design": "paper default",
        "rows": rows,
        "reference_level": levels[-1],
        "default_level": "default",
        "cached_repeat_seconds": repeat,
        "cached": hit,
    }


def format_fe(res: dict) -> str:
    lines = [
        f"FE tier: {res['design']}, each mesh level; change against the "
        f"{res['reference_level']} mesh"
    ]
    lines.append(
        f"  {'level':<8} {'dofs':>8} {'s':>6} {'MB':>6} {'Y_eff/Y':>8} {'k_b N m':>9} "
        f"{'delta_b':>8} {'dY':>6} {'dk_b':>6} {'ddb':>6}"
    )
    for r in res["rows"]:
        lines.append(
            f"  {r['level']:<8} {r['dofs']:>8} {r['seconds']:6.1f} {r['peak_memory_mb']:6.0f} "
            f"{r['Yeff_over_Y']:8.4f} {r['kb_N_m']:9.3e} {r['delta_b']:8.5f} "
            f"{r['Yeff_over_Y_change']:6.1%} {r['kb_N_m_change']:6.1%} {r['delta_b_change']:6.1%}"
        )
    lines.append(
        f"  a cached repeat of the calibration: {res['cached_repeat_seconds'] * 1e3:.1f} ms "
        "(goal 0.1 s)"
    )
    return "\n".join(lines)


def fe_sweep(n: int = 32, seed: int = 0, level: str = "default", progress=None) -> list[dict]:
    """The FE tier over a spread of valid designs (a Latin hypercube over a, b, c and pitch_z,
    invalid draws skipped): each design's mapped and FE constants side by side, the data a
    fitted mapping is to be fitted to. Deterministic for a seed."""
    import numpy as np

    from .errors import MetagenError, ParameterError
    from .fe import analyze, contact_geometry
    from .model import params_from_design

    rng = np.random.default_rng(seed)
    ranges = {"a": (-0.28, -0.12), "b": (0.2, 0.34), "c": (4.3, 4.95), "pitch_z": (9.0, 11.5)}
    rows, tries = [], 0
    while len(rows) < n and tries < 20 * n:
        batch = {
            k: lo + (hi - lo) * (rng.permutation(n) + rng.random(n)) / n
            for k, (lo, hi) in ranges.items()
        }
        for i in range(n):
            if len(rows) >= n:
                break
            tries += 1
            kw = {k: float(round(v[i], 4)) for k, v in batch.items()}
            try:
                d = Design(**kw)
                m = params_from_design(d)
            except ParameterError:
                continue
            _say(progress, f"fe sweep: design {len(rows) + 1} of {n}: {kw}")
            row = {
                **kw,
                "hinge_mm": d.thinnest_ligament,
                "mapped_k_N_per_m": m.k,
                "mapped_kb_N_m": m.kb,
                "mapped_theta_c_rad": m.theta_c,
            }
            try:
                res = analyze(d, level)
            except MetagenError as exc:
                rows.append({**row, "fe_error": str(exc)})
                continue
            row.update(
                fe_k_N_per_m=res.k_N_per_m,
                fe_kb_N_m=res.kb_N_m,
                fe_Yeff_over_Y=res.Yeff_over_Y,
                fe_Gs0_over_Y=res.Gs0_over_Y,
                fe_delta_b=res.delta_b,
                fe_mode_family=res.mode_family,
                fe_dofs=res.mesh.dofs,
                fe_seconds=res.seconds["total"],
            )
            try:
                c = contact_geometry(d)
                row.update(fe_theta_c_rad=c.theta_c, fe_arm_radius_mm=c.arm_radius_mm)
            except MetagenError as exc:
                row["fe_contact_error"] = str(exc)
            rows.append(row)
    return rows


# --------------------------------------------------------------------------- inverse design
DESIGN_COMMANDS = (
    ("--delta-c", "0.10", "--gn-sign", "0@0.06"),
    ("--delta-b", "0.02", "--delta-c", "0.12"),
    ("--delta-c", "0.10", "--gn-sign", "+@0.14", "--free", "a,b,c,pitch_z"),
)


def run_design(quick: bool = False, progress=None) -> dict:
    """``metagen design``: each README example as a fresh process (the 5 s goal is for a
    three-variable, two-target search), its candidates and time per candidate; and the
    vectorised screen against the per-design path it replaced (Design + screen_designs),
    per candidate, on the same random candidates."""
    import json

    import numpy as np

    from .batch import evaluate
    from .errors import ParameterError
    from .model.predict import screen_designs

    rows = []
    for args in DESIGN_COMMANDS[:1] if quick else DESIGN_COMMANDS:
        _say(progress, "metagen design " + " ".join(args))
        t0 = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-m", "metagen.cli", "design", *args, "--json"],
            capture_output=True,
            check=False,
            text=True,
        )
        wall = time.perf_counter() - t0
        r = json.loads(out.stdout)
        rows.append(
            {
                "command": "metagen design " + " ".join(args),
                "exit_code": out.returncode,
                "command_seconds": wall,
                "search_seconds": r["seconds"],
                "candidates_evaluated": r["candidates_evaluated"],
                "ms_per_candidate": 1e3 * r["seconds"] / r["candidates_evaluated"],
                "reachable": r["reachable"],
            }
        )
    _say(progress, "vectorised screen against the per-design one")
    rng = np.random.default_rng(0)
    n = 200 if quick else 600
    kw = {
        "a": rng.uniform(-0.3, -0.1, n),
        "b": rng.uniform(0.15, 0.38, n),
        "c": rng.uniform(4.0, 5.2, n),
    }
    t0 = time.perf_counter()
    designs = []
    for i in range(n):
        try:
            designs.append(Design(a=float(kw["a"][i]), b=float(kw["b"][i]), c=float(kw["c"][i])))
        except ParameterError:
            pass
    screen_designs(designs)
    per_design = (time.perf_counter() - t0) / n
    evaluate(**{k: v[:4] for k, v in kw.items()})  # warm (the paper's geometry, once)
    sec, res = _median_time(lambda: evaluate(**kw), 3)
    big = {k: np.tile(v, 8) for k, v in kw.items()}
    sec_big, _ = _median_time(lambda: evaluate(**big), 3)
    return {
        "commands": rows,
        "goal_seconds": 5.0,
        "screen": {
            "candidates": n,
            "valid": int(res.valid.sum()),
            "per_design_ms": 1e3 * per_design,
            "vectorised_ms": 1e3 * sec / n,
            "vectorised_ms_at_8x": 1e3 * sec_big / (8 * n),
            "speedup": per_design / (sec / n),
        },
    }


def format_design(res: dict) -> str:
    lines = ["metagen design (fresh processes; goal: a 3-variable, 2-target search <= 5 s)"]
    for r in res["commands"]:
        lines.append(
            f"  {r['command']}\n      {r['command_seconds']:.2f} s command, "
            f"{r['search_seconds']:.2f} s search, {r['candidates_evaluated']} candidates, "
            f"{r['ms_per_candidate']:.3f} ms each, exit {r['exit_code']}"
        )
    s = res["screen"]
    lines.append(
        f"  screen per candidate: per design {s['per_design_ms']:.2f} ms (Design + "
        f"screen_designs), vectorised {s['vectorised_ms']:.3f} ms ({s['speedup']:.0f}x; "
        f"{s['vectorised_ms_at_8x']:.3f} ms at {8 * s['candidates']} candidates)"
    )
    return "\n".join(lines)
