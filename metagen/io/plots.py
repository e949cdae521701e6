"""Charts of the virtual experiments as PNG bytes (matplotlib, Agg; imported lazily)."""

from __future__ import annotations

import io

import numpy as np


def _fig(rows: int, cols: int, w: float = 5.2, h: float = 3.6, right: float = 0.97):
    from matplotlib.figure import Figure

    # fixed margins: a constrained layout costs ~0.3 s a figure, more than the drawing
    fig = Figure(figsize=(w * cols, h * rows), dpi=110)
    fig.subplots_adjust(
        left=0.09 if cols == 1 else 0.07,
        right=right,
        bottom=0.12 / rows,
        top=1 - 0.08 / rows,
        wspace=0.25,
        hspace=0.38,
    )
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()


def _onsets(ax, db, dc):
    for x, c, lab in ((db, "tab:blue", r"$\delta_b$"), (dc, "tab:red", r"$\delta_c$")):
        ax.axvline(x, color=c, ls="--", lw=0.9, label=f"{lab} = {x:.4f}")


def compression_png(data: dict) -> bytes:
    """Fig. 2d, 2e: sigma / Y and phi against delta."""
    fig, ax = _fig(1, 2)
    d = data["delta"]
    ax[0, 0].plot(d, data["sigma_free"], "--", label="torsion-free")
    ax[0, 0].plot(d, data["sigma_clamped"], "-", lw=1, label="clamped")
    ax[0, 0].set(
        xlabel=r"compression $\delta$", ylabel=r"$\sigma / Y$", title="compression (cf. Fig. 2d)"
    )
    _onsets(ax[0, 0], data["delta_b"], data["delta_c"])
    ax[0, 0].legend(fontsize=8)
    ax[0, 1].plot(d, np.abs(data["phi_free"]), "k-", lw=1.2, label=r"model $|\phi|$")
    sel = (d > data["delta_b"]) & (d < data["delta_c"])
    A = data["A"]
    ax[0, 1].plot(
        d[sel],
        A * np.sqrt(d[sel] - data["delta_b"]),
        "b:",
        label=rf"fit $|\phi| = {A:.2f}\sqrt{{\delta-\delta_b}}$",
    )
    ax[0, 1].plot(
        d[sel],
        data["A_formula"] * np.sqrt(d[sel] - data["delta_b"]),
        "c--",
        lw=0.8,
        label=rf"analytic $(h_0/R)\sqrt{{2}} = {data['A_formula']:.2f}$",
    )
    _onsets(ax[0, 1], data["delta_b"], data["delta_c"])
    ax[0, 1].set(
        xlabel=r"compression $\delta$",
        ylabel=r"torsion $|\phi|$ (rad)",
        title="torsion-free twist (cf. Fig. 2e)",
    )
    ax[0, 1].legend(fontsize=8)
    return _png(fig)


