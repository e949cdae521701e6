"""``metagen design``: inverse design, from target onsets and Poynting signs to printable
designs (the search itself is :func:`metagen.search.inverse.search`)."""

from __future__ import annotations

import contextlib
import io
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from . import common as C
from .predict import band_text


class Verify(StrEnum):
    fe = "fe"
    none = "none"


FIELD_FLAGS = {
    "a": "--a",
    "b": "--b",
    "c": "--c",
    "layers": "--layers",
    "pores": "--pores",
    "pitch_z": "--pitch-z",
    "r_outer": "--r-outer",
    "r_inner": "--r-inner",
    "clamp_height": "--clamp-height",
    "tolerance": "--tolerance",
}


def _bounds(text: str | None, free: tuple[str, ...]) -> dict:
    from ..errors import ParameterError
    from ..search.inverse import DEFAULT_BOUNDS, INTEGER

    bounds = dict(DEFAULT_BOUNDS)
    if not text:
        return bounds
    shape = "NAME=LO:HI pairs separated by commas, e.g. a=-0.3:-0.1,c=4:5"
    for part in text.split(","):
        name, eq, rng = part.strip().partition("=")
        lo_t, colon, hi_t = rng.partition(":")
        if not eq or not colon or name not in DEFAULT_BOUNDS:
            raise ParameterError("--bounds", text, shape + "; names: " + ", ".join(bounds))
        try:
            lo, hi = float(lo_t), float(hi_t)
        except ValueError:
            raise ParameterError("--bounds", text, shape) from None
        if not (lo < hi) or not all(abs(v) < 1e3 for v in (lo, hi)):
            raise ParameterError("--bounds", part, "LO < HI, both finite and below 1000")
        if name in INTEGER:
            lo, hi = int(round(lo)), int(round(hi))
        if name not in free:
            raise ParameterError("--bounds", part, f"bounds of free variables ({', '.join(free)})")
        bounds[name] = (lo, hi)
    return bounds


