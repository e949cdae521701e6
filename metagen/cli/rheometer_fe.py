"""``metagen test --tier fe``: the rheometer's experiments by nonlinear FE (thin: parse, call,
print)."""

from __future__ import annotations

from pathlib import Path

from . import common as C


def _fe_settings(
    level: str,
    imperfection: float,
    delta: str | None,
    delta_max: float = 0.2,
    phi_max=0.1,
    domain: str = "wedge",
    seed: str = "odd",
):
    import math

    from ..errors import ParameterError
    from ..fe.rheometer_settings import TORSION_DELTAS, Settings

    if not (math.isfinite(imperfection) and 0.0 <= imperfection <= 0.5):
        raise ParameterError("--imperfection", imperfection, "0 .. 0.5 (of the thinnest hinge)")
    if not (math.isfinite(delta_max) and 0.001 <= delta_max <= 0.4):
        raise ParameterError("--delta-max", delta_max, "0.001 .. 0.4 (compression strain)")
    if not (math.isfinite(phi_max) and 0.001 <= phi_max <= 0.5):
        raise ParameterError("--phi-max", phi_max, "0.001 .. 0.5 (rad, the torsion's amplitude)")
    if domain == "wedge" and seed != "odd":
        raise ParameterError(
            "--imperfection-mode",
            seed,
            "odd on the wedge (its half-turn cuts hold only that family); even or both need "
            "--domain sector",
        )
    extra = C.parse_deltas(delta)
    deltas = set(TORSION_DELTAS)
    if extra is not None:
        bad = [float(x) for x in extra if x >= delta_max]
        if bad:
            raise ParameterError(
                "--delta",
                delta,
                f"pre-compressions below the compression's end ({delta_max:g})",
                f"The first bad value is {bad[0]:g}.",
            )
        deltas |= {round(float(x), 12) for x in extra}
    # the defaults beyond a shorter compression are reported as not reached
    return Settings(
        level=level,
        imperfection=imperfection,
        delta_max=delta_max,
        torsion_deltas=tuple(sorted(d for d in deltas if d < delta_max)),
        phi_max=phi_max,
        # the recorded angles: quarters of the amplitude (the paper's fits are over phi < 0.2)
        phis=tuple(round(phi_max * k / 4, 12) for k in (1, 2, 3, 4)),
        domain=domain,
        seed=seed,
    )


def _experiments(text: str | None) -> tuple[str, ...]:
    """--experiments: a comma list of clamped, torsion, free (all where not given)."""
    from ..errors import ParameterError
    from ..rheometer.fe import EXPERIMENTS

    if text is None:
        return EXPERIMENTS
    got = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in got if t not in EXPERIMENTS]
    if bad or not got:
        raise ParameterError(
            "--experiments", text, "a comma list of " + ", ".join(EXPERIMENTS) + " (all by default)"
        )
    return tuple(e for e in EXPERIMENTS if e in got)


def _spring(resolved, deltas):
    """The spring model's curves for the overlay, or None with the reason."""
    if resolved.params is None:
        return None, resolved.model_error or "no model constants"
    import numpy as np

    from ..model import experiments as X

    d = np.round(np.linspace(0.0, 0.2, 81), 10)
    free = X.compression(resolved.params, d, clamped=False)
    tor = X.fixed_gap_torsion(resolved.params, np.asarray(deltas, float))
    return {
        "delta": d.tolist(),
        "stress_over_Y": np.asarray(free.sigma_over_Y).tolist(),
        "twist_rad": np.asarray(free.phi).tolist(),
        "torsion_delta": list(deltas),
        "G_n_over_Y": np.asarray(tor.G_n_over_Y).tolist(),
        "G_s_over_Y": np.asarray(tor.G_s_over_Y).tolist(),
    }, None


def _pre_and_plateau(get, why) -> str:
    """ "0.0575 before buckling, 0.00202 on the plateau", each part "none: <reason>" where
    the run has no value (``get``: the values by key, ``why``: the reasons)."""
    pre, plateau = get("Yeff_pre_over_Y"), get("Yeff_plateau_over_Y")
    first = (
        f"{C.fmt(pre, '.4f')} before buckling"
        if pre is not None
        else f"before buckling none: {why('Yeff_pre_over_Y')}"
    )
    second = (
        f"{C.fmt(plateau, '.5f')} on the plateau"
        if plateau is not None
        else f"plateau none: {why('Yeff_plateau_over_Y')}"
    )
    return f"{first}, {second}"


def _peak_row(peak: dict | None) -> list:
    """The torque-free twist's first peak, where the onset's square-root law ends."""
    if not peak:
        return []
    if peak.get("at_last_state"):
        last = (
            f"rises to {peak['twist_rad']:+.4f} rad by delta = {peak['delta']:.4f}, the last state"
        )
        return [("", last)]
    text = f"peaks at {peak['twist_rad']:+.4f} rad at delta = {peak['delta']:.4f} (fit before it)"
    if peak.get("reverses_at_delta") is not None:
        text += f", then turns back: the sign changes by delta = {peak['reverses_at_delta']:.4f}"
    return [("", text)]


