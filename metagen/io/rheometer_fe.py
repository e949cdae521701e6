"""The nonlinear FE rheometer's files: a CSV and a PNG per experiment, the FE curves drawn
over the spring model's (``fe_compression``, ``fe_compression_clamped``, ``fe_torsion``), and
the whole result as ``fe_rheometer.json``. Everything is rendered before anything is
written."""

from __future__ import annotations

import hashlib
import io
import json
import math
from pathlib import Path

import numpy as np

from .atomic import ensure_dir, write_all
from .report import csv_bytes, json_text

_STEP_KEYS = ("iterations", "residual", "negative_eigenvalues")


def _rows(curve: dict, extra: dict | None = None) -> list[dict]:
    n = len(curve["delta"])
    rows = []
    for i in range(n):
        r = {
            k: curve[k][i] for k in ("delta", "stress_over_Y", "twist_rad", "gap_mm") if k in curve
        }
        if "phi_rad" in curve:
            r["phi_rad"] = curve["phi_rad"][i]
            r["force_N"] = curve["force_N"][i]
            r["torque_N_mm"] = curve["torque_N_mm"][i]
        for j, v in enumerate(curve["ring_rotation_rad"][i]):
            r[f"ring{j}_rotation_rad"] = v
        r["converged"] = True
        for k in _STEP_KEYS:
            r[k] = curve[k][i]
        if extra:
            r.update(extra)
        rows.append(r)
    return rows


def _events(data: dict, experiment: str) -> list[dict]:
    return [
        {
            "delta" if "torsion" not in experiment else "phi_rad": f["control"],
            "converged": f["converged"],
            "iterations": f["iterations"],
            "residual": f["residual"],
            "negative_eigenvalues": f["negative_eigenvalues"],
            "event": f["note"],
        }
        for f in data["solver"]["failures"]
        if f["experiment"] == experiment
    ]


def tables(data: dict) -> dict[str, list[dict]]:
    comp = _rows(data["compression"]) + _events(data, "compression")
    clamped = _rows(data["compression_clamped"]) + _events(data, "compression_clamped")
    tors = []
    for key, curve in data["torsion_curves"].items():
        m = next(t for t in data["torsion"] if f"{t['delta']:g}" == key)
        tors += _rows(curve, {"G_n_over_Y": m["G_n_over_Y"], "G_s_over_Y": m["G_s_over_Y"]})
        tors += _events(data, f"torsion@{key}")
    # an experiment not run still gets its file, saying so (never an old file left beside)
    if not comp:
        comp = [{"event": data["compression"]["stopped"]}]
    if not clamped:
        clamped = [{"event": data["compression_clamped"]["stopped"]}]
    if not tors:
        why = "; ".join(f"{k}: {v}" for k, v in data["reasons"].items() if k.startswith("torsion@"))
        tors = [{"event": "no torsion run" + (f" ({why})" if why else "")}]
    return {"fe_compression": comp, "fe_compression_clamped": clamped, "fe_torsion": tors}


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


SPREAD = 20.0  # magnitudes spanning more than this get a symmetric log axis


def _spread_scale(ax, values, label: str) -> str:
    """A symmetric log scale where the values' magnitudes span more than SPREAD: G_n before
    the onset is 40-400x its values past it, which a linear axis draws flat on zero, and
    its sign there is the result. Returns the axis label (saying so)."""
    v = np.abs([float(x) for x in values if x is not None and np.isfinite(x) and x != 0.0])
    if v.size < 2 or v.max() <= SPREAD * v.min():
        return label
    lin = 10.0 ** math.floor(math.log10(float(v.min())))  # a decade: its ticks stay apart
    ax.set_yscale("symlog", linthresh=lin, linscale=1.0)
    return f"{label}\n(symmetric log: linear within +-{lin:.0e})"


