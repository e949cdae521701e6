"""The command line: parse, call the API, print. The only importer of typer.

Errors: anything wrong with what the user asked for exits 2 with a one-paragraph message and
no traceback; a failure while working (unwritable folder, kernel error) exits 1.
"""

from __future__ import annotations

import re
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from .errors import MetagenError, ParameterError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Design, check and virtually test the Poynting cylinder metamaterial.",
)

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")


class Format(StrEnum):
    stl = "stl"
    threemf = "3mf"
    both = "both"


# ------------------------------------------------------------------- shared design options
Layers = Annotated[int | None, typer.Option(help="Full rows of pores (l); h0 = layers * pitch_z.")]
A = Annotated[float | None, typer.Option("--a", help="Contour shape a in s(u) (paper: -0.21).")]
B = Annotated[float | None, typer.Option("--b", help="Contour shape b in s(u) (paper: 0.28).")]
C = Annotated[float | None, typer.Option("--c", help="Pore size c, mm (paper: 4.7).")]
MinBeam = Annotated[
    float | None,
    typer.Option(help="Solve c so the vertical mid-beam at the outer surface is this wide, mm."),
]
Pores = Annotated[int | None, typer.Option(help="Pores per ring (n).")]
ROuter = Annotated[float | None, typer.Option(help="Outer radius, mm.")]
RInner = Annotated[float | None, typer.Option(help="Inner radius, mm.")]
PitchZ = Annotated[float | None, typer.Option(help="Axial pitch, mm (paper: 40.1 / 4).")]
ClampHeight = Annotated[float | None, typer.Option(help="O-ring clamp height, mm.")]
NoClamps = Annotated[bool, typer.Option("--no-clamps", help="Omit the O-ring clamps.")]
Tolerance = Annotated[
    float | None,
    typer.Option(help="Chord tolerance, mm: how far any facet may stray from the exact surface."),
]
Template = Annotated[
    str | None, typer.Option(help="Preset NAME (templates/NAME.toml) or PATH; flags override it.")
]


K = Annotated[float | None, typer.Option("--k", help="Stretching stiffness k, N/m (paper 1331).")]
KB = Annotated[
    float | None, typer.Option("--kb", help="Bending stiffness k_b, N m (paper 8.4e-4).")
]
Alpha = Annotated[float | None, typer.Option(help="Arm spread alpha, rad (paper 0.54).")]
ArmRadius = Annotated[float | None, typer.Option(help="Arm distance r, mm (paper 4.7).")]
Youngs = Annotated[float | None, typer.Option(help="Young's modulus Y, MPa (paper 3.63).")]
Deltas = Annotated[
    str | None,
    typer.Option(
        "--delta",
        help="Pre-compressions: a list 0.05,0.1,0.13 or a range START:STOP:STEP "
        "(inclusive; default 0:0.25:0.005).",
    ),
]
Method = Annotated[str, typer.Option(help="Solver: chain, newton, lbfgs or nelder-mead.")]


def parse_deltas(text: str | None):
    """'0.05,0.1' or '0:0.25:0.005' (inclusive) into an array; None keeps the default."""
    import numpy as np

    if text is None:
        return None
    try:
        if ":" in text:
            start, stop, step = (float(x) for x in text.split(":"))
            if not step > 0 or stop < start:
                raise ValueError
            n = int(round((stop - start) / step)) + 1
            if n > 10_000:
                raise ValueError
            return np.round(start + step * np.arange(n), 12)
        return np.array([float(x) for x in text.split(",") if x.strip()])
    except ValueError:
        raise ParameterError(
            "--delta",
            text,
            "a list like 0.05,0.1,0.13 or a range "
            "START:STOP:STEP with STEP > 0 (at most 10000 points)",
        ) from None


def model_from_options(
    design, k=None, kb=None, alpha=None, arm_radius=None, youngs=None, template_model=None
):
    """Model constants for the design: mapped from it, then template [model], then flags."""
    from .model import params_from_design

    tm = dict(template_model or {})
    y = youngs if youngs is not None else tm.get("youngs")
    p = params_from_design(design, youngs=None if y is None else y * 1e6)
    over = {
        "k": k if k is not None else tm.get("k"),
        "kb": kb if kb is not None else tm.get("kb"),
        "alpha": alpha if alpha is not None else tm.get("alpha"),
    }
    r = arm_radius if arm_radius is not None else tm.get("arm_radius")
    over["r"] = None if r is None else r * 1e-3
    names = {"k": "--k", "kb": "--kb", "alpha": "--alpha", "r": "--arm-radius"}
    try:
        return p.with_overrides(**over)
    except ParameterError as exc:
        raise ParameterError(names.get(exc.name, exc.name), exc.value, exc.expected) from exc


