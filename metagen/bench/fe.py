"""Benchmarks of the FE tier: its mesh levels against the finest, a cached repeat, and the
sweep over designs that the fitted mapping needs."""

from __future__ import annotations

import tempfile
import time

from ..design import Design
from . import say


# ------------------------------------------------------------------------------ FE tier
def run_fe(quick: bool = False, progress=None) -> dict:
    """The FE tier on the paper's design at each mesh level: time, dofs, memory and each
    quantity's change against the finest level run; then a cached repeat of the calibration
    (the cost a second predict pays)."""

    from ..fe import FECalibration, analyze, contact_geometry
    from ..fe.cache import cached_calibrate, store

    levels = ("coarse",) if quick else ("coarse", "default", "fine", "finest")
    results = []
    for level in levels:
        say(progress, f"fe: {level} mesh")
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
    say(progress, "fe: the sparse direct solvers on one stiffness")
    solvers = solver_comparison()
    say(progress, "fe: a cached repeat")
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
        "solvers": solvers,
    }


def solver_comparison(level: str = "default") -> list[dict]:
    """Each sparse direct solver this machine has, on the paper design's compression K_ff
    at ``level`` (symmetric positive definite): factor and one solve, and the residual
    against SuperLU's answer. SuperLU (scipy) always; MKL PARDISO as the FE tiers call it
    (:class:`~metagen.fe.factor.Factor`: Cholesky, METIS, refinement only after a perturbed
    pivot) and as pypardiso's own solver calls it (two refinement steps on every solve),
    CHOLMOD (scikit-sparse) and cholespy where installed, else the row says so: a solver is
    adopted by this measurement, not by name."""
    import numpy as np
    import scipy.sparse.linalg as spla

    from ..fe.elasticity import RESIN, Assembler
    from ..fe.geometry import REDUCED, MeshSize, mesh_design
    from ..fe.results import LEVELS
    from ..fe.solve import Constrained, Frames, compression

    d = Design()
    mesh = mesh_design(d, REDUCED, MeshSize().scaled(LEVELS[level]))
    frames = Frames(mesh, Assembler(mesh.nodes, mesh.tets).stiffness(RESIN))
    c = Constrained(frames, compression(d.h0 / 2))
    K = c.K_ff.tocsc()
    b = np.random.default_rng(0).standard_normal(K.shape[0])

    def superlu():
        lu = spla.splu(
            K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
        )
        return lu.solve

    def tiers():
        from ..fe.factor import Factor, _pardiso_library

        _pardiso_library()  # found once a process: not a factorisation's cost
        f = Factor(K, spd=True)
        if f.kind != "PARDISO":
            raise ImportError
        return f.solve

    def pypardiso_defaults():
        import pypardiso

        from ..fe.factor import _pardiso_library

        _pardiso_library()  # sets PYPARDISO_MKL_RT: pypardiso's own search is not timed
        solver = pypardiso.PyPardisoSolver(mtype=2)
        A = __import__("scipy.sparse", fromlist=["triu"]).triu(K, format="csr")
        solver.factorize(A)
        return lambda r: solver.solve(A, r)

    def cholmod():
        from sksparse.cholmod import cholesky

        return cholesky(K)

    def cholespy():
        import cholespy as cs

        coo = K.tocoo()
        f = cs.CholeskySolverD(K.shape[0], coo.row, coo.col, coo.data, cs.MatrixType.COO)

        def solve(r):
            x = np.zeros_like(r)
            f.solve(r, x)
            return x

        return solve

    rows, ref = [], None
    for name, make in (
        ("SuperLU (scipy)", superlu),
        ("PARDISO (MKL, as the FE tiers call it)", tiers),
        ("PARDISO (pypardiso's defaults)", pypardiso_defaults),
        ("CHOLMOD (scikit-sparse)", cholmod),
        ("cholespy", cholespy),
    ):
        try:
            t0 = time.perf_counter()
            solve = make()
            t1 = time.perf_counter()
            x = solve(b)
            t2 = time.perf_counter()
        except ImportError:
            rows.append({"solver": name, "dofs": K.shape[0], "available": False})
            continue
        ref = x if ref is None else ref
        rows.append(
            {
                "solver": name,
                "dofs": K.shape[0],
                "available": True,
                "factor_seconds": t1 - t0,
                "solve_seconds": t2 - t1,
                "relative_difference": float(np.abs(x - ref).max() / np.abs(ref).max()),
            }
        )
    return rows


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
    for r in res.get("solvers", []):
        if not r["available"]:
            lines.append(f"  solver {r['solver']}: not installed here")
            continue
        lines.append(
            f"  solver {r['solver']}: factor {r['factor_seconds']:.2f} s, solve "
            f"{r['solve_seconds']:.3f} s on {r['dofs']:,} dofs (differs from SuperLU by "
            f"{r['relative_difference']:.1e})"
        )
    return "\n".join(lines)


