"""``metagen bench``: timings against their baselines, side by side in one run."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from . import common as C


class BenchWhat(StrEnum):
    geometry = "geometry"
    model = "model"
    fe = "fe"
    fe_sweep = "fe-sweep"
    fe_nonlinear = "fe-nonlinear"
    design = "design"
    all = "all"


def bench(
    what: Annotated[BenchWhat, typer.Argument(help="Which part to benchmark.")] = BenchWhat.all,
    repeats: Annotated[int, typer.Option(help="Repeats per timing (median).", min=1)] = 7,
    quick: Annotated[
        bool, typer.Option("--quick", help="Fewer sizes and repeats (a smoke run).", metavar="")
    ] = False,
    json_out: C.Json = False,
    out: C.Out = Path("out/bench"),
    designs: Annotated[
        int,
        typer.Option(help="fe-sweep: space-filling designs (--quick: 4).", min=1, max=2000),
    ] = 160,
    holdout: Annotated[
        int, typer.Option(help="fe-sweep: held-out designs (--quick: 2).", min=1, max=1000)
    ] = 40,
    adaptive: Annotated[
        int, typer.Option(help="fe-sweep: adaptive designs (--quick: 0).", min=0, max=1000)
    ] = 55,
    scheduler: Annotated[
        str | None,
        typer.Option(
            help="fe-sweep: a Dask scheduler's address (default: local workers).", metavar="ADDR"
        ),
    ] = None,
    verify: Annotated[
        bool,
        typer.Option(
            "--verify", help="design: the FE-verified hit rate over random targets.", metavar=""
        ),
    ] = False,
    targets: Annotated[
        int, typer.Option(help="design --verify: how many random targets.", min=1, max=500)
    ] = 20,
    convergence: Annotated[
        bool,
        typer.Option(
            "--convergence",
            help="fe-sweep: every design of OUT/fe_domain again at the default mesh "
            "(each point's convergence, and the rows the fit then takes; resumable), "
            "instead of the sweep.",
            metavar="",
        ),
    ] = False,
):
    """Time the geometry (and model) against their baselines, side by side in one run."""
    with C.guard("benchmarking", {}):
        import sys
        import time

        from ..bench import design as bench_design
        from ..bench import fe as bench_fe
        from ..bench import geometry as bench_geometry
        from ..bench import model as bench_model
        from ..io import plots
        from ..io.atomic import write_into
        from ..io.report import csv_bytes, json_bytes

        t0 = time.perf_counter()

        def progress(stage: str) -> None:  # a terminal sees each stage as it starts
            if sys.stderr.isatty():
                typer.echo(f"[{time.perf_counter() - t0:6.1f} s] {stage}", err=True)

        result, blobs = {}, {}
        if what in (BenchWhat.geometry, BenchWhat.all):
            g = result["geometry"] = bench_geometry.run_geometry(
                repeats=repeats, quick=quick, progress=progress
            )
            blobs["geometry_strategies.csv"] = csv_bytes(g["strategies"])
            blobs["geometry_scaling.csv"] = csv_bytes(g["scaling"])
            blobs["geometry_tolerance.csv"] = csv_bytes(g["points"])
            blobs["geometry_tradeoff.png"] = plots.geometry_tradeoff_png(
                g["points"], g["printer_resolution_mm"], g["default_tolerance_mm"]
            )
        if what in (BenchWhat.model, BenchWhat.all):
            m = result["model"] = bench_model.run_model(quick=quick, progress=progress)
            blobs["model_methods.csv"] = csv_bytes(m["methods"])
            blobs["model_formulas.csv"] = csv_bytes(m["formulas"])
            blobs["model_pareto.png"] = plots.model_pareto_png(m)
        if what in (BenchWhat.fe, BenchWhat.all):
            f = result["fe"] = bench_fe.run_fe(quick=quick, progress=progress)
            blobs["fe_levels.csv"] = csv_bytes(f["rows"])
            blobs["fe_tradeoff.png"] = plots.fe_tradeoff_png(f["rows"], f["default_level"])
        if what in (BenchWhat.design, BenchWhat.all) and not verify:
            d = result["design"] = bench_design.run_design(quick=quick, progress=progress)
            blobs["design_commands.csv"] = csv_bytes(d["commands"])
        if what == BenchWhat.design and verify:  # minutes of FE: asked for by name only
            v = result["design_verify"] = bench_design.run_verify(
                n=2 if quick else targets, progress=progress
            )
            blobs["design_verify.csv"] = csv_bytes(v["rows"])
        if what == BenchWhat.fe_sweep and convergence:  # hours of FE: asked for by name
            from ..search.fe_data import convergence as fe_convergence

            result["fe_convergence"] = fe_convergence(
                Path(out) / "fe_domain", scheduler=scheduler, progress=progress
            )
        elif what == BenchWhat.fe_sweep:  # not part of all: an hour of FE
            from ..search.fe_data import sweep_and_fit

            result["fe_sweep"] = sweep_and_fit(
                Path(out) / "fe_domain",
                4 if quick else designs,
                2 if quick else holdout,
                0 if quick else adaptive,
                scheduler=scheduler,
                progress=progress,
            )
        if what == BenchWhat.fe_nonlinear:  # reads the nonlinear runs from their cache
            from ..bench import fe_nonlinear as bench_nl

            n = result["fe_nonlinear"] = bench_nl.run_fe_nonlinear(progress=progress)
            blobs["fe_nonlinear.csv"] = csv_bytes(
                [{k: v for k, v in r.items() if k != "factor_to_experiment"} for r in n["rows"]]
            )
            blobs["fe_nonlinear_tradeoff.png"] = bench_nl.chart_png(n)
        write_into(out, blobs)
        if json_out:
            C.echo(json_bytes(result).decode(), nl=False)
        else:
            if "geometry" in result:
                C.echo(bench_geometry.format_geometry(result["geometry"]))
            if "model" in result:
                C.echo(bench_model.format_model(result["model"]))
            if "fe" in result:
                C.echo(bench_fe.format_fe(result["fe"]))
            if "design" in result:
                C.echo(bench_design.format_design(result["design"]))
            if "fe_sweep" in result:
                C.echo(bench_fe.format_sweep(result["fe_sweep"], Path(out) / "fe_domain"))
            if "fe_convergence" in result:
                C.echo(bench_fe.format_convergence(result["fe_convergence"]))
            if "fe_nonlinear" in result:
                from ..bench import fe_nonlinear as bench_nl

                C.echo(bench_nl.format_fe_nonlinear(result["fe_nonlinear"]))
            if "design_verify" in result:
                C.echo(bench_design.format_verify(result["design_verify"]))
            C.echo(f"tables and charts in {out}")