DESIGN_OPTS = (
    "layers",
    "a",
    "b",
    "c",
    "min_beam",
    "pores",
    "r_outer",
    "r_inner",
    "pitch_z",
    "clamp_height",
    "no_clamps",
    "tolerance",
)
MODEL_OPTS = ("k", "kb", "alpha", "arm_radius", "youngs")


def _design_and_model(opts: dict):
    """The design, the model's constants and the template's metadata a command's options
    describe (the method checked too, where the command has one)."""
    from .io.templates import load_template
    from .model import METHODS

    if "method" in opts and opts["method"] not in METHODS:
        raise ParameterError("--method", opts["method"], "one of " + ", ".join(METHODS))
    template = opts["template"]
    design = design_from_options(template, **{k: opts[k] for k in DESIGN_OPTS})
    _, meta, model = load_template(template) if template else ({}, {}, {})
    params = model_from_options(design, template_model=model, **{k: opts[k] for k in MODEL_OPTS})
    return design, params, meta


def _version(value: bool):
    if value:
        from . import __version__

        typer.echo(f"metagen {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
):
    """Design, check and virtually test the Poynting cylinder metamaterial."""


def design_from_options(template, **opts):
    """The Design the flags describe: defaults < template < flags."""
    from .design import Design
    from .io.templates import template_design

    no_clamps = opts.pop("no_clamps", False)
    given = {k: v for k, v in opts.items() if v is not None}
    if no_clamps:
        given["clamps"] = False
    if "c" in given and "min_beam" in given:
        raise ParameterError(
            "--c and --min-beam",
            (given["c"], given["min_beam"]),
            "only one of them (min_beam determines c)",
        )
    if template:
        return template_design(template, **given)
    return Design(**given)


def _fail(exc: BaseException) -> None:
    typer.echo(f"metagen: error: {exc}", err=True)
    raise typer.Exit(getattr(exc, "exit_code", 1))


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
            "mesh",
            f"{s.triangles} triangles, genus {s.genus}, "
            f"{'watertight' if s.watertight else 'NOT watertight'}, "
            f"{s.bodies} bod{'y' if s.bodies == 1 else 'ies'}, "
            f"{s.volume_mm3 / 1000:.2f} mL resin",
        ),
        ("tolerance", f"{d.tolerance:g} mm"),
        ("printable", f"{p.verdict} on {p.printer}"),
    ]
    rows += [("  warning", w) for w in p.warnings] + [("  error", e) for e in p.errors]
    rows.append(("timings", ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in timings.items())))
    rows += [("wrote", f) for f in files]
    return _table(rows)