def fixed_gap_png(data: dict) -> bytes:
    """Fig. 3c-f: F + F_n and F_s against phi; G_n / Y and G_s / Y against delta."""
    from matplotlib import colormaps

    fig, ax = _fig(2, 2)
    cmap = colormaps["viridis"]
    sel = data["curves"]
    for j, i in enumerate(sel):
        c = cmap(j / max(1, len(sel) - 1))
        lab = rf"$\delta$ = {data['delta'][i]:.3f}"
        ax[0, 0].plot(data["phi"], data["F"][:, i], color=c, label=lab)
        ax[0, 1].plot(data["phi"], data["Fs"][:, i], color=c, label=lab)
    ax[0, 0].set(xlabel=r"$\phi$ (rad)", ylabel=r"$F + F_n$ (N)", title="fixed gap (cf. Fig. 3c)")
    ax[0, 1].set(xlabel=r"$\phi$ (rad)", ylabel=r"$F_s$ (N)", title="fixed gap (cf. Fig. 3d)")
    ax[0, 0].legend(fontsize=6, ncol=2)
    d = data["delta"]
    ax[1, 0].plot(d, data["G_n"], "k.-", ms=3, label=r"fit, $\phi$ < 0.2 rad")
    ax[1, 0].plot(d, data["G_n_limit"], "r-", lw=2, alpha=0.5, label=r"exact $\phi \to 0$")
    if data.get("G_n_load") is not None:
        ax[1, 0].plot(data["delta_load"], data["G_n_load"], "g^", ms=4, label="fixed load")
    ax[1, 0].axhline(0, color="0.6", lw=0.6)
    _onsets(ax[1, 0], data["delta_b"], data["delta_c"])
    ax[1, 0].set(
        xlabel=r"pre-compression $\delta$",
        ylabel=r"$G_n / Y$",
        title="Poynting modulus (cf. Fig. 3e)",
    )
    ax[1, 0].legend(fontsize=7)
    ax[1, 1].plot(d, data["G_s"], "k.-", ms=3, label="fit")
    ax[1, 1].plot(d, data["G_s_limit"], "r-", lw=2, alpha=0.5, label=r"exact $\phi \to 0$")
    if data.get("G_s_load") is not None:
        ax[1, 1].plot(data["delta_load"], data["G_s_load"], "g^", ms=4, label="fixed load")
    _onsets(ax[1, 1], data["delta_b"], data["delta_c"])
    ax[1, 1].set(
        xlabel=r"pre-compression $\delta$", ylabel=r"$G_s / Y$", title="shear modulus (cf. Fig. 3f)"
    )
    ax[1, 1].legend(fontsize=7)
    return _png(fig)


def fixed_load_png(data: dict) -> bytes:
    """Fig. 3a, b: axial strain and F_s against phi under fixed loads."""
    from matplotlib import colormaps

    fig, ax = _fig(1, 2)
    cmap = colormaps["plasma"]
    n = len(data["force"])
    for i, f in enumerate(data["force"]):
        c = cmap(i / max(1, n - 1))
        ax[0, 0].plot(data["phi"], data["strain"][:, i], color=c, label=f"F = {f:.2f} N")
        ax[0, 1].plot(data["phi"], data["Fs"][:, i], color=c)
    ax[0, 0].set(
        xlabel=r"$\phi$ (rad)",
        ylabel=r"axial strain $\delta + \delta_n$",
        title="fixed load (cf. Fig. 3a)",
    )
    ax[0, 1].set(xlabel=r"$\phi$ (rad)", ylabel=r"$F_s$ (N)", title="fixed load (cf. Fig. 3b)")
    ax[0, 0].legend(fontsize=6, ncol=2)
    return _png(fig)


def large_torsion_png(data: dict) -> bytes:
    """Fig. 4c, 4e: forces and moduli over a full +- torsion cycle."""
    fig, ax = _fig(2, 1, w=9.0, h=3.4, right=0.91)
    phi = data["phi"]
    n = len(phi)
    q = n // 4
    seg = [
        (slice(0, q + 1), "loading +"),
        (slice(q, 2 * q + 1), "unloading +"),
        (slice(2 * q, 3 * q + 1), "loading -"),
        (slice(3 * q, n), "unloading -"),
    ]
    a, b = ax[0, 0], ax[0, 0].twinx()
    for s, lab in seg:
        ls = "-" if "loading" in lab and "un" not in lab else ":"
        a.plot(phi[s], data["F"][s], "k", ls=ls, lw=1)
        b.plot(phi[s], data["Fs"][s], "tab:orange", ls=ls, lw=1)
    sn = np.flatnonzero(data["snapped"])
    fl = np.flatnonzero(data["flipped"])
    a.plot(phi[fl], data["F"][fl], "bo", ms=4, mfc="none", label="a beam passes the vertical")
    a.plot(phi[sn], data["F"][sn], "rv", ms=5, label="stability lost")
    a.set(
        xlabel=r"$\phi$ (rad)",
        ylabel=r"$F + F_n$ (N, black)",
        title=rf"large torsion at $\delta$ = {data['delta']:.2f} (cf. Fig. 4c); "
        "solid loading, dotted unloading",
    )
    b.set_ylabel(r"$F_s$ (N, orange)")
    a.legend(fontsize=8, loc="upper left")
    a2, b2 = ax[1, 0], ax[1, 0].twinx()
    ok = ~data["snapped"] & ~np.roll(data["snapped"], 1) & ~np.roll(data["snapped"], -1)
    a2.plot(phi[ok], data["G_n"][ok], "k.", ms=2)
    b2.plot(phi[ok], data["G_s"][ok], ".", color="tab:orange", ms=2)
    a2.axhline(0, color="0.6", lw=0.6)
    a2.set(
        xlabel=r"$\phi$ (rad)",
        ylabel=r"$G_n / Y$ (black)",
        title="moduli from the derivatives (cf. Fig. 4e; points beside losses of stability "
        "omitted)",
    )
    b2.set_ylabel(r"$G_s / Y$ (orange)")
    return _png(fig)