def charts(data: dict) -> dict[str, bytes]:
    # the object API, not pyplot: no global backend switched under a caller (a notebook
    # keeps its own), and no figure manager to close
    from matplotlib.figure import Figure

    sp = data.get("spring_model")
    out = {}
    c, cc = data["compression"], data["compression_clamped"]
    fig = Figure(figsize=(10, 4))
    ax = fig.subplots(1, 2)
    ax[0].plot(c["delta"], c["stress_over_Y"], "o-", ms=3, label="FE, plates free to turn")
    ax[0].plot(cc["delta"], cc["stress_over_Y"], "s-", ms=2, label="FE, plates clamped")
    ax[1].plot(c["delta"], np.abs(c["twist_rad"]), "o-", ms=3, label="FE |twist|")
    if sp:
        ax[0].plot(sp["delta"], sp["stress_over_Y"], "k--", label="spring model")
        ax[1].plot(sp["delta"], np.abs(sp["twist_rad"]), "k--", label="spring model")
    for a, yl in zip(ax, ("sigma / Y", "top's twist phi (rad)"), strict=True):
        a.set_xlabel("delta")
        a.set_ylabel(yl)
        if data.get("delta_c_contact"):
            a.axvline(data["delta_c_contact"], color="r", lw=0.8, label="FE delta_c")
        a.legend(fontsize=8)
    fig.suptitle(
        f"compression ({data['mesh']['level']} mesh); torque-free: {c['stopped']}; "
        f"clamped: {cc['stopped']}",
        fontsize=9,
    )
    fig.tight_layout()
    out["fe_compression"] = _png(fig)
    fig = Figure(figsize=(5, 4))
    ax = fig.subplots()
    rings = cc["ring_rotation_rad"]
    for j in range(len(rings[0]) if rings else 0):
        ax.plot(cc["delta"], [r[j] for r in rings], label=f"ring {j}")
    ax.set_xlabel("delta")
    ax.set_ylabel("ring rotation (rad)")
    if rings:
        ax.legend(fontsize=8)
        ax.set_title("clamped compression: the rings turn", fontsize=9)
    else:  # the clamped compression was not asked for
        ax.set_title(f"clamped compression: {cc['stopped']}", fontsize=9)
    fig.tight_layout()
    out["fe_compression_clamped"] = _png(fig)
    fig = Figure(figsize=(10, 4))
    ax = fig.subplots(1, 2)
    t = data["torsion"]
    d = [x["delta"] for x in t]
    ax[0].plot(d, [x["G_n_over_Y"] for x in t], "o-", label="FE")
    ax[1].plot(d, [x["G_s_over_Y"] for x in t], "o-", label="FE")
    if sp:
        ax[0].plot(sp["torsion_delta"], sp["G_n_over_Y"], "k--", marker="x", label="spring model")
        ax[1].plot(sp["torsion_delta"], sp["G_s_over_Y"], "k--", marker="x", label="spring model")
    gn = [x["G_n_over_Y"] for x in t] + (list(sp["G_n_over_Y"]) if sp else [])
    for a, yl in zip(ax, (_spread_scale(ax[0], gn, "G_n / Y"), "G_s / Y"), strict=True):
        a.axhline(0, color="0.7", lw=0.6)
        a.set_xlabel("pre-compression delta")
        a.set_ylabel(yl)
        a.legend(fontsize=8)
    fig.suptitle("torsion at a fixed gap, from the clamped pre-compression", fontsize=9)
    fig.tight_layout()
    out["fe_torsion"] = _png(fig)
    return out


_CHART_INPUTS = ("compression", "compression_clamped", "torsion", "spring_model", "delta_c_contact")


def _sha(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()


def chart_digest(data: dict) -> str:
    """What the charts are drawn from, by which code (this module's source) and which
    matplotlib: equal digests, equal PNGs (the charts carry no date; tests/test_pictures.py)."""
    from importlib.metadata import version

    inputs = {k: data.get(k) for k in _CHART_INPUTS}
    code = _sha(Path(__file__).read_bytes())
    inputs.update(level=data["mesh"]["level"], code=code, mpl=version("matplotlib"))
    return _sha(json.dumps(inputs, sort_keys=True, default=float).encode())


def _drawn_before(folder: Path, digest: str) -> dict[str, bytes] | None:
    """The PNGs in ``folder`` where its fe_rheometer.json says they were drawn from the same
    inputs and each file is still the one it wrote (its sha256), else None."""
    try:
        old = json.loads((folder / "fe_rheometer.json").read_text()).get("charts") or {}
        if old.get("digest") != digest:
            return None
        pngs = {n: (folder / f"{n}.png").read_bytes() for n in old["sha256"]}
    except (OSError, ValueError, KeyError, AttributeError, TypeError):
        return None
    return pngs if all(_sha(b) == old["sha256"][n] for n, b in pngs.items()) else None


def write(data: dict, folder: Path) -> list[Path]:
    """The CSVs, PNGs and fe_rheometer.json of ``data`` into ``folder``. A repeat of the same
    run keeps the charts already drawn there (checked by digest and checksum; drawing them is
    most of a cached repeat's time) and rewrites the rest."""
    folder = ensure_dir(folder)
    rows = tables(data)
    digest = chart_digest(data)
    pngs = _drawn_before(folder, digest) or charts(data)
    data["charts"] = {"digest": digest, "sha256": {n: _sha(b) for n, b in pngs.items()}}
    blobs = {}
    for name, r in rows.items():
        blobs[folder / f"{name}.csv"] = csv_bytes(r)
        blobs[folder / f"{name}.png"] = pngs[name]
    blobs[folder / "fe_rheometer.json"] = json_text(data, indent=1).encode()
    return write_all(blobs)