@app.command()
def build(
    layers: Layers = None,
    a: A = None,
    b: B = None,
    c: C = None,
    min_beam: MinBeam = None,
    pores: Pores = None,
    r_outer: ROuter = None,
    r_inner: RInner = None,
    pitch_z: PitchZ = None,
    clamp_height: ClampHeight = None,
    no_clamps: NoClamps = False,
    tolerance: Tolerance = None,
    template: Template = None,
    name: Annotated[str | None, typer.Option(help="Base name of the outputs.")] = None,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("out"),
    format: Annotated[Format, typer.Option("--format", help="Mesh files to write.")] = Format.both,
    force: Annotated[
        bool,
        typer.Option(
            help="Write the part even if it fails a printability check or the build volume."
        ),
    ] = False,
    no_png: Annotated[bool, typer.Option("--no-png", help="Skip the rendered picture.")] = False,
    printer: Annotated[str, typer.Option(help="Printer profile NAME or PATH.")] = "form2-elastic",
):
    """Carve the part, check it will print, and write STL, 3MF, JSON and a PNG."""
    opts = dict(locals())
    t_start = time.perf_counter()
    try:
        from .api import build as api_build
        from .io.atomic import ensure_dir, write_all
        from .io.meshfiles import stl_bytes, threemf_bytes
        from .io.report import build_report, json_bytes
        from .io.templates import load_printer, load_template

        design = design_from_options(template, **{k: opts[k] for k in DESIGN_OPTS})
        if name is None:
            name = load_template(template)[1].get("name", "part") if template else "part"
        _check_name(name)
        profile = load_printer(printer)
        result = api_build(design, profile, force=force)
        out_dir = ensure_dir(out)
        timings = {"geometry": result.timings_s["geometry"]}
        blobs = {}
        # the picture is numpy and zlib work that releases the GIL: draw it on the second
        # core while this one exports the mesh and runs the model
        with ThreadPoolExecutor(max_workers=1) as pool:
            png = None
            if not no_png:
                from .io.render import render_png

                title = (
                    f"{name}: {design.layers} layers, a = {design.a:g}, b = {design.b:g}, "
                    f"c = {design.c:.3g} mm"
                )
                png = pool.submit(_timed, render_png, result.vertices, result.faces, title=title)
            t0 = time.perf_counter()
            if format in (Format.stl, Format.both):
                blobs[out_dir / f"{name}.stl"] = stl_bytes(result.vertices, result.faces)
            if format in (Format.threemf, Format.both):
                blobs[out_dir / f"{name}.3mf"] = threemf_bytes(result.vertices, result.faces)
            timings["export"] = time.perf_counter() - t0
            timings["checks"] = result.timings_s["checks"]
            t0 = time.perf_counter()
            from .model import params_from_design
            from .model import predict as model_predict
            from .model.params import BUILD_PREDICTS_UP_TO

            if design.layers <= BUILD_PREDICTS_UP_TO:
                prediction = model_predict(params_from_design(design)).to_dict()
            else:
                prediction = {
                    "skipped": f"{design.layers} layers: the model's solves grow as "
                    f"layers^3, so build runs it up to {BUILD_PREDICTS_UP_TO}; "
                    "run metagen predict with the same options for it"
                }
            timings["prediction"] = time.perf_counter() - t0
            if png is not None:
                blobs[out_dir / f"{name}.png"], timings["png"] = png.result()
        json_path = out_dir / f"{name}.json"
        files = [str(p) for p in [*blobs, json_path]]
        timings["total"] = time.perf_counter() - t_start
        report = build_report(result, name, files, timings, prediction)
        blobs[json_path] = json_bytes(report)
        write_all(blobs)
    except MetagenError as exc:
        _fail(exc)
    typer.echo(_summary(result, files, timings))
    if "skipped" in prediction:
        typer.echo(_table([("model", "skipped: " + prediction["skipped"])]))
    else:
        typer.echo(_table(_prediction_lines(prediction)))


def _prediction_lines(pr: dict) -> list[tuple[str, str]]:
    m = pr["model"]
    rows = [
        (
            "model",
            f"{m['name']}; method {m['method']}"
            + (
                " (EXTRAPOLATION: " + "; ".join(m["extrapolation_reasons"]) + ")"
                if m["extrapolation"]
                else ""
            ),
        ),
        ("delta_b", f"{pr['delta_b']:.5f} (model), {pr['delta_b_formula']:.5f} (paper's formula)"),
        ("delta_c", f"{pr['delta_c']:.5f} (model), {pr['delta_c_formula']:.5f} (paper's formula)"),
        (
            "twist",
            f"phi = {pr['twist_coefficient']:.3f} sqrt(delta - delta_b) (fit), "
            f"{pr['twist_coefficient_formula']:.3f} (analytic)",
        ),
    ]
    for r in pr["regimes"]:
        rows.append(("G_n", f"{r['G_n_sign']} for delta {r['from']:.3f}..{r['to']:.3f}"))
    pk = pr["G_n_peak"]
    rows.append(("G_n peak", f"{pk['G_n_over_Y']:.4f} Y at delta = {pk['delta']:.3f}"))
    sv = pr["solver"]
    rows.append(
        (
            "solver",
            f"{'converged' if sv['converged'] else 'NOT converged'}, "
            f"max residual {sv['max_residual_N_m']:.1e} N m, "
            f"{sv['stability_losses']} losses of stability followed (largest tilt jump "
            f"{sv['largest_tilt_jump_at_a_loss_rad']:.3f} rad)",
        )
    )
    return rows


def _table(rows) -> str:
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k.ljust(width)}  {v}" for k, v in rows)