def geometry_tradeoff_png(points: list[dict], resolution_mm: float, default_tol: float) -> bytes:
    """Build time against accuracy (log-log), one curve per strategy and part size."""
    fig, ax = _fig(1, 2, w=5.6, h=4.2)
    marks = {"symmetric": "o-", "batch": "s--", "naive": "^:"}
    for metric, a, label in (
        ("max_deviation_mm", ax[0, 0], "largest deviation from the exact surface (mm)"),
        ("ligament_error_mm", ax[0, 1], "thinnest-ligament error (mm)"),
    ):
        keys = sorted({(r["strategy"], r["layers"]) for r in points if r.get("ok")})
        for strat, layers in keys:
            rows = [
                r
                for r in points
                if r.get("ok") and r["strategy"] == strat and r["layers"] == layers
            ]
            rows.sort(key=lambda r: r["tolerance_mm"])
            x = [max(r[metric], 1e-6) for r in rows]
            y = [r["seconds"] * 1e3 for r in rows]
            style = (
                marks.get(strat, "o-")
                if metric == "max_deviation_mm"
                else marks.get(strat, "o-")[0]
            )  # the ligament error is not monotonic: points only
            a.plot(x, y, style, ms=4, label=f"{strat}, {layers} layers")
            for r, xx, yy in zip(rows, x, y, strict=True):
                if r["tolerance_mm"] == default_tol and strat == "symmetric":
                    a.plot(xx, yy, "r*", ms=14, zorder=5)
        a.axvline(resolution_mm, color="k", lw=1, ls="--")
        a.text(
            resolution_mm,
            a.get_ylim()[1] if False else 0.95,
            " print resolution 0.1 mm",
            transform=a.get_xaxis_transform(),
            fontsize=7,
            va="top",
        )
        a.set(xscale="log", yscale="log", xlabel=label, ylabel="build time (ms, median)")
        a.grid(True, which="both", alpha=0.3)
    ax[0, 0].set_title(f"geometry: time against error (red star: default {default_tol:g} mm)")
    ax[0, 1].set_title("the thinnest ligament as the mesh has it")
    ax[0, 0].legend(fontsize=7)
    return _png(fig)


def model_pareto_png(res: dict) -> bytes:
    """Seconds per solve against force error, per method, with the formulas' tier."""
    fig, ax = _fig(1, 2, w=5.6, h=4.2)
    a = ax[0, 0]
    for r in res["methods"]:
        x = max(r["max_force_rel_error"], 1e-16)
        a.plot(
            x,
            r["seconds_per_solve"],
            "o",
            ms=8,
            label=f"{r['name']} ({r['success_rate']:.0%} within 1e-6)",
        )
    a.axvline(1e-6, color="k", ls="--", lw=1)
    a.set(
        xscale="log",
        yscale="log",
        xlabel="largest force error over the sweep (relative; 1e-16 = the reference)",
        ylabel="seconds per solve",
        title="fixed-gap G_n/G_s sweep, every method",
    )
    a.legend(fontsize=7, loc="center left")
    a.grid(True, which="both", alpha=0.3)
    b = ax[0, 1]
    for f in res["formulas"]:
        b.plot(max(f["abs_error"], 1e-16), f["seconds"], "s", ms=8, label=f["name"])
    b.set(
        xscale="log",
        yscale="log",
        xlabel="absolute error against the model's exact value (1e-16 = exact)",
        ylabel="seconds per evaluation",
        title="the analytic tier",
    )
    b.legend(fontsize=7, loc="upper right")
    b.grid(True, which="both", alpha=0.3)
    return _png(fig)