def run_fe(
    opts: dict,
    name,
    out: Path,
    level: str,
    imperfection: float,
    delta_max: float,
    json_out: bool,
    phi_max: float = 0.1,
    experiments: str | None = None,
    domain: str = "wedge",
    seed: str = "odd",
):
    with C.guard("running the nonlinear FE rheometer", opts):
        from ..calibration import cache_dir
        from ..io.report import json_text
        from ..io.rheometer_fe import write
        from ..rheometer import fe as R

        resolved = C.resolve(opts, strict_model=False)
        name = name or resolved.meta.get("name", "part")
        C.check_name(name)
        settings = _fe_settings(
            level, imperfection, opts["delta"], delta_max, phi_max, domain, seed
        )
        chosen = _experiments(experiments)
        with C.progress_bar("nonlinear FE") as update:
            data = R.run(
                resolved.design,
                settings,
                cache=cache_dir() / "rheometer",
                progress=lambda f, stage: update(f),
                experiments=chosen,
            )
        from ..fe.rheometer_settings import TORSION_DELTAS

        for d in TORSION_DELTAS:
            if d >= settings.delta_max:
                data["reasons"][f"torsion@{d:g}"] = (
                    f"a default pre-compression {'at' if d == settings.delta_max else 'beyond'} "
                    f"--delta-max {settings.delta_max:g} (torsions start below the "
                    "compression's end): not run"
                )
        spring, why = _spring(resolved, settings.torsion_deltas)
        data["spring_model"] = spring
        if why:
            data["reasons"]["spring_model"] = why
        files = write(data, Path(out) / name)
        if json_out:
            keep = {k: v for k, v in data.items() if k not in ("torsion_curves",)}
            keep["files"] = [str(f) for f in files]
            C.echo(json_text(keep))
            return
        r = data["reasons"]

        def q(key, spec):
            return (
                C.fmt(data.get(key), spec)
                if data.get(key) is not None
                else ("none: " + r.get(key, "not reached"))
            )

        rows = [
            ("tier", data["tier"]),
            (
                "mesh",
                f"{settings.level}: {data['mesh']['elements']} elements, "
                f"{data['mesh']['unknowns']} unknowns ({data['mesh']['domain']})",
            ),
            (
                "imperfection",
                f"{settings.imperfection:g} x the thinnest hinge "
                f"({data['imperfection']['amplitude_mm']:.4f} mm) of "
                + {"odd": "the odd twist mode", "even": "the even twist mode"}.get(
                    settings.seed, "the odd and even twist modes"
                ),
            ),
            (
                "Y_eff / Y",
                _pre_and_plateau(data.get, lambda k: r.get(k, "not reached")),
            ),
            (
                "delta_b",
                f"{C.fmt(data['delta_b'], '.4f')} (twist fit; {_linear(data)})"
                if data.get("delta_b") is not None
                else f"{q('delta_b', '')}; {_linear(data)}",
            ),
            (
                "twist",
                f"phi = {C.fmt(data['twist_coefficient'], '.3f')} sqrt(delta - delta_b)"
                if data.get("twist_coefficient") is not None
                else "none: no onset (see delta_b)"
                if r.get("twist_coefficient") == r.get("delta_b")
                else q("twist_coefficient", ""),
            ),
            *_peak_row(data.get("twist_peak")),
            (
                "delta_c",
                q("delta_c_contact", ".4f")
                + (
                    f" (pore walls meet, {data['delta_c_from']})"
                    if data.get("delta_c_from")
                    else ""
                ),
            ),
            ("compression", "torque-free: " + data["compression"]["stopped"]),
            ("", "clamped: " + data["compression_clamped"]["stopped"]),
        ]
        cs = data["compression_clamped"].get("summary")
        if cs is not None:

            def qc(key, spec):
                v = cs.get(key)
                return C.fmt(v, spec) if v is not None else "none: " + cs["reasons"].get(key, "")

            rows.append(
                (
                    "clamped",
                    "Y_eff/Y "
                    + _pre_and_plateau(cs.get, lambda k: cs["reasons"].get(k, ""))
                    + f"; delta_b {qc('delta_b', '.4f')} (the rings' rotation; linear FE even "
                    f"family {data['delta_b_linear_even']:.4f})",
                )
            )
        if "compression_clamped" in r:
            rows.append(("clamped", "warning: " + r["compression_clamped"]))
        for t in data["torsion"]:
            rows.append(
                (
                    f"G at {t['delta']:g}",
                    f"G_n/Y {t['G_n_over_Y']:+.3g}, G_s/Y {t['G_s_over_Y']:+.3g}",
                )
            )
        for k, v in r.items():
            if k.startswith("torsion@"):
                rows.append((k, "none: " + v))
        sv = data["solver"]
        rows.append(
            (
                "solver",
                f"{sv['steps']} steps, {sv['newton_iterations']} Newton "
                f"iterations, {len(sv['failures'])} events (cut steps, "
                "stability) in the CSVs",
            )
        )
        rows.append(("time", f"{data['seconds']:.1f} s" + (" (cached)" if data["cached"] else "")))
        rows += [("wrote", str(f)) for f in files]
        C.echo(C.table(rows))


def _linear(data: dict) -> str:
    """The linear onsets beside the twist's: the clamped tier's, and the torque-free
    problem's own where the run found it."""
    free = data.get("delta_b_linear_torque_free")
    own = "" if free is None else f", torque-free {free:.4f}"
    return f"linear FE {data['delta_b_linear']:.4f}{own}"
