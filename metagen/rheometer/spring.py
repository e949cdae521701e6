"""The virtual test harness: the paper's rheometer experiments on the model, as CSV and PNG.

Each experiment writes ``<out>/<name>/<experiment>.csv`` and ``.png`` (atomically):

- ``compression``: torsion-free and clamped compression, sigma / Y and phi against delta
  (Fig. 2d, 2e), with the square-root fit;
- ``fixed_gap``: F + F_n and F_s against phi over pre-compressions, and G_n / Y, G_s / Y
  against delta (Fig. 3c-f), with the exact phi -> 0 limits and the fixed-load moduli;
- ``fixed_load``: axial strain and F_s against phi under fixed loads (Fig. 3a, 3b);
- ``large_torsion``: a full +- torsion cycle at delta = 0.13 (Fig. 4c, 4e).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..model import chain
from ..model import experiments as X
from ..model.budget import time_budget
from ..model.params import ModelParams
from ..model.predict import DEFAULT_DELTAS, SWEEP_TOP, _check_budget, buckling_end
from ..model.solve import check_method

SNAP_FACTOR = 10.0  # a tilt jump this many times a typical step's change is a snap proper
EXPERIMENTS = ("compression", "fixed_gap", "fixed_load", "large_torsion")


def _curve_indices(deltas, wanted=(0.0, 0.01, 0.05, 0.1, 0.12, 0.13, 0.15, 0.2)):
    return sorted({int(np.argmin(np.abs(deltas - w))) for w in wanted})


def run(
    p: ModelParams,
    *,
    method: str = "chain",
    deltas=None,
    large_phi_max: float = 3.0,
    large_steps: int = 100,
    progress=None,
    time_budget_s: float | None = None,
) -> dict:
    """Every experiment's data (no files). ``progress(stage, done, total)`` reports.

    ``time_budget_s``: the wall time all the experiments together may take (default
    :func:`metagen.model.predict.default_time_budget`); where it runs out the solves stop,
    their states say converged = False, and ``data["solver"]`` says so.
    """
    check_method(method)
    d = DEFAULT_DELTAS if deltas is None else np.asarray(deltas, float)
    if d.ndim != 1 or not len(d) or not np.isfinite(d).all() or (d < 0).any() or (d >= 1).any():
        raise ParameterError("delta", list(np.atleast_1d(d)), "finite strains in [0, 1)")
    budget_s = _check_budget(time_budget_s, p.l)

    def tick(stage):
        return (lambda k, n: progress(stage, k, n)) if progress else None

    with time_budget(budget_s) as budget:
        db, dc = chain.delta_b(p), chain.delta_c(p)
        d_comp = np.round(np.linspace(0.0, SWEEP_TOP, 101), 10)
        free = X.compression(p, d_comp, clamped=False, method=method)
        clamped = X.compression(p, d_comp, clamped=True, method=method)
        A = X.twist_fit(p, free, buckling_end(db, dc))
        if progress:
            progress("compression", 1, 1)
        tor = X.fixed_gap_torsion(p, d, method=method, progress=tick("fixed gap"))
        gn_lim, gs_lim = X.exact_limits(p, d)
        # fixed loads: the clamped compression's forces at a few pre-compressions
        d_load = np.array([0.005, 0.01, 0.03, 0.08, 0.11, 0.12, 0.13, 0.15, 0.2])
        forces = np.interp(d_load, d_comp, clamped.F)
        load = X.fixed_load_torsion(p, forces, progress=tick("fixed load"))
        big = X.large_torsion(
            p, 0.13, phi_max=large_phi_max, steps=large_steps, progress=tick("large torsion")
        )
    return {
        "params": p,
        "solver": {"method": method, "time_budget_s": budget_s, "timed_out": budget.hit},
        "delta_b": db,
        "delta_c": dc,
        "compression": {
            "delta": d_comp,
            "sigma_free": free.sigma_over_Y,
            "sigma_clamped": clamped.sigma_over_Y,
            "phi_free": free.phi,
            "gamma_free": free.gamma,
            "F_free": free.F,
            "F_clamped": clamped.F,
            "converged": free.converged & clamped.converged,
            "residual": np.maximum(free.residual, clamped.residual),
            "A": A,
            "A_formula": chain.twist_coefficient_formula(p),
            "delta_b": db,
            "delta_c": dc,
        },
        "fixed_gap": {
            "delta": d,
            "phi": tor.phi,
            "F": tor.path.F,
            "Fs": tor.path.Fs,
            "G_n": tor.G_n_over_Y,
            "G_s": tor.G_s_over_Y,
            "G_n_limit": gn_lim,
            "G_s_limit": gs_lim,
            "curves": _curve_indices(d),
            "delta_b": db,
            "delta_c": dc,
            "converged": tor.path.converged.all(0),
            "residual": tor.path.residual.max(0),
            "snaps": tor.path.snapped.sum(0),
            "delta_load": load["delta"],
            "G_n_load": load["G_n_over_Y"],
            "G_s_load": load["G_s_over_Y"],
        },
        "fixed_load": {
            "force": forces,
            "phi": load["phi"],
            "strain": load["strain"],
            "Fs": load["Fs"],
            "delta": load["delta"],
            "G_n": load["G_n_over_Y"],
            "G_s": load["G_s_over_Y"],
            "converged": load["converged"],
            "residual": load["residual"],
            "jumps": load["jumps"],
        },
        "large_torsion": {
            **{k: v for k, v in big.items() if k != "path"},
            "G_n": big["G_n_over_Y"],
            "G_s": big["G_s_over_Y"],
            "converged": big["path"].converged[:, 0],
            "residual": big["path"].residual[:, 0],
            "theta": big["path"].theta[:, 0],
        },
    }


def tables(data: dict) -> dict[str, list[dict]]:
    """CSV rows per experiment (every solve's convergence and residual included)."""
    c = data["compression"]
    comp = [
        {
            "delta": d,
            "sigma_over_Y_torsion_free": sf,
            "sigma_over_Y_clamped": sc,
            "F_torsion_free_N": ff,
            "F_clamped_N": fc,
            "phi_torsion_free_rad": ph,
            "converged": bool(ok),
            "residual_N_m": r,
        }
        for d, sf, sc, ff, fc, ph, ok, r in zip(
            c["delta"],
            c["sigma_free"],
            c["sigma_clamped"],
            c["F_free"],
            c["F_clamped"],
            c["phi_free"],
            c["converged"],
            c["residual"],
            strict=True,
        )
    ]
    g = data["fixed_gap"]
    gap = []
    for i, d in enumerate(g["delta"]):
        for k, ph in enumerate(g["phi"]):
            gap.append(
                {
                    "delta": d,
                    "phi_rad": ph,
                    "F_plus_F_n_N": g["F"][k, i],
                    "F_n_N": g["F"][k, i] - g["F"][0, i],
                    "F_s_N": g["Fs"][k, i],
                    "G_n_over_Y": g["G_n"][i],
                    "G_s_over_Y": g["G_s"][i],
                    "G_n_over_Y_limit": g["G_n_limit"][i],
                    "G_s_over_Y_limit": g["G_s_limit"][i],
                    "converged": bool(g["converged"][i]),
                    "residual_N_m": g["residual"][i],
                }
            )
    f = data["fixed_load"]
    load = []
    for i, force in enumerate(f["force"]):
        for k, ph in enumerate(f["phi"]):
            load.append(
                {
                    "F_N": force,
                    "phi_rad": ph,
                    "axial_strain": f["strain"][k, i],
                    "F_s_N": f["Fs"][k, i],
                    "G_n_over_Y": f["G_n"][i],
                    "G_s_over_Y": f["G_s"][i],
                    "converged": bool(f["converged"][i]),
                    "gap_jumps": int(f["jumps"][i]),
                    "residual_N_m": f["residual"][i],
                }
            )
    b = data["large_torsion"]
    big = [
        {
            "step": k,
            "phi_rad": ph,
            "F_plus_F_n_N": F,
            "F_s_N": Fs,
            "G_n_over_Y": gn,
            "G_s_over_Y": gs,
            "lost_stability": bool(sn),
            "beam_passed_vertical": bool(fl),
            "tilt_jump_rad": jp,
            "converged": bool(ok),
            "residual_N_m": r,
            **{f"theta_{j + 1}_rad": t for j, t in enumerate(th)},
        }
        for k, (ph, F, Fs, gn, gs, sn, fl, jp, ok, r, th) in enumerate(
            zip(
                b["phi"],
                b["F"],
                b["Fs"],
                b["G_n"],
                b["G_s"],
                b["snapped"],
                b["flipped"],
                b["jump"],
                b["converged"],
                b["residual"],
                b["theta"],
                strict=True,
            )
        )
    ]
    out = {"compression": comp, "fixed_gap": gap, "fixed_load": load, "large_torsion": big}
    # a cell without a value is empty, never "nan" or "inf"
    return {
        name: [{k: _cell(v) for k, v in row.items()} for row in rows] for name, rows in out.items()
    }


def _cell(v):
    if isinstance(v, (bool, np.bool_, int, np.integer)):
        return v
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    return v


def _draw(name: str, data: dict) -> bytes:
    from ..io import plots

    return getattr(plots, f"{name}_png")(data)


def write(data: dict, folder: Path, *, workers: int = 2) -> list[Path]:
    """CSV and PNG of every experiment into ``folder`` (rendered first, then written).

    The charts are drawn in ``workers`` forked processes (matplotlib is single-threaded and
    its import and drawing are most of the harness's time); 1 draws them here.
    """
    from ..io.atomic import ensure_dir, write_all
    from ..io.report import csv_bytes

    folder = ensure_dir(folder)
    rows = tables(data)
    pngs = _charts(data, workers)
    blobs = {}
    for name in EXPERIMENTS:
        blobs[folder / f"{name}.csv"] = csv_bytes(rows[name])
        blobs[folder / f"{name}.png"] = pngs[name]
    return write_all(blobs)


def _charts(data: dict, workers: int) -> dict[str, bytes]:
    if workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        try:
            ctx = mp.get_context("fork")
        except ValueError:  # no fork on this platform: draw them here
            ctx = None
        if ctx is not None:
            # matplotlib imported once here, before the fork, not once in each worker: the
            # same wall time (a worker waited for its own import), one import's CPU less
            # (`metagen test`, five runs each: user 2.01 s median against 2.22 s)
            import matplotlib.backends.backend_agg  # noqa: F401
            import matplotlib.figure  # noqa: F401

            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                futures = {n: pool.submit(_draw, n, data[n]) for n in EXPERIMENTS}
                return {n: f.result() for n, f in futures.items()}
    return {n: _draw(n, data[n]) for n in EXPERIMENTS}


def summary(data: dict) -> dict:
    """What the harness found, in numbers (for the CLI and the README)."""
    b = data["large_torsion"]
    phi, F = b["phi"], b["F"]
    peaks = [i for i in range(1, len(F) - 1) if F[i] > F[i - 1] and F[i] >= F[i + 1]]
    n = len(phi)
    q = n // 4
    load_idx = [i for i in peaks if i <= q or 2 * q <= i <= 3 * q]
    snaps = np.flatnonzero(b["snapped"])
    step = float(np.median(b["jump"][1:]))
    largest = float(b["jump"][snaps].max()) if len(snaps) else 0.0
    A = data["compression"]["A"]
    solver = data.get("solver", {})
    notes = []
    if solver.get("timed_out"):
        notes.append(
            f"the time budget of {solver['time_budget_s']:g} s ran out: the solves after it "
            "stopped, and say converged = false"
        )
    out = {
        "twist_coefficient": A,
        "timed_out": bool(solver.get("timed_out", False)),
        "notes": notes,
        "large_torsion_normal_force_peaks_loading": len(load_idx),
        "large_torsion_peak_phi_rad": [float(phi[i]) for i in load_idx],
        "large_torsion_snap_phi_rad": [float(phi[i]) for i in snaps],
        "large_torsion_flip_phi_rad": [float(phi[i]) for i in np.flatnonzero(b["flipped"])],
        "large_torsion_largest_jump_rad": largest,
        "large_torsion_median_step_rad": step,
        "large_torsion_snaps": bool(largest > SNAP_FACTOR * step),
        "large_torsion_min_F_s_N": float(np.min(b["Fs"][: q + 1])),
        "all_converged": bool(all(np.all(data[k]["converged"]) for k in EXPERIMENTS)),
    }
    # no NaN for a reader: a number the run has no value for is None
    return {k: [_cell(x) for x in v] if isinstance(v, list) else _cell(v) for k, v in out.items()}