def _free(text: str, opts: dict) -> tuple[str, ...]:
    from ..errors import ParameterError
    from ..search.inverse import FREE_NAMES

    names = tuple(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    if not names:
        raise ParameterError("--free", text, "names among " + ", ".join(FREE_NAMES))
    for n in names:
        if n not in FREE_NAMES:
            raise ParameterError("--free", text, "names among " + ", ".join(FREE_NAMES))
        if opts.get(n) is not None:
            raise ParameterError(
                FIELD_FLAGS[n], opts[n], f"no value: {n} is free (--free {text}); drop one"
            )
    if "c" in names and opts.get("min_beam") is not None:
        raise ParameterError("--min-beam", opts["min_beam"], "no value while c is free")
    return names


def _command_line(d: dict) -> str:
    from ..design import Design

    ref = Design().to_dict()
    flags = [
        f"{flag} {d[k]:g}" if isinstance(d[k], float) else f"{flag} {d[k]}"
        for k, flag in FIELD_FLAGS.items()
        if d[k] != ref[k]
    ]
    if d["clamps"] != ref["clamps"]:
        flags.append("--no-clamps")
    return "metagen build " + " ".join(flags)


def _regimes_text(regimes: list[dict]) -> str:
    return ", ".join(f"{r['G_n_sign']} {r['from']:.3f}..{r['to']:.3f}" for r in regimes)


def _lines(res: dict) -> list[tuple[str, str]]:
    s = res["search"]
    rows = [("targets", "; ".join(t["label"] for t in res["targets"]))]
    rows.append(
        (
            "search",
            f"free {', '.join(s['free'])} ("
            + ", ".join(f"{k} {lo:g}..{hi:g}" for k, (lo, hi) in s["bounds"].items())
            + f"); {res['candidates_evaluated']} candidates screened, "
            f"{res['confirmed_by_spring_model']} confirmed by the spring model"
            + (
                f", the best verified by FE in {s['fe_seconds']:.1f} s ({s.get('fe_rounds', 1)} "
                f"round{'s' if s.get('fe_rounds', 1) > 1 else ''})"
                if s.get("fe_seconds") is not None
                else ""
            )
            + f"; {res['seconds']:.2f} s in all ({res['seconds_per_candidate'] * 1e3:.2f} ms "
            "a candidate for the cheap tier)",
        )
    )
    rows.append(("printer", f"{s['printer']}; no feature below {s['ligament_limit_mm']:g} mm"))
    if not res["reachable"]:
        rows.append(("UNREACHABLE", res["binding"]["text"] if res["binding"] else "no design"))
    for i, e in enumerate(res["designs"], 1):
        d, pr = e["design"], e["prediction"]
        label = f"#{i}" if res["reachable"] else "nearest"
        rows.append(
            (
                label,
                f"a = {d['a']:g}, b = {d['b']:g}, c = {d['c']:g} mm, {d['layers']} layers x "
                f"{d['pores']} pores, pitch_z {d['pitch_z']:g} mm: {e['verdict']}",
            )
        )
        cheap = e.get("cheap_tier") or e
        onsets = [f"{k} {pr[k]:.4g}" for k in ("delta_b", "delta_c") if pr[k] is not None]
        rows.append(
            (
                "  cheap tier",
                ", ".join(onsets)
                + "; G_n "
                + _regimes_text(pr["regimes"])
                + " (surrogate constants, spring model; "
                + ("meets every target" if cheap["meets_targets"] else "misses a target")
                + ")",
            )
        )
        for key in ("delta_b", "delta_c"):
            if pr[key] is None:
                why = pr.get("reasons", {}).get(key, "the model gives no value")
                rows.append(("  cheap tier", f"{key} none: {why}"))
        text = band_text(e.get("uncertainty") or {})
        if text:
            rows.append(("  band", text))
        rows.append(("  thinnest", f"{e['printability']['thinnest_mm']:.3f} mm"))
        far = e["extrapolation"]
        rows.append(
            (
                "  range",
                "EXTRAPOLATION: " + "; ".join(far) if far else "inside the FE data",
            )
        )
        rows += [("  warning", w) for w in e["printability"]["warnings"]]
        fe = e.get("fe")
        if fe and fe.get("prediction"):
            cm = fe["prediction"]
            cal = fe.get("calibration") or {}
            rows.append(
                (
                    "  FE-verified",
                    f"delta_b {C.fmt(cm['delta_b'], '.4g')}, delta_c "
                    f"{C.fmt(cm['delta_c'], '.4g')}; G_n {_regimes_text(cm['regimes'])} "
                    "(fe-anchored constants, spring model)",
                )
            )
            for key in ("delta_b", "delta_c"):
                if cm.get(key) is None and cm.get("reasons", {}).get(key):
                    rows.append(("  FE-verified", f"{key} none: {cm['reasons'][key]}"))
            rows.append(
                (
                    "  calibration",
                    f"{cal.get('level', fe['level'])} mesh, {cal.get('mesh', {}).get('dofs', '?')} "
                    f"dofs, {'cached' if cal.get('cached') else 'computed now'}; "
                    + _convergence_text(fe.get("convergence") or {}),
                )
            )
        elif fe:
            rows.append(("  FE", "not verified: " + fe["error"]))
        else:
            rows.append(("  FE", "unverified (--verify none)"))
            cal = e.get("calibrated") or {}
            if cal.get("used"):
                cm = cal["prediction"]
                rows.append(
                    (
                        "  fe-anchored",
                        f"delta_b {C.fmt(cm['delta_b'], '.4g')}, delta_c "
                        f"{C.fmt(cm['delta_c'], '.4g')} (FE-calibrated constants, cached)",
                    )
                )
        rows.append(
            (
                "  margins",
                ", ".join(
                    f"{k} {m['margin']:.2f} ({'met' if m['met'] else 'MISSED'})"
                    for k, m in e["margins"].items()
                )
                + (" (FE-verified)" if e.get("verified") else " (cheap tier)"),
            )
        )
        rows.append(("  build", _command_line(d)))
    band = (res["designs"][0].get("uncertainty") or {}) if res["designs"] else {}
    wide = [
        t["label"]
        for t in res["targets"]
        if t["kind"] in ("delta_b", "delta_c")
        and band.get(t["kind"])
        and band[t["kind"]][1] - band[t["kind"]][0] > 2 * t["tol"]
    ]
    if wide and not res.get("verified"):
        calibrated = ((res["designs"][0].get("calibrated") or {}).get("used")) is not None
        then = (
            "the fe-anchored prediction above is the better estimate; print a test part"
            if calibrated
            else "calibrate the winner by FE (metagen calibrate with its parameters) and "
            "print a test part before relying on it"
        )
        rows.append(
            (
                "accuracy",
                "the band is wider than the tolerance of "
                + "; ".join(wide)
                + f": the cheap tier cannot promise it; {then}",
            )
        )
    cals = [e.get("calibrated") or {} for e in res["designs"]]
    if not res.get("verified"):
        rows.append(
            (
                "UNVERIFIED",
                "the cheap tier alone (--verify none): no FE has checked these designs; "
                "rerun without --verify none before printing",
            )
        )
        if cals and not any(c.get("used") for c in cals):
            rows.append(("hint", cals[0].get("reason", "")))
    return rows


def _convergence_text(conv: dict) -> str:
    parts = [
        f"{k} {conv[k]['median']:.1%} (worst {conv[k]['max']:.1%})"
        for k in ("k_anchored", "kb_anchored", "delta_b")
        if isinstance(conv.get(k), dict)
    ]
    if not parts:
        return conv.get("why", "convergence not measured")
    n = next(v["designs"] for v in conv.values() if isinstance(v, dict))
    return (
        "its error taken as the default mesh's last change, "
        + ", ".join(parts).replace("_anchored", " (anchored)")
        + f" from the coarse mesh on {n} {conv.get('draw', 'held-out')} designs"
    )


@C.with_options(C.DESIGN_OPTIONS)
def design(
    delta_b: Annotated[
        str | None,
        typer.Option("--delta-b", help="Target buckling onset, VALUE or VALUE+-TOL.", metavar="T"),
    ] = None,
    delta_c: Annotated[
        str | None,
        typer.Option("--delta-c", help="Target contact onset, VALUE or VALUE+-TOL.", metavar="T"),
    ] = None,
    gn_sign: Annotated[
        list[str] | None,
        typer.Option(
            "--gn-sign",
            help="G_n sign at a pre-compression, SIGN@DELTA (+@0.10, -@0.02, 0@0.06); repeatable.",
            metavar="S@D",
        ),
    ] = None,
    gn_positive: Annotated[
        list[str] | None,
        typer.Option(
            "--gn-positive", help="G_n positive over a window LO:HI; repeatable.", metavar="LO:HI"
        ),
    ] = None,
    twist: Annotated[
        str | None,
        typer.Option(
            "--twist",
            help="Target twist coefficient A (phi = A sqrt(delta - delta_b)).",
            metavar="T",
        ),
    ] = None,
    free: Annotated[
        str, typer.Option(help="Free variables among a, b, c, pitch_z, layers, pores.")
    ] = "a,b,c",
    bounds: Annotated[
        str | None,
        typer.Option(
            help="Search bounds of free variables, e.g. a=-0.3:-0.1,c=4:5 (defaults: a "
            "-0.35:0, b 0:0.42, c 3.5:5.4, pitch_z 8:13, layers 2:10, pores 6:12)."
        ),
    ] = None,
    min_ligament: Annotated[
        float | None,
        typer.Option(help="Tighten the printer's minimum feature width, mm.", metavar="MM"),
    ] = None,
    top: Annotated[int, typer.Option(help="How many designs to return.", min=1, max=20)] = 3,
    seed: Annotated[int, typer.Option(help="Seed of the search (deterministic).")] = 0,
    verify: Annotated[
        Verify,
        typer.Option(
            help="fe: calibrate the best candidates by FE (default mesh, cached) and answer by "
            "their fe-anchored predictions; none: the cheap tier alone, unverified."
        ),
    ] = "fe",
    scheduler: Annotated[
        str | None,
        typer.Option(
            help="Dask scheduler address for the FE verification (default: local workers).",
            metavar="ADDR",
        ),
    ] = None,
    build: Annotated[
        bool,
        typer.Option("--build", help="Write the winner's part as metagen build does.", metavar=""),
    ] = False,
    name: Annotated[str, typer.Option(help="Base name of the built part.")] = "design",
    out: C.Out = Path("out"),
    printer: C.Printer = "form2-elastic",
    json_out: C.Json = False,
    *,
    opts: dict,
):
    """Search printable designs for target onsets and G_n signs: exit 0 with the best designs
    when one meets every target, 1 with the nearest and the binding constraint when none
    does, 2 for targets that are invalid in themselves."""
    with C.guard("searching designs", opts):
        from ..errors import ParameterError
        from ..search.inverse import (
            Space,
            check_targets,
            search,
            sign_target,
            value_target,
            window_target,
        )

        targets = []
        for kind, flag, text in (
            ("delta_b", "--delta-b", delta_b),
            ("delta_c", "--delta-c", delta_c),
            ("twist", "--twist", twist),
        ):
            if text is not None:
                targets.append(value_target(kind, flag, text))
        targets += [sign_target(t) for t in gn_sign or []]
        targets += [window_target(t) for t in gn_positive or []]
        check_targets(targets)
        if min_ligament is not None and not 0.0 < min_ligament < 100.0:
            raise ParameterError("--min-ligament", min_ligament, "a width in (0, 100) mm")
        if build:
            C.check_name(name)
        names = _free(free, opts)
        resolved = C.resolve(opts, printer=printer, strict_model=False)
        base = resolved.design.to_dict()
        fixed = {
            k: base[k]
            for k in ("a", "b", "c", "pores", "layers", "pitch_z", "r_outer", "r_inner")
            if k not in names
        }
        fixed["clamp_height"] = base["clamp_height"]
        extra = {"tolerance": base["tolerance"], "clamps": base["clamps"]}
        space = Space(names, _bounds(bounds, names), fixed, extra)
        res = search(
            targets,
            space,
            resolved.printer,
            min_ligament=min_ligament,
            top=top,
            seed=seed,
            verify=str(verify.value if hasattr(verify, "value") else verify),
            scheduler=scheduler,
        )
        for e in res["designs"]:  # the keys of metagen predict --json, tier included
            C.attach_tier(e["prediction"], {"requested": "mapped", "used": "mapped"})
        if build and res["reachable"]:
            res["built"] = _build(res["designs"][0]["design"], name, out, printer, json_out)
        if json_out:
            from ..io.report import json_bytes

            C.echo(json_bytes(res).decode(), nl=False)
        else:
            C.echo(C.table(_lines(res)))
            if res.get("built"):
                C.echo(res["built"]["console"])
        if not res["reachable"]:
            raise typer.Exit(1)


def _build(d: dict, name: str, out: Path, printer: str, quiet: bool) -> dict:
    """``metagen build`` of a returned design, through the build command itself."""
    from .build import Format
    from .build import build as build_cmd

    values = {k: None for k, _, _ in C.DESIGN_OPTIONS + C.MODEL_OPTIONS}
    values.update({k: d[k] for k in FIELD_FLAGS})
    values["clamps"] = d["clamps"]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        build_cmd(
            name=name,
            out=out,
            format=Format.both,
            force=False,
            png=True,
            predict=True,
            printer=printer,
            **values,
        )
    files = [str(Path(out) / f"{name}.{ext}") for ext in ("stl", "3mf", "png", "json")]
    return {"files": files, "command": _command_line(d), "console": buf.getvalue().rstrip()}
