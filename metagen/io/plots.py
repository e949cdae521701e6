"""Charts of the virtual experiments as PNG bytes (matplotlib, Agg; imported lazily)."""

from __future__ import annotations

import io

import numpy as np


def _fig(rows: int, cols: int, w: float = 5.2, h: float = 3.6):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w * cols, h * rows), dpi=110, layout="constrained")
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
    fig, ax = _fig(2, 1, w=9.0, h=3.4)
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
    a.plot(phi[sn], data["F"][sn], "rv", ms=5, label="snap")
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
        title="moduli from the derivatives (cf. Fig. 4e; points next to snaps omitted)",
    )
    b2.set_ylabel(r"$G_s / Y$ (orange)")
    return _png(fig)
