"""``metagen map``: the cheap screen over a 2-D grid of two design parameters, as a CSV and a
PNG of delta_b, delta_c and the sign of G_n at one pre-compression."""

from __future__ import annotations

import math
import time
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from . import common as C


class Engine(StrEnum):
    local = "local"
    dask = "dask"


class Tier(StrEnum):
    screen = "screen"
    fe = "fe"


class Mesh(StrEnum):
    coarse = "coarse"
    default = "default"


AXES_HELP = "one of a, b, c (mm), pitch_z (mm)"
# the library's argument names, as the user wrote them
FLAGS = {
    "x_axis": "--x",
    "y_axis": "--y",
    "x_range": "--x-range",
    "y_range": "--y-range",
    "nx": "--nx",
    "ny": "--ny",
    "nx, ny": "--nx, --ny",
    "a": "--x/--y a",
    "b": "--x/--y b",
    "c": "--c",
    "min_beam": "--min-beam",
    "c and min_beam": "--c and --min-beam",
    "pores": "--pores",
    "layers": "--layers",
    "pitch_z": "--pitch-z",
    "r_outer": "--r-outer",
    "r_inner": "--r-inner",
    "chunk_points": "--chunk",
    "scheduler": "--scheduler",
}


WHY = "none (the reason is in that point's row of map.csv)"


def _range(flag: str, text: str | None):
    if text is None:
        return None
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        from ..errors import ParameterError

        raise ParameterError(
            flag, text, "LO:HI, two numbers with LO < HI, e.g. -0.35:0.0"
        ) from None
    return lo, hi


def _flagged(exc):
    """The library's ParameterError, naming the option the user gave."""
    from ..errors import ParameterError

    name = FLAGS.get(exc.name, exc.name)
    hint = str(exc).split(f"expected {exc.expected}.", 1)[-1].strip()
    return ParameterError(name, exc.value, exc.expected, hint)


def _summary_rows(s: dict, grid, info: dict) -> list[tuple[str, str]]:
    gx, gy = s["grid"]["x"], s["grid"]["y"]
    rows = [
        (
            "grid",
            f"{gx['n']} x {gy['n']} = {s['grid']['points']:,} designs: {gx['axis']} "
            f"{gx['from']:g}..{gx['to']:g} by {gy['axis']} {gy['from']:g}..{gy['to']:g}",
        ),
        ("fixed", grid.describe_fixed()),
        ("valid", f"{s['valid']:,} valid, {s['printable']:,} printable on {info['printer']}"),
    ]
    where = s["G_n_positive_where"]
    rows.append(
        (
            f"G_n > 0 at {s['delta']:g}",
            "nowhere on this grid"
            if where is None
            else f"{s['G_n_positive']:,} designs, spread over "
            + ", ".join(f"{k} {v[0]:g}..{v[1]:g}" for k, v in where.items())
            + " (their bounding box; map.png shows where)",
        )
    )
    p = s["paper"]
    if p is None:
        rows.append(("paper's design", "not in this plane (its fixed values or ranges differ)"))
    else:
        at = ", ".join(f"{k} = {p[k]:g}" for k in (gx["axis"], gy["axis"]))
        rows.append(
            (
                "paper's design",
                f"{'at' if p['exact'] else 'nearest grid point'} {at}: delta_b "
                f"{C.fmt(p['delta_b'], none=WHY)}, delta_c {C.fmt(p['delta_c'], none=WHY)}, "
                "G_n sign "
                f"{p['G_n_sign'] or 'none'}, {'printable' if p['printable'] else 'NOT printable'}",
            )
        )
    rows.append(("engine", info["engine"]))
    rows.append(("seconds", ", ".join(f"{k} {v:.2f}" for k, v in info["seconds"].items())))
    rows += [("wrote", f) for f in info["files"]]
    return rows


