"""``metagen calibrate``: the spring model's constants from finite elements of the design."""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated

import typer

from . import common as C


class Mesh(StrEnum):
    coarse = "coarse"
    default = "default"
    fine = "fine"


def calibration_dict(cal, cached: bool, spring_delta_b) -> dict:
    """The stable JSON of ``metagen calibrate`` (keys are an interface)."""
    res = cal.result
    return {
        "tier": "fe",
        "constants": cal.constants,
        "Yeff_over_Y": res.Yeff_over_Y,
        "Gs0_over_Y": res.Gs0_over_Y,
        "delta_b_fe": res.delta_b,
        "delta_b_spring": spring_delta_b,
        "mode_family": res.mode_family,
        "mesh": {
            "level": res.level,
            "elements": res.mesh.elements,
            "dofs": res.mesh.dofs,
            "size_mm": list(res.mesh.size_mm),
            "algorithm_3d": res.mesh.algorithm_3d,
            "wall_size_repair": res.mesh.wall_size_repair,
            "wall_surfaces": res.mesh.wall_surfaces,
        },
        "convergence": cal.convergence,
        "contact_error": cal.contact_error,
        "seconds": cal.seconds,
        "seconds_by_stage": res.seconds,
        "peak_memory_mb": res.peak_memory_mb,
        "cached": cached,
        "design": cal.design,
    }


@C.with_options(C.DESIGN_OPTIONS)
def calibrate(
    mesh: Annotated[Mesh, typer.Option(help="FE mesh level.")] = Mesh.default,
    sensitivity: Annotated[
        bool,
        typer.Option(
            "--sensitivity/--no-sensitivity",
            help="Also the onset's sensitivity to a 0.05 mm print error of the thinnest hinge "
            "(two more coarse analyses).",
            metavar="",
        ),
    ] = True,
    json_out: C.Json = False,
    *,
    opts: dict,
):
    """Calibrate the spring model by finite elements of this design: k, k_b, alpha, r with
    their mesh convergence (cached: a second call costs nothing)."""
    with C.guard("calibrating by finite elements", opts):
        import math

        from ..calibration import fe_calibration
        from ..model import chain

        design = C.resolve({**opts, "constants": "mapped"}, strict_model=False).design
        with C.progress_bar("calibrating (cached afterwards)") as update:
            cal, cached = fe_calibration(design, mesh.value, progress=lambda f, _: update(f))
        out = calibration_dict(cal, cached, None)
        try:
            from ..calibration import params_for
            from ..model.predict import onset_reasons

            p, _ = params_for(design, "fe", level=mesh.value)
            db = chain.delta_b(p)
            out["delta_b_spring"] = db if math.isfinite(db) else None
            if out["delta_b_spring"] is None:
                out["reasons"] = {"delta_b_spring": onset_reasons(p)["delta_b"]}
        except Exception as exc:  # the FE numbers stand without the spring model's onset
            out["delta_b_spring_error"] = f"{type(exc).__name__}: {exc}"
            out["reasons"] = {"delta_b_spring": f"the spring model has no answer: {exc}"}
        if sensitivity:
            from ..calibration import sensitivity as neck

            base = cal.coarser.delta_b if cal.coarser is not None else None
            if mesh.value == "coarse":
                base = cal.result.delta_b
            C.announce("the onset's sensitivity to the hinge: two more coarse analyses")
            out["sensitivity"] = neck(design, "coarse", base_delta_b=base)
        if json_out:
            from ..io.report import json_bytes

            C.echo(json_bytes(out).decode(), nl=False)
            return
        c, conv = out["constants"], out["convergence"] or {}

        def change(key):
            return f" (change against the coarser mesh {conv[key]:.1%})" if key in conv else ""

        rows = [
            (
                "mesh",
                f"{mesh.value}: {out['mesh']['elements']} P2 tetrahedra, {out['mesh']['dofs']} "
                f"dofs, element size {out['mesh']['size_mm'][0]:.2g}.."
                f"{out['mesh']['size_mm'][1]:.2g} mm"
                + (
                    f" (gmsh {out['mesh']['algorithm_3d']}, the walls"
                    + (" in eighths," if out["mesh"]["wall_surfaces"] == "eighths" else "'")
                    + f" size x{out['mesh']['wall_size_repair']:g} where the first mesh failed)"
                    if out["mesh"]["wall_size_repair"] != 1.0
                    or out["mesh"]["algorithm_3d"] != "HXT"
                    or out["mesh"]["wall_surfaces"] != "one"
                    else ""
                )
                + (", from the cache" if cached else f", {out['seconds']:.1f} s"),
            ),
            ("Y_eff / Y", f"{out['Yeff_over_Y']:.4f}{change('Yeff_over_Y')}"),
            ("k", f"{c['k_N_per_m']:.1f} N/m{change('k_N_per_m')}"),
            ("G_s(0) / Y", f"{out['Gs0_over_Y']:.3e}{change('Gs0_over_Y')}"),
            ("k_b", f"{c['kb_N_m']:.3e} N m{change('kb_N_m')}"),
            (
                "delta_b",
                f"{C.fmt(out['delta_b_fe'], '.4f')} (linear FE buckling, {out['mode_family']})"
                f"{change('delta_b')}; "
                + (
                    f"{out['delta_b_spring']:.4f} (spring model with these constants)"
                    if out["delta_b_spring"] is not None
                    else "spring model with these constants: none: "
                    + out.get("reasons", {}).get("delta_b_spring", "no value")
                ),
            ),
            (
                "contact",
                f"alpha {c['alpha_rad']:.4f} rad, r {c['arm_radius_mm']:.3f} mm (from the contour)"
                if c["alpha_rad"] is not None
                else "none: " + (out["contact_error"] or ""),
            ),
        ]
        sv = out.get("sensitivity")
        if sv:
            thick, thin = sv["thicker_neck"], sv["thinner_neck"]

            def side(x):
                if x["delta_b"] is None:
                    return "no design (" + x["reason"][:80] + ")"
                return f"{x['delta_b']:.5f} ({x['relative_change']:+.0%})"

            rows.append(
                (
                    "sensitivity",
                    f"thinnest hinge +-{sv['neck_error_mm']:g} mm (c -+{sv['dc_mm']:.3f} mm), "
                    f"coarse mesh: delta_b {sv['delta_b']:.5f} becomes {side(thick)} with a "
                    f"thicker and {side(thin)} with a thinner hinge"
                    + (
                        f"; d delta_b/dc = {sv['d_delta_b_d_c_per_mm']:.4f} /mm, delta_b ~ "
                        f"c^{sv['exponent_in_c']:.0f}"
                        if "exponent_in_c" in sv
                        else ""
                    ),
                )
            )
        C.echo(C.table(rows))