def format_sweep(rep: dict, folder) -> str:
    """The FE sweep's report: its designs, and the surrogate's errors and band coverage."""
    d = rep["designs"]
    sweep = rep.get("sweep_level", rep["level"])
    lines = [
        f"FE sweep ({sweep} mesh; the fit at the {rep['level']} mesh): "
        f"{d['space_filling']} space-filling + {d['adaptive']} adaptive designs fitted, "
        f"{d['holdout']} held out; {len(d['failed'])} failed; {rep['seconds']:.0f} s",
        f"  {'constant':<8} {'held-out median':>15} {'worst':>7} {'90% band holds':>15} "
        f"{'LOO median':>11} {'designs':>8}",
    ]
    for name, h in rep["held_out"].items():
        loo = rep["leave_one_out"].get(name, {})
        lines.append(
            f"  {name:<8} {h['median']:>15.1%} {h['max']:>7.1%} {h['coverage_90']:>15.0%} "
            f"{loo.get('median', float('nan')):>11.1%} {h['designs']:>8}"
        )
    for name, h in rep.get("contact_geometry", {}).get("held_out", {}).items():
        lines.append(
            f"  {name:<8} {h['median']:>15.3%} {h['max']:>7.3%} {h['coverage_90']:>15.0%} "
            f"{'(the contour, not fitted)':>20} {h['designs']:>3}"
        )
    for name, sd in rep.get("mesh_sd", {}).items():
        h = rep["held_out"].get(name, {})
        lines.append(
            f"  the bands add {sd:.1%} for {name} (the mesh's own error); with it the 90 % "
            f"band holds {h.get('coverage_90_with_mesh', float('nan')):.0%} of the held-out"
        )
    for key, draw in (
        ("coarse_vs_default", rep.get("coarse_vs_default_draw", "held-out")),
        ("coarse_vs_default_held_out", "held-out"),
    ):
        for name, m in rep.get(key, {}).items():
            lines.append(
                f"  the default mesh moves {name} by {m['median']:.1%} (median), "
                f"{m['max']:.1%} (worst) on {m['designs']} {draw} designs"
            )
    for name, h in rep.get("held_out_coarse", {}).items():
        lines.append(
            f"  against the held-out designs' coarse values, {name}: median {h['median']:.1%}, "
            f"worst {h['max']:.1%}; the 90 % band holds {h['coverage_90']:.0%}"
        )
    for f in d["failed"]:
        lines.append(f"  FAILED {f['key']}: {f['error']}")
    lines.append(f"  surrogate.json and the CSVs in {folder}")
    return "\n".join(lines)


def format_convergence(rep: dict) -> str:
    """The fitted designs' own convergence: the default mesh against the coarse one."""
    left = rep["designs"] - rep["pairs"]
    held = rep.get("held_out", {})
    lines = [
        f"the fitted designs at the default mesh: {rep['pairs']} of {rep['designs']}"
        + (f" (the other {left}: run it again, it resumes)" if left else "")
        + (f"; the held-out designs: {held['pairs']} of {held['designs']}" if held else "")
    ]
    for name, m in rep["coarse_vs_default"].items():
        lines.append(
            f"  the default mesh moves {name} by {m['median']:.1%} (median), {m['max']:.1%} "
            f"(worst) on {m['designs']} fitted designs"
        )
    for name, sd in rep["mesh_sd"].items():
        shipped = rep["mesh_sd_shipped"].get(name)
        was = f" (the shipped bands add {shipped:.1%})" if shipped else ""
        lines.append(f"  {name}: the anchored ratio's log sd over these designs {sd:.1%}{was}")
        sp = rep["spread"].get(name)
        if sp:
            inside = sp["within_band_90"]
            lines.append(
                f"    mean {sp['mean']:+.1%}, sd {sp['sd']:.1%}, lower at the default mesh for "
                f"{sp['lower_at_default']:.0%}"
                + ("" if inside is None else f"; {inside:.0%} inside the bands' 90 % mesh term")
            )
            lines.append(
                "    median |change| by hinge: "
                + ", ".join(
                    (
                        f"{b['hinge_mm'][0]:g}-{b['hinge_mm'][1]:g} mm"
                        if b["hinge_mm"][1] is not None
                        else f"above {b['hinge_mm'][0]:g} mm"
                    )
                    + f" {b['median_abs']:.1%} "
                    f"({b['designs']})"
                    for b in sp["by_hinge"]
                )
            )
    return "\n".join(lines)