@app.command()
def predict(
    layers: Layers = None,
    a: A = None,
    b: B = None,
    c: C = None,
    min_beam: MinBeam = None,
    pores: Pores = None,
    r_outer: ROuter = None,
    r_inner: RInner = None,
    pitch_z: PitchZ = None,
    clamp_height: ClampHeight = None,
    no_clamps: NoClamps = False,
    tolerance: Tolerance = None,
    template: Template = None,
    k: K = None,
    kb: KB = None,
    alpha: Alpha = None,
    arm_radius: ArmRadius = None,
    youngs: Youngs = None,
    delta: Deltas = None,
    method: Method = "chain",
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
):
    """Predict delta_b, delta_c, the twist law and G_n, G_s over pre-compression (no mesh)."""
    opts = dict(locals())
    try:
        from .model import predict as model_predict

        _, params, _ = _design_and_model(opts)
        pr = model_predict(params, parse_deltas(delta), method=method).to_dict()
    except MetagenError as exc:
        _fail(exc)
    if json_out:
        from .io.report import json_bytes

        typer.echo(json_bytes(pr).decode(), nl=False)
    else:
        typer.echo(_table(_prediction_lines(pr)))
        typer.echo(
            "moduli (G_n/Y, G_s/Y):  "
            + ", ".join(
                f"{m['delta']:.3f}: {m['G_n_over_Y']:+.4f} {m['G_s_over_Y']:+.4f}"
                for m in pr["moduli"][:: max(1, len(pr["moduli"]) // 10)]
            )
        )


@app.command("test")
def test_harness(
    layers: Layers = None,
    a: A = None,
    b: B = None,
    c: C = None,
    min_beam: MinBeam = None,
    pores: Pores = None,
    r_outer: ROuter = None,
    r_inner: RInner = None,
    pitch_z: PitchZ = None,
    clamp_height: ClampHeight = None,
    no_clamps: NoClamps = False,
    tolerance: Tolerance = None,
    template: Template = None,
    k: K = None,
    kb: KB = None,
    alpha: Alpha = None,
    arm_radius: ArmRadius = None,
    youngs: Youngs = None,
    delta: Deltas = None,
    method: Method = "chain",
    name: Annotated[str | None, typer.Option(help="Subfolder of --out for the results.")] = None,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("out"),
):
    """Run the paper's rheometer experiments on the model: CSV and PNG into OUT/NAME/."""
    opts = dict(locals())
    try:
        from . import harness

        _, params, meta = _design_and_model(opts)
        name = name or meta.get("name", "part")
        _check_name(name)
        stages = {"fixed gap": 0, "fixed load": 0, "large torsion": 0}
        with typer.progressbar(length=100, label="experiments", file=sys.stderr) as bar:
            done = [0]

            def progress(stage, k_, n_):
                if stage in stages:
                    stages[stage] = k_ / n_
                frac = (
                    1
                    + 4 * stages["fixed gap"]
                    + 2 * stages["fixed load"]
                    + 6 * stages["large torsion"]
                ) / 13
                bar.update(int(100 * frac) - done[0])
                done[0] = int(100 * frac)

            data = harness.run(params, method=method, deltas=parse_deltas(delta), progress=progress)
        files = harness.write(data, Path(out) / name)
        summ = harness.summary(data)
    except MetagenError as exc:
        _fail(exc)
    rows = [
        ("twist", f"phi = {summ['twist_coefficient']:.3f} sqrt(delta - delta_b)"),
        (
            "large torsion",
            f"{summ['large_torsion_normal_force_peaks_loading']} normal-force "
            f"peaks on loading (+ and -); beams pass the vertical at phi = "
            + ", ".join(f"{x:.2f}" for x in summ["large_torsion_flip_phi_rad"]),
        ),
        (
            "",
            "stability lost at phi = "
            + ", ".join(f"{x:.2f}" for x in summ["large_torsion_snap_phi_rad"])
            + f"; largest tilt jump there {summ['large_torsion_largest_jump_rad']:.3f} rad "
            f"(a step moves tilts by {summ['large_torsion_median_step_rad']:.3f}): "
            + ("a snap" if summ["large_torsion_snaps"] else "no snap, the path is continuous"),
        ),
        ("solver", "all converged" if summ["all_converged"] else "NOT all converged"),
    ]
    rows += [("wrote", str(f)) for f in files]
    typer.echo(_table(rows))


def _check_name(name: str) -> None:
    if not NAME_RE.match(name) or ".." in name:
        raise ParameterError(
            "--name",
            name,
            "a plain file name: letters, digits, '.', '_' "
            "or '-', not starting with '.', no path separators or '..'",
        )


@app.command()
def check(
    file: Annotated[Path, typer.Argument(help="An STL or 3MF to check before printing.")],
    printer: Annotated[str, typer.Option(help="Printer profile NAME or PATH.")] = "form2-elastic",
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
):
    """Check any mesh against the printer: exit 0 if it will print, 1 if not (with reasons)."""
    try:
        from .io.meshfiles import load_mesh
        from .io.templates import load_printer
        from .printability import check_file

        profile = load_printer(printer)
        if not file.is_file():
            raise ParameterError("FILE", str(file), "an existing STL or 3MF file")
        if file.suffix.lower() not in (".stl", ".3mf"):
            raise ParameterError("FILE", str(file), "a .stl or .3mf file")
        mesh = load_mesh(file)
        verdict = check_file(mesh, profile)
    except MetagenError as exc:
        _fail(exc)
    except Exception as exc:  # a file trimesh cannot read is the user's input
        _fail(ParameterError("FILE", str(file), "a readable STL or 3MF", f"{exc}."))
    if json_out:
        from .io.report import json_bytes

        typer.echo(json_bytes({"file": str(file), **verdict.to_dict()}).decode(), nl=False)
    else:
        c = verdict.checks
        m = c["mesh"]
        rows = [
            ("file", str(file)),
            (
                "mesh",
                f"{m['triangles']} triangles, {m['bodies']} bod"
                f"{'y' if m['bodies'] == 1 else 'ies'}, "
                f"{'watertight' if m['watertight'] else 'NOT watertight'}, "
                f"{'consistently wound' if m['winding_consistent'] else 'winding flips'}, "
                f"{m['cavities']} enclosed cavities",
            ),
            (
                "size",
                " x ".join(f"{e:.2f}" for e in m["extent"]) + " mm, "
                f"{m['volume_mm3'] / 1000:.2f} mL resin",
            ),
            (
                "thinnest wall",
                f"{c['thinnest_wall_mm']:.3f} mm (measured on the mesh)"
                if c["thinnest_wall_mm"] < float("inf")
                else "none under 1 mm (measured on the mesh)",
            ),
            ("verdict", f"{verdict.verdict} on {verdict.printer}"),
        ]
        rows += [("  error", e) for e in verdict.errors]
        rows += [("  warning", w) for w in verdict.warnings]
        typer.echo(_table(rows))
    raise typer.Exit(0 if verdict.printable else 1)


class BenchWhat(StrEnum):
    geometry = "geometry"
    model = "model"
    all = "all"


@app.command()
def bench(
    what: Annotated[BenchWhat, typer.Argument(help="Which half to benchmark.")] = BenchWhat.all,
    repeats: Annotated[int, typer.Option(help="Repeats per timing (median).")] = 7,
    quick: Annotated[bool, typer.Option(help="Fewer sizes and repeats (a smoke run).")] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    out: Annotated[Path, typer.Option(help="Folder for CSV tables and charts.")] = Path(
        "out/bench"
    ),
):
    """Time the geometry (and model) against their baselines, side by side in one run."""
    try:
        from . import bench as B
        from .io import plots
        from .io.atomic import ensure_dir, write_all
        from .io.report import csv_bytes, json_bytes

        folder = ensure_dir(out)
        result, blobs = {}, {}
        if what in (BenchWhat.geometry, BenchWhat.all):
            g = result["geometry"] = B.run_geometry(repeats=repeats, quick=quick)
            blobs[folder / "geometry_strategies.csv"] = csv_bytes(g["strategies"])
            blobs[folder / "geometry_scaling.csv"] = csv_bytes(g["scaling"])
            blobs[folder / "geometry_tolerance.csv"] = csv_bytes(g["points"])
            blobs[folder / "geometry_tradeoff.png"] = plots.geometry_tradeoff_png(
                g["points"], g["printer_resolution_mm"], g["default_tolerance_mm"]
            )
        if what in (BenchWhat.model, BenchWhat.all):
            m = result["model"] = B.run_model(quick=quick)
            blobs[folder / "model_methods.csv"] = csv_bytes(m["methods"])
            blobs[folder / "model_formulas.csv"] = csv_bytes(m["formulas"])
            blobs[folder / "model_pareto.png"] = plots.model_pareto_png(m)
        write_all(blobs)
    except MetagenError as exc:
        _fail(exc)
    if json_out:
        typer.echo(json_bytes(result).decode(), nl=False)
    else:
        if "geometry" in result:
            typer.echo(B.format_geometry(result["geometry"]))
        if "model" in result:
            typer.echo(B.format_model(result["model"]))
        typer.echo(f"tables and charts in {out}")


def _timed(fn, *args, **kw):
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0


def main():
    """Console entry point."""
    try:
        app()
    except KeyboardInterrupt:
        typer.echo("metagen: interrupted; no partial file was left in place", err=True)
        sys.exit(130)


if __name__ == "__main__":
    main()
