"""``metagen build``: carve the part, check it, predict it, write STL, 3MF, JSON and PNG."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from . import common as C
from .predict import prediction_lines


class Format(StrEnum):
    stl = "stl"
    threemf = "3mf"
    both = "both"


def _summary(result, files, timings) -> str:
    d, s, p = result.design, result.stats, result.printability
    lo, li = d.ligaments_outer, d.ligaments_inner
    rows = [
        (
            "design",
            f"{d.layers} layers x {d.pores} pores, a = {d.a:g}, b = {d.b:g}, c = {d.c:.4g} mm",
        ),
        (
            "shell",
            f"r {d.r_inner:g}..{d.r_outer:g} mm, h0 = {d.h0:.4g} mm, "
            f"total height {d.total_height:.4g} mm",
        ),
        (
            "mid-beams (outer)",
            f"vertical {lo.circumferential_mid:.3f} mm, horizontal {lo.axial_mid:.3f} mm",
        ),
        (
            "hinges outer/inner",
            f"vertical {lo.circumferential_hinge:.3f}/"
            f"{li.circumferential_hinge:.3f} mm, horizontal "
            f"{lo.axial_hinge:.3f}/{li.axial_hinge:.3f} mm",
        ),
        (
            "mesh (as written)",
            f"{s.triangles} triangles, genus {s.genus}, "
            f"{'watertight' if s.watertight else 'NOT watertight'}, "
            f"{s.bodies} bod{'y' if s.bodies == 1 else 'ies'}, "
            f"{s.volume_mm3 / 1000:.2f} mL resin",
        ),
        (
            "frame",
            f"base at z = 0, axis at x = y = 0; z {s.bbox_min[2]:.2f}..{s.bbox_max[2]:.2f} mm",
        ),
        ("tolerance", f"{d.tolerance:g} mm"),
        ("printable", f"{p.verdict} on {p.printer}"),
    ]
    rows += [("  warning", w) for w in p.warnings] + [("  error", e) for e in p.errors]
    rows.append(("timings", ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in timings.items())))
    rows += [("wrote", f) for f in files]
    return C.table(rows)


def _caption(name, result) -> tuple[str, list[str]]:
    d, s = result.design, result.stats
    title = (
        f"{name}: {d.layers} layers x {d.pores} pores, a = {d.a:g}, b = {d.b:g}, c = {d.c:.3g} mm"
    )
    lines = [
        f"height {d.total_height:.1f} mm, diameter {2 * d.r_outer:.1f} mm, "
        f"{s.volume_mm3 / 1000:.2f} mL resin, genus {s.genus}",
        f"thinnest ligament {d.thinnest_ligament:.3f} mm; printable: {result.printability.verdict}",
    ]
    return title, lines


def _predict(resolved, predict: bool) -> dict:
    """The model's prediction for the build report; a failure is reported, never raised: the
    part is what build is for."""
    from ..model.params import BUILD_PREDICTS_UP_TO

    if not predict:
        return {"skipped": "--no-predict"}
    d = resolved.design
    if d.layers > BUILD_PREDICTS_UP_TO:
        return {
            "skipped": f"{d.layers} layers: the model is solved and tested up to "
            f"{BUILD_PREDICTS_UP_TO} layers, so it has no prediction for this part"
        }
    from ..model import predict as model_predict

    try:
        if resolved.params is None:
            return {"error": resolved.model_error}
        from ..model.band import onset_band

        pr = C.attach_tier(model_predict(resolved.params).to_dict(), resolved.tier)
        pr["uncertainty"] = onset_band(resolved.params)
        return pr
    except Exception as exc:  # the part is still good: say what the model could not do
        if C.DEBUG["on"]:
            raise
        return {"error": f"{type(exc).__name__}: {' '.join(str(exc).split())}"}


@C.with_options(C.DESIGN_OPTIONS, C.MODEL_OPTIONS)
def build(
    name: Annotated[str | None, C.opt(help="Base name of the outputs.", default="part")] = None,
    out: C.Out = Path("out"),
    format: Annotated[Format, typer.Option("--format", help="Mesh files to write.")] = Format.both,
    force: Annotated[
        bool,
        typer.Option(
            "--force/--no-force",
            help="Write the part even if it fails a printability check or the build volume.",
            metavar="",
        ),
    ] = False,
    png: Annotated[
        bool, typer.Option("--png/--no-png", help="Render a picture of the part.", metavar="")
    ] = True,
    predict: Annotated[
        bool,
        typer.Option(
            "--predict/--no-predict",
            help="Run the model and report its predictions (a failure is reported, and the "
            "part still written).",
            metavar="",
        ),
    ] = True,
    printer: C.Printer = "form2-elastic",
    *,
    opts: dict,
):
    """Carve the part, check it will print, and write STL, 3MF, JSON and a PNG."""
    t_start = time.perf_counter()
    with C.guard("building the part", opts):
        from ..api import build as api_build
        from ..io.atomic import write_into
        from ..io.meshfiles import stl_bytes, threemf_bytes
        from ..io.report import build_report, json_bytes

        resolved = C.resolve(opts, printer=printer, strict_model=False)
        design = resolved.design
        if name is None:
            name = resolved.meta.get("name", "part")
        C.check_name(name)
        result = api_build(design, resolved.printer, force=force)
        timings = {"geometry": result.timings_s["geometry"]}
        blobs = {}
        # the picture is numpy and zlib work that releases the GIL: draw it on the second
        # core while this one exports the mesh and runs the model
        with ThreadPoolExecutor(max_workers=1) as pool:
            pic = None
            if png:
                from ..io.render import render_png

                title, caption = _caption(name, result)
                pic = pool.submit(
                    _timed, render_png, result.vertices, result.faces, title=title, caption=caption
                )
            t0 = time.perf_counter()
            if format in (Format.stl, Format.both):
                blobs[f"{name}.stl"] = stl_bytes(result.vertices, result.faces)
            if format in (Format.threemf, Format.both):
                blobs[f"{name}.3mf"] = threemf_bytes(result.vertices, result.faces)
            timings["export"] = time.perf_counter() - t0
            timings["checks"] = result.timings_s["checks"]
            t0 = time.perf_counter()
            prediction = _predict(resolved, predict)
            timings["prediction"] = time.perf_counter() - t0
            if pic is not None:
                blobs[f"{name}.png"], timings["png"] = pic.result()
        files = [str(Path(out) / f) for f in [*blobs, f"{name}.json"]]
        timings["total"] = time.perf_counter() - t_start
        report = build_report(result, name, files, timings, prediction)
        blobs[f"{name}.json"] = json_bytes(report)
        write_into(Path(out), blobs)
        C.echo(_summary(result, files, timings))
        if "skipped" in prediction:
            C.echo(C.table([("model", "skipped: " + prediction["skipped"])]))
        elif "error" in prediction:
            C.echo(
                C.table(
                    [
                        (
                            "model",
                            "NO PREDICTION: " + prediction["error"] + " (the part was written; "
                            "metagen predict with the same options says more)",
                        )
                    ]
                )
            )
        else:
            C.echo(C.table(prediction_lines(prediction)))


def _timed(fn, *args, **kw):
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0