def _sweep(tasks, fn, scheduler, progress, *, csv_path, **kw):
    """The dask engine's sweep; an interruption says what it left and how to go on."""
    from ..errors import ParameterError
    from ..search import maps as M

    try:
        return M.run_sweep(tasks, fn, csv_path, scheduler, progress, **kw)
    except ParameterError as exc:
        raise _flagged(exc) from None
    except KeyboardInterrupt:
        done = 0
        if csv_path.exists():
            done = len({r["chunk"] for r in M.iter_csv(csv_path)})
        typer.echo(
            f"\nmetagen: interrupted; {csv_path} holds {done} of {len(tasks)} chunks, whole; "
            "run the same command again to resume",
            err=True,
        )
        raise typer.Exit(130) from None


def map_command(
    x: Annotated[str, typer.Option("--x", help=f"The horizontal axis: {AXES_HELP}.")] = "a",
    y: Annotated[str, typer.Option("--y", help=f"The vertical axis: {AXES_HELP}.")] = "b",
    x_range: Annotated[
        str | None,
        typer.Option(
            help="LO:HI of the x axis (defaults: a -0.35:0.0, b 0.0:0.4, c 3:6, pitch_z 8:12).",
            show_default=False,
        ),
    ] = None,
    y_range: Annotated[
        str | None, typer.Option(help="LO:HI of the y axis (defaults as --x-range).")
    ] = None,
    nx: Annotated[int, typer.Option(help="Grid points along x (>= 2).")] = 41,
    ny: Annotated[int, typer.Option(help="Grid points along y (>= 2; nx * ny <= 1e6).")] = 41,
    delta: Annotated[
        float, typer.Option(help="The pre-compression at which the G_n sign is mapped.")
    ] = 0.06,
    c: Annotated[float | None, C.opt("--c", help="Fixed pore size c, mm.", default="4.7")] = None,
    min_beam: Annotated[
        float | None,
        typer.Option(help="Set c per design so the outer vertical mid-beam is this wide, mm."),
    ] = None,
    pores: Annotated[int | None, C.opt(help="Pores per ring.", default="8")] = None,
    layers: Annotated[int | None, C.opt(help="Rows of pores.", default="4")] = None,
    pitch_z: Annotated[float | None, C.opt(help="Fixed axial pitch, mm.", default="10.025")] = None,
    r_outer: Annotated[float | None, C.opt(help="Outer radius, mm.", default="12.5")] = None,
    r_inner: Annotated[float | None, C.opt(help="Inner radius, mm.", default="7.5")] = None,
    printer: C.Printer = "form2-elastic",
    out: C.Out = Path("out"),
    engine: Annotated[
        Engine,
        typer.Option(
            help="local: evaluate in this process and write map.csv and map.png atomically "
            "(the screen needs no more up to ~1e5 points). dask: a Dask cluster; map.csv is "
            "streamed chunk by chunk as they finish and a rerun resumes it, skipping the "
            "chunks already there (only whole chunks are ever in the file); rewritten in "
            "order at the end."
        ),
    ] = Engine.local,
    scheduler: Annotated[
        str | None,
        typer.Option(
            help="A Dask scheduler ADDRESS (tcp://host:8786) to run on; implies --engine dask. "
            "Default: a local cluster of --workers processes.",
            show_default=False,
        ),
    ] = None,
    workers: Annotated[
        int | None,
        C.opt(help="Local Dask workers (one thread each).", default="CPU count"),
    ] = None,
    chunk: Annotated[
        int | None,
        C.opt(
            help="Grid points per task (a resumed sweep needs the same value).",
            default="256 for the screen, 1 for fe",
        ),
    ] = None,
    tier: Annotated[
        Tier,
        typer.Option(
            help="screen: the mapped constants (instant). fe: each point calibrated by finite "
            "elements (--mesh; seconds a point, cached), its fe-anchored constants screened; "
            "map.csv is streamed and resumable with either engine."
        ),
    ] = Tier.screen,
    mesh: Annotated[Mesh, typer.Option(help="FE mesh level for --tier fe.")] = Mesh.coarse,
    json_out: C.Json = False,
):
    """Map the cheap screen (or FE-calibrated constants, --tier fe) over two design
    parameters: delta_b, delta_c and the sign of G_n at --delta, with the invalid and
    unprintable regions; writes map.csv and map.png."""
    opts = {
        "c": c,
        "min_beam": min_beam,
        "pores": pores,
        "layers": layers,
        "pitch_z": pitch_z,
        "r_outer": r_outer,
        "r_inner": r_inner,
    }
    t_start = time.perf_counter()
    with C.guard("mapping the design space", opts):
        from ..errors import ParameterError
        from ..io.atomic import write_bytes, write_into
        from ..io.templates import load_printer
        from ..search import maps as M

        if not (math.isfinite(delta) and 0.0 <= delta < 1.0):
            raise ParameterError("--delta", delta, "a compression strain in [0, 1)")
        if workers is not None and workers < 1:
            raise ParameterError("--workers", workers, "an integer >= 1")
        fixed = opts  # the fixed design values, as given
        try:
            grid = M.grid(
                x,
                _range("--x-range", x_range),
                y,
                _range("--y-range", y_range),
                nx,
                ny,
                {k: v for k, v in fixed.items() if v is not None},
            )
            if chunk is None:
                chunk = 1 if tier is Tier.fe else M.CHUNK_POINTS
            if chunk < 1:
                raise ParameterError("chunk_points", chunk, "an integer >= 1")
        except ParameterError as exc:
            raise _flagged(exc) from None
        profile = load_printer(printer)
        use_dask = engine is Engine.dask or scheduler is not None
        fe = tier is Tier.fe
        kw = {"delta": delta, "printer": profile} | ({"level": mesh.value} if fe else {})
        tasks = M.tasks_for(grid, chunk, **kw)
        seconds = {}
        t0 = time.perf_counter()
        with C.progress_bar(f"map, {len(grid):,} designs") as update:

            def progress(done, total):
                update(done / max(total, 1))

            if use_dask or fe:  # streamed and resumable: one task may take seconds
                res = _sweep(
                    tasks,
                    M.fe_chunk if fe else M.screen_chunk,
                    scheduler,
                    progress,
                    check=M.grid_check(grid, chunk, delta, fe),
                    n_workers=workers,
                    csv_path=Path(out) / "map.csv",
                    columns=M.FE_COLUMNS if fe else M.COLUMNS,
                    engine="dask" if use_dask else "serial",
                )
                A = M.arrays(grid, M.iter_csv(res.csv_path))
                where = (
                    f"dask on {scheduler}"
                    if scheduler
                    else "dask on a local cluster"
                    if use_dask
                    else "this process, streamed"
                )
                how = f"{where}: {res.computed} of {len(tasks)} chunks computed" + (
                    f", {res.resumed} resumed from {res.csv_path}" if res.resumed else ""
                )
                if fe:
                    how += f"; constants fe-anchored, {mesh.value} mesh"
            else:
                table, A = M.map_table(
                    grid, delta=delta, printer=profile, chunk_points=chunk, progress=progress
                )
                how = f"local (this process), {len(tasks)} chunks"
        seconds["evaluate"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        from ..io.map_plot import map_png

        label = f"FE map (fe-anchored, {mesh.value} mesh)" if fe else "screen map"
        png = map_png(
            grid,
            A,
            delta=delta,
            paper_xy=M.paper_point(grid),
            printer_name=profile.name,
            label=label,
        )
        seconds["picture"] = time.perf_counter() - t0
        files = [str(Path(out) / "map.csv"), str(Path(out) / "map.png")]
        if use_dask or fe:
            write_bytes(Path(out) / "map.png", png)
        else:
            write_into(Path(out), {"map.csv": table, "map.png": png})
        seconds["total"] = time.perf_counter() - t_start
        s = M.summary(grid, A, delta)
        info = {"printer": profile.name, "engine": how, "seconds": seconds, "files": files}
        if json_out:
            from ..io.report import json_bytes

            C.echo(json_bytes({**s, **info}).decode(), nl=False)
        else:
            C.echo(C.table(_summary_rows(s, grid, info)))
