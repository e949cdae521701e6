"""``metagen predict`` and ``metagen test``: the spring model's predictions and the virtual
rheometer experiments."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from . import common as C
from .calibrate import Mesh as FEMesh


def _quantity(pr: dict, key: str, model_spec: str, formula_key: str | None) -> str:
    value = pr.get(key)
    if value is None:
        return "none: " + pr.get("reasons", {}).get(key, "the model gives no value")
    text = f"{value:{model_spec}} (model)"
    formula = pr.get(formula_key) if formula_key else None
    if formula is not None:
        text += f", {formula:{model_spec}} (paper's formula)"
    return text


def band_text(band: dict) -> str:
    """The 90 % band of the onsets (:func:`metagen.model.band.onset_band`) as one line;
    '' where there is none to show and nothing to say."""
    spans = [
        f"{k} {band[k][0]:.4g}..{band[k][1]:.4g}" for k in ("delta_b", "delta_c") if band.get(k)
    ]
    note = f"; {band['note']}" if band.get("note") else ""
    if spans:
        return ", ".join(spans) + " (90 %, the surrogate's uncertainty)" + note
    return "none: " + band["note"] if band.get("note") else ""


def prediction_lines(pr: dict) -> list[tuple[str, str]]:
    """The prediction as console rows; a quantity without a value says why."""
    m = pr["model"]
    rows = [
        (
            "model",
            f"{m['name']}; constants {_sources(m)}; method {m['method']}"
            + (
                " (EXTRAPOLATION: " + "; ".join(m["extrapolation_reasons"]) + ")"
                if m["extrapolation"]
                else ""
            ),
        ),
        ("delta_b", _quantity(pr, "delta_b", ".5f", "delta_b_formula")),
        ("delta_c", _quantity(pr, "delta_c", ".5f", "delta_c_formula")),
    ]
    text = band_text(pr.get("uncertainty") or {})
    if text:
        rows.append(("band", text))
    A, A_f = pr.get("twist_coefficient"), pr.get("twist_coefficient_formula")
    if A is None:
        rows.append(("twist", "none: " + pr.get("reasons", {}).get("twist_coefficient", "")))
    else:
        rows.append(
            (
                "twist",
                f"phi = {A:.3f} sqrt(delta - delta_b) (fit), {C.fmt(A_f, '.3f')} (analytic)",
            )
        )
    for r in pr["regimes"]:
        rows.append(("G_n", f"{r['G_n_sign']} for delta {r['from']:.3f}..{r['to']:.3f}"))
    pk = pr.get("G_n_peak")
    if pk and pk.get("G_n_over_Y") is not None:
        rows.append(("G_n peak", f"{pk['G_n_over_Y']:.4f} Y at delta = {pk['delta']:.3f}"))
    elif "G_n_peak" in pr.get("reasons", {}):
        rows.append(("G_n peak", "none: " + pr["reasons"]["G_n_peak"]))
    sv = pr["solver"]
    rows.append(
        (
            "solver",
            f"{'converged' if sv['converged'] else 'NOT converged'}, "
            f"max residual {C.fmt(sv.get('max_residual_N_m'), '.1e')} N m, "
            f"{sv['stability_losses']} losses of stability followed (largest tilt jump "
            f"{C.fmt(sv.get('largest_tilt_jump_at_a_loss_rad'), '.3f')} rad)",
        )
    )
    cal = m.get("calibration")
    if cal:
        conv = cal.get("convergence") or {}
        rows.append(
            (
                "calibration",
                f"FE, mesh {cal['level']} ({cal['mesh']['dofs']} dofs"
                f"{', cached' if cal.get('cached') else ''}): Y_eff/Y {cal['Yeff_over_Y']:.4f}, "
                f"G_s(0)/Y {cal['Gs0_over_Y']:.2e}, linear twist buckling delta_b "
                f"{C.fmt(cal.get('delta_b_fe'), '.4f')}"
                + (
                    f"; change against the coarser mesh: Y_eff {conv['Yeff_over_Y']:.1%}, "
                    f"k_b {conv['kb_N_m']:.1%}"
                    if conv
                    else ""
                ),
            )
        )
    for note in pr.get("notes", []):
        rows.append(("note", note))
    if m.get("hint"):
        rows.append(("hint", m["hint"]))
    return rows


def _sources(m: dict) -> str:
    src = m.get("source", {})
    if src.get("constants") not in (None, "mapped"):
        return src["constants"]
    kinds = sorted({str(v).split(":")[0] for k, v in src.items() if k in ("k", "kb", "alpha", "r")})
    return "/".join(kinds) if kinds else "paper"


@C.with_options(C.DESIGN_OPTIONS, C.MODEL_OPTIONS, C.SWEEP_OPTIONS)
def predict(json_out: C.Json = False, *, opts: dict):
    """Predict delta_b, delta_c, the twist law and G_n, G_s over pre-compression (no mesh)."""
    delta, method = opts["delta"], opts["method"]
    with C.guard("predicting", opts):
        from ..model import predict as model_predict

        resolved = C.resolve(opts)
        from ..model.band import onset_band

        pr = model_predict(resolved.params, C.parse_deltas(delta), method=method).to_dict()
        C.attach_tier(pr, resolved.tier)
        pr["uncertainty"] = onset_band(resolved.params)
        if json_out:
            from ..io.report import json_bytes

            C.echo(json_bytes(pr).decode(), nl=False)
        else:
            C.echo(C.table(prediction_lines(pr)))
            mod = pr["moduli"]
            C.echo(
                "moduli (G_n/Y, G_s/Y):  "
                + ", ".join(
                    f"{m['delta']:.3f}: {C.fmt(m['G_n_over_Y'], '+.4f')} "
                    f"{C.fmt(m['G_s_over_Y'], '+.4f')}"
                    for m in mod[:: max(1, len(mod) // 10)]
                )
            )


class FEDomain(StrEnum):
    wedge = "wedge"
    sector = "sector"


class Family(StrEnum):
    odd = "odd"
    even = "even"
    both = "both"


class Tier(StrEnum):
    spring = "spring"
    fe = "fe"


@C.with_options(C.DESIGN_OPTIONS, C.MODEL_OPTIONS, C.SWEEP_OPTIONS)
def test_harness(
    name: Annotated[
        str | None,
        C.opt(help="Subfolder of --out for the results.", default="part"),
    ] = None,
    out: C.Out = Path("out"),
    tier: Annotated[
        Tier,
        typer.Option(
            help="spring: the paper's spring model (seconds); fe: nonlinear finite elements "
            "of the design's own geometry (minutes, cached)."
        ),
    ] = Tier.spring,
    mesh: Annotated[
        FEMesh, typer.Option(help="With --tier fe: the mesh level (as calibrate's).")
    ] = FEMesh.coarse,
    imperfection: Annotated[
        float,
        typer.Option(
            help="With --tier fe: the seeded buckling mode's amplitude over the thinnest "
            "hinge (0 .. 0.5).",
            metavar="FRACTION",
        ),
    ] = 0.05,
    delta_max: Annotated[
        float,
        typer.Option(
            help="With --tier fe: where the compression stops if the pore walls have not met.",
            metavar="STRAIN",
        ),
    ] = 0.2,
    phi_max: Annotated[
        float,
        typer.Option(
            help="With --tier fe: each torsion's amplitude (rad), recorded at its quarters.",
            metavar="RAD",
        ),
    ] = 0.1,
    experiments: Annotated[
        str | None,
        typer.Option(
            help="With --tier fe: which to run, a comma list of clamped (compression, plates "
            "held), torsion (from it) and free (compression, top free to turn); all by default.",
            metavar="LIST",
        ),
    ] = None,
    domain: Annotated[
        FEDomain,
        typer.Option(
            help="With --tier fe: wedge (pi/n, half-turn cuts: the twist odd about "
            "mid-height only) or sector (2 pi/n, cyclic cuts: both twist families; twice the "
            "unknowns)."
        ),
    ] = FEDomain.wedge,
    imperfection_mode: Annotated[
        Family,
        typer.Option(
            help="With --tier fe: the twist family seeded as the imperfection, odd or even "
            "about mid-height or both (even and both need --domain sector)."
        ),
    ] = Family.odd,
    json_out: C.Json = False,
    *,
    opts: dict,
):
    """Run the paper's rheometer experiments: CSV and PNG into OUT/NAME/ (the spring model,
    or with --tier fe nonlinear finite elements, the torsions at --delta plus 0.005, 0.03,
    0.06, 0.10)."""
    delta, method = opts["delta"], opts["method"]
    if tier == Tier.fe:
        from .rheometer_fe import run_fe

        return run_fe(
            opts,
            name,
            out,
            mesh.value,
            imperfection,
            delta_max,
            json_out,
            phi_max,
            experiments,
            domain.value,
            imperfection_mode.value,
        )
    with C.guard("running the virtual experiments", opts):
        from ..rheometer import spring

        resolved = C.resolve(opts)
        name = name or resolved.meta.get("name", "part")
        C.check_name(name)
        deltas = C.parse_deltas(delta)
        stages = {"fixed gap": 0.0, "fixed load": 0.0, "large torsion": 0.0}
        with C.progress_bar("experiments") as update:

            def progress(stage, k_, n_):
                if stage in stages:
                    stages[stage] = k_ / n_
                update(
                    (
                        1
                        + 4 * stages["fixed gap"]
                        + 2 * stages["fixed load"]
                        + 6 * stages["large torsion"]
                    )
                    / 13
                )

            data = spring.run(resolved.params, method=method, deltas=deltas, progress=progress)
        tier = resolved.tier.get("used")
        files = spring.write(data, Path(out) / name)
        summ = spring.summary(data)
        rows = [
            (
                "constants",
                tier + (f" ({resolved.tier['hint']})" if resolved.tier.get("hint") else ""),
            ),
            (
                "twist",
                "phi = " + C.fmt(summ["twist_coefficient"], ".3f") + " sqrt(delta - delta_b)"
                if C.fmt(summ["twist_coefficient"]) != "none"
                else "none: the column does not buckle in the twist mode before contact",
            ),
            (
                "large torsion",
                f"{summ['large_torsion_normal_force_peaks_loading']} normal-force "
                f"peaks on loading (+ and -); beams pass the vertical at phi = "
                + (", ".join(f"{x:.2f}" for x in summ["large_torsion_flip_phi_rad"]) or "none"),
            ),
            (
                "",
                "stability lost at phi = "
                + (", ".join(f"{x:.2f}" for x in summ["large_torsion_snap_phi_rad"]) or "none")
                + f"; largest tilt jump there {summ['large_torsion_largest_jump_rad']:.3f} rad "
                f"(a step moves tilts by {summ['large_torsion_median_step_rad']:.3f}): "
                + ("a snap" if summ["large_torsion_snaps"] else "no snap, the path is continuous"),
            ),
            ("solver", "all converged" if summ["all_converged"] else "NOT all converged"),
        ]
        rows += [("wrote", str(f)) for f in files]
        C.echo(C.table(rows))
