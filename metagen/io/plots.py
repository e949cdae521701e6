"""Charts of the virtual experiments as PNG bytes (matplotlib, Agg; imported lazily).

Every chart is laid out with fixed margins in inches (a constrained layout costs ~0.3 s a
figure, more than the drawing), keeps its legends outside the axes, off the data, names what
it draws (coinciding curves say so; curves that would lie flat along zero get an enlarged
panel of their own), and copes with missing values: a design that never buckles has NaN
onsets, and the charts say "no buckling" in the title instead of drawing them. PNGs carry no
date or version, so identical data give identical bytes.
"""

from __future__ import annotations

import io
import math

import numpy as np

DPI = 110
STYLE = {
    "font.size": 10,
    "axes.titlesize": 10.5,
    "axes.labelsize": 10,
    "legend.fontsize": 9,
    "legend.title_fontsize": 9,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.6,
    "lines.linewidth": 1.4,
    "legend.framealpha": 0.92,
}
STYLES = ("-", "--", "-.", ":")  # cycled with the colours, so coinciding curves stay apart
ZOOM = 0.1  # curves below this fraction of the largest get a panel of their own


def _finite(x) -> bool:
    try:
        return x is not None and math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def _figure(width: float, height: float, *, left=0.8, right=0.25, bottom=0.6, top=0.45):
    """A Figure ``width`` x ``height`` inches and a GridSpec inside margins given in
    inches (``gs(rows, cols, wspace=, hspace=)``)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI)

    def gs(rows, cols, wspace=0.3, hspace=0.45, **kw):
        return fig.add_gridspec(
            rows,
            cols,
            left=left / width,
            right=1 - right / width,
            bottom=bottom / height,
            top=1 - top / height,
            wspace=wspace,
            hspace=hspace,
            **kw,
        )

    return fig, gs


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()


def _draw(fn, *args) -> bytes:
    from matplotlib import rc_context

    with rc_context(STYLE):
        return _png(fn(*args))


def _legend(ax, *, outside: bool = False, into=None, **kw):
    """A legend of what ``ax`` labelled, if anything (drawn on ``into``, default ``ax``;
    outside: to its right)."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    if outside:
        kw = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0), "borderaxespad": 0.0, **kw}
    return (into or ax).legend(handles, labels, **kw)


def _onsets(ax, db, dc, *, label=True) -> str:
    """Dashed lines at the onsets of buckling and self-contact, named at the top of the
    axes. Returns what the design lacks (NaN onsets), e.g. "no buckling", for the title."""
    missing = []
    for x, c, sym, what in (
        (db, "tab:blue", r"\delta_b", "buckling"),
        (dc, "tab:red", r"\delta_c", "self-contact"),
    ):
        if not _finite(x):
            missing.append(what)
            continue
        ax.axvline(x, color=c, ls="--", lw=1.0, label=rf"${sym}$ = {x:.4f}" if label else None)
        ax.text(
            x,
            0.99,
            rf" ${sym}$",
            color=c,
            transform=ax.get_xaxis_transform(),
            ha="left",
            va="top",
            fontsize=10,
        )
    return "no " + " or ".join(missing) if missing else ""


def _title(ax, title: str, note: str = ""):
    ax.set_title(f"{title}; {note}" if note else title)


def _colors(cmap_name: str, n: int, stop: float = 0.85):
    """``n`` colours from a colormap, stopping short of its pale end."""
    from matplotlib import colormaps

    cmap = colormaps[cmap_name]
    return [cmap(stop * j / max(1, n - 1)) for j in range(n)]


def _small_curves(y: np.ndarray) -> list[int]:
    """Columns of ``y`` whose largest |value| is under ZOOM x the largest of all (they
    would lie flat along zero at full scale); [] if none or if all are."""
    with np.errstate(invalid="ignore"):
        peak = np.array([np.nanmax(np.abs(c)) if np.isfinite(c).any() else np.nan for c in y.T])
    ok = np.isfinite(peak)
    if not ok.any():
        return []
    top = peak[ok].max()
    small = [i for i in range(len(peak)) if ok[i] and peak[i] < ZOOM * top]
    return small if 0 < len(small) < ok.sum() else []


def _zoom_band(ax, ymax):
    """Shade the band |y| < ymax that the next panel enlarges."""
    ax.axhspan(-ymax, ymax, color="0.5", alpha=0.2, lw=0, zorder=0)


def _zoom_panel(full, zoom, curves, title: str):
    """Shade on ``full`` the band the small ``curves`` lie in, drawn enlarged on ``zoom``."""
    _zoom_band(full, 1.08 * np.nanmax(np.abs(curves)))
    zoom.set(xlabel=r"$\phi$ (rad)", ylabel=r"$F_s$ (N)", title=f"{title} (grey band, enlarged)")


def _align_zeros(a, b):
    """Set the limits of the twin axes ``a`` and ``b`` so that their zeros are level."""
    lims = []
    for ax in (a, b):
        lo, hi = ax.get_ylim()
        lo, hi = min(lo, 0.0), max(hi, 0.0)
        if hi - lo <= 0:
            lo, hi = -1.0, 1.0
        lims.append((lo, hi))
    f = max(-lo / (hi - lo) for lo, hi in lims)  # the zero's height, as a fraction
    f = min(max(f, 0.0), 0.95)
    for ax, (lo, hi) in zip((a, b), lims, strict=True):
        span = max(-lo / f if f > 0 else 0.0, hi / (1 - f))
        ax.set_ylim(-f * span, (1 - f) * span)


def _plain(x, _pos=None) -> str:
    """A log-axis label: plain decimals where short, else m x 10^k."""
    if x <= 0 or not math.isfinite(x):
        return ""
    if 1e-3 <= x < 1e5:
        return f"{x:g}"
    k = math.floor(math.log10(x) + 1e-9)
    m = x / 10**k
    return rf"$10^{{{k}}}$" if abs(m - 1) < 1e-6 else rf"${m:g}\times10^{{{k}}}$"


def _log_ticks(ax):
    """Readable log axes: over a short range, majors at 1, 2, 5 x 10^k (and 3, 7 under
    about a decade) with plain labels; over a long one, every other decade; never a label on
    a minor tick (they ran together)."""
    from matplotlib import ticker

    for axis, lim in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
        if axis.get_scale() != "log":
            continue
        lo, hi = sorted(lim)
        span = math.log10(hi / lo) if lo > 0 else math.inf
        if span <= 2.5:
            subs = (1.0, 2.0, 3.0, 5.0, 7.0) if span <= 1.2 else (1.0, 2.0, 5.0)
            axis.set_major_locator(ticker.LogLocator(10, subs=subs))
            axis.set_major_formatter(ticker.FuncFormatter(_plain))
        elif span > 8:  # every other decade, the even ones (1e-16 included)
            axis.set_major_locator(ticker.LogLocator(100.0))
            axis.set_major_formatter(ticker.LogFormatterSciNotation(10.0))
        axis.set_minor_formatter(ticker.NullFormatter())


# --- the virtual experiments ------------------------------------------------------------


def compression_png(data: dict) -> bytes:
    """Fig. 2d, 2e: sigma / Y and phi against delta."""
    return _draw(_compression, data)


def _compression(data):
    fig, gs = _figure(11.0, 4.7, right=0.3, bottom=1.3)
    g = gs(1, 2, wspace=0.25)
    a, b = fig.add_subplot(g[0, 0]), fig.add_subplot(g[0, 1])
    d = np.asarray(data["delta"], float)
    sf, sc = np.asarray(data["sigma_free"], float), np.asarray(data["sigma_clamped"], float)
    with np.errstate(invalid="ignore"):
        diff = np.nanmax(np.abs(sf - sc)) if np.isfinite(sf - sc).any() else np.nan
        scale = np.nanmax(np.abs(sc)) if np.isfinite(sc).any() else np.nan
    same = _finite(diff) and _finite(scale) and diff <= 1e-9 * max(scale, 1e-300)
    a.plot(d, sf, "-", color="tab:blue", lw=3.2, alpha=0.45, label="torsion-free")
    a.plot(
        d,
        sc,
        "--",
        color="tab:orange",
        lw=1.4,
        label="clamped" + (" (coincides with torsion-free)" if same else ""),
    )
    note = _onsets(a, data["delta_b"], data["delta_c"])
    a.set(xlabel=r"compression $\delta$", ylabel=r"$\sigma / Y$")
    _title(a, "compression (cf. Fig. 2d)", note)
    below = {"loc": "upper center", "bbox_to_anchor": (0.5, -0.16), "ncol": 2}
    _legend(a, **below)
    b.plot(d, np.abs(np.asarray(data["phi_free"], float)), "k-", lw=1.4, label=r"model $|\phi|$")
    db, A = data["delta_b"], data["A"]
    if _finite(db):
        dc = data["delta_c"] if _finite(data["delta_c"]) else np.inf
        sel = (d > db) & (d < dc)
        root = np.sqrt(np.clip(d[sel] - db, 0.0, None))
        if _finite(A) and sel.any():
            b.plot(
                d[sel],
                A * root,
                ":",
                color="tab:blue",
                lw=2.2,
                label=rf"fit $|\phi| = {A:.2f}\sqrt{{\delta-\delta_b}}$",
            )
        Af = data.get("A_formula")
        if _finite(Af) and sel.any():
            b.plot(
                d[sel],
                Af * root,
                "--",
                color="tab:green",
                lw=1.2,
                label=rf"analytic $(h_0/R)\sqrt{{2}} = {Af:.2f}$",
            )
    else:
        b.plot([], [], ls="", label="no buckling: no twist to fit")
    note = _onsets(b, data["delta_b"], data["delta_c"], label=False)
    b.set(xlabel=r"compression $\delta$", ylabel=r"torsion $|\phi|$ (rad)")
    _title(b, "torsion-free twist (cf. Fig. 2e)", note)
    _legend(b, **below)
    return fig


def fixed_gap_png(data: dict) -> bytes:
    """Fig. 3c-f: F + F_n and F_s against phi; G_n / Y and G_s / Y against delta."""
    return _draw(_fixed_gap, data)


def _fixed_gap(data):
    sel = list(data["curves"])
    phi = np.asarray(data["phi"], float)
    F, Fs = np.asarray(data["F"], float)[:, sel], np.asarray(data["Fs"], float)[:, sel]
    small = _small_curves(Fs)
    top_n = 3 if small else 2
    fig, gs = _figure(13.0, 7.8, right=2.35, top=0.4, bottom=0.6)
    g = gs(2, 6, wspace=0.8, hspace=0.42)
    step = 6 // top_n
    top = [fig.add_subplot(g[0, k * step : (k + 1) * step]) for k in range(top_n)]
    gn_ax, gs_ax = fig.add_subplot(g[1, 0:3]), fig.add_subplot(g[1, 3:6])
    colors = _colors("viridis", len(sel))
    for j, i in enumerate(sel):
        style = {"color": colors[j], "ls": STYLES[j % len(STYLES)]}
        lab = rf"$\delta$ = {data['delta'][i]:.3f}"
        top[0].plot(phi, F[:, j], label=lab, **style)
        top[1].plot(phi, Fs[:, j], **style)
        if small and j in small:
            top[2].plot(phi, Fs[:, j], **style)
    top[0].set(xlabel=r"$\phi$ (rad)", ylabel=r"$F + F_n$ (N)", title="fixed gap (cf. Fig. 3c)")
    top[1].set(xlabel=r"$\phi$ (rad)", ylabel=r"$F_s$ (N)", title="fixed gap (cf. Fig. 3d)")
    if small:
        _zoom_panel(top[1], top[2], Fs[:, small], rf"$F_s$, the {len(small)} smallest")
    _legend(top[0], outside=True, title="pre-compression", into=top[-1])
    d = np.asarray(data["delta"], float)
    for ax, key, name, title in (
        (gn_ax, "G_n", r"$G_n / Y$", "Poynting modulus (cf. Fig. 3e)"),
        (gs_ax, "G_s", r"$G_s / Y$", "shear modulus (cf. Fig. 3f)"),
    ):
        ax.plot(d, data[key], "k.-", ms=4, lw=1.2, label=r"fit, $\phi$ < 0.2 rad")
        lim = np.asarray(data[f"{key}_limit"], float)
        if np.isfinite(lim).any():
            ax.plot(
                d,
                lim,
                "-o",
                color="red",
                lw=2.2,
                ms=6,
                mfc="none",
                mew=1.6,
                zorder=4,
                label=r"exact $\phi \to 0$ (pre-buckling)",
            )
        if data.get(f"{key}_load") is not None:
            ax.plot(
                data["delta_load"], data[f"{key}_load"], "^", color="tab:green", ms=6,
                label="fixed load",
            )  # fmt: skip
        ax.axhline(0, color="0.5", lw=0.7)
        note = _onsets(ax, data["delta_b"], data["delta_c"], label=ax is gs_ax)
        ax.set(xlabel=r"pre-compression $\delta$", ylabel=name)
        _title(ax, title, note)
    _legend(gs_ax, outside=True)
    return fig


def fixed_load_png(data: dict) -> bytes:
    """Fig. 3a, b: axial strain and F_s against phi under fixed loads."""
    return _draw(_fixed_load, data)


def _fixed_load(data):
    force = np.asarray(data["force"], float)
    phi = np.asarray(data["phi"], float)
    strain, Fs = np.asarray(data["strain"], float), np.asarray(data["Fs"], float)
    small = _small_curves(Fs)
    n_ax = 3 if small else 2
    fig, gs = _figure(4.3 * n_ax + 1.7, 4.1, right=1.75)
    g = gs(1, n_ax, wspace=0.32)
    ax = [fig.add_subplot(g[0, k]) for k in range(n_ax)]
    colors = _colors("plasma", len(force))
    for i, f in enumerate(force):
        style = {"color": colors[i], "ls": STYLES[i % len(STYLES)]}
        ax[0].plot(phi, strain[:, i], label=f"F = {f:.2f} N", **style)
        ax[1].plot(phi, Fs[:, i], **style)
        if small and i in small:
            ax[2].plot(phi, Fs[:, i], **style)
    ax[0].set(
        xlabel=r"$\phi$ (rad)",
        ylabel=r"axial strain $\delta + \delta_n$",
        title="fixed load (cf. Fig. 3a)",
    )
    ax[1].set(xlabel=r"$\phi$ (rad)", ylabel=r"$F_s$ (N)", title="fixed load (cf. Fig. 3b)")
    if small:
        _zoom_panel(ax[1], ax[2], Fs[:, small], rf"$F_s$ at loads up to {force[small].max():.2f} N")
    _legend(ax[0], outside=True, title="axial load", into=ax[-1])
    return fig


def large_torsion_png(data: dict) -> bytes:
    """Fig. 4c, 4e: forces and moduli over a full +- torsion cycle."""
    return _draw(_large_torsion, data)


def _large_torsion(data):
    from matplotlib.lines import Line2D

    fig, gs = _figure(12.4, 7.8, left=0.85, right=3.35, bottom=0.6, top=0.4)
    g = gs(2, 1, hspace=0.42)
    a, a2 = fig.add_subplot(g[0, 0]), fig.add_subplot(g[1, 0])
    b, b2 = a.twinx(), a2.twinx()
    phi = np.asarray(data["phi"], float)
    F, Fs = np.asarray(data["F"], float), np.asarray(data["Fs"], float)
    n = len(phi)
    q = n // 4
    load = [slice(0, q + 1), slice(2 * q, 3 * q + 1)]
    unload = [slice(q, 2 * q + 1), slice(3 * q, n)]
    for s in load:
        a.plot(phi[s], F[s], "k-", lw=2.4, alpha=0.5)
        b.plot(phi[s], Fs[s], "-", color="tab:orange", lw=2.4, alpha=0.55)
    for s in unload:
        a.plot(phi[s], F[s], "k:", lw=1.3)
        b.plot(phi[s], Fs[s], ":", color="saddlebrown", lw=1.3)
    # how far unloading lies from loading, point by point along phi
    gaps = []
    for ld, ul in zip(load, unload, strict=True):
        x, y = phi[ld], F[ld]
        xu, yu = phi[ul], F[ul]
        if len(x) > 1 and len(xu):
            o = np.argsort(x)
            with np.errstate(invalid="ignore"):
                gaps.append(np.nanmax(np.abs(np.interp(xu, x[o], y[o]) - yu)))
    gap = max(gaps) if gaps and all(_finite(v) for v in gaps) else np.nan
    fmax = float(np.abs(F[np.isfinite(F)]).max()) if np.isfinite(F).any() else np.nan
    if _finite(gap) and _finite(fmax) and gap <= 1e-6 * max(fmax, 1e-300):
        retrace = f"dotted: unloading; it retraces\nloading (differs by {gap:.0e} N)"
    else:
        retrace = "dotted: unloading"
    sn = np.flatnonzero(np.asarray(data["snapped"], bool))
    fl = np.flatnonzero(np.asarray(data["flipped"], bool))
    a.plot(phi[fl], F[fl], "o", color="tab:blue", ms=5, mfc="none", mew=1.3, zorder=5)
    a.plot(phi[sn], F[sn], "v", color="red", ms=6, zorder=5)
    handles = [
        Line2D([], [], color="k", lw=2.4, alpha=0.5, label=r"$F + F_n$, left axis"),
        Line2D([], [], color="tab:orange", lw=2.4, alpha=0.55, label=r"$F_s$, right axis"),
        Line2D([], [], color="0.4", lw=2.4, alpha=0.5, label="solid: loading"),
        Line2D([], [], color="0.2", ls=":", lw=1.3, label=retrace),
        Line2D([], [], ls="", marker="o", color="tab:blue", mfc="none", mew=1.3,
               label="a beam passes the vertical" + ("" if len(fl) else ": never")),
        Line2D([], [], ls="", marker="v", color="red",
               label="stability lost" + ("" if len(sn) else ": never")),
    ]  # fmt: skip
    a.axhline(0, color="0.5", lw=0.7)
    a.set(
        xlabel=r"$\phi$ (rad)",
        ylabel=r"$F + F_n$ (N)",
        title=rf"large torsion at $\delta$ = {data['delta']:.2f} (cf. Fig. 4c): "
        r"$\phi$ 0 $\to$ +max $\to$ 0 $\to$ $-$max $\to$ 0",
    )
    b.set_ylabel(r"$F_s$ (N)")
    _twin_colors(b, "tab:orange")
    _align_zeros(a, b)
    b.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.1, 1.0), borderaxespad=0)
    snapped = np.asarray(data["snapped"], bool)
    ok = ~snapped & ~np.roll(snapped, 1) & ~np.roll(snapped, -1)
    a2.plot(phi[ok], np.asarray(data["G_n"], float)[ok], "k.", ms=3)
    b2.plot(phi[ok], np.asarray(data["G_s"], float)[ok], ".", color="tab:orange", ms=3)
    a2.axhline(0, color="0.5", lw=0.7)
    a2.set(
        xlabel=r"$\phi$ (rad)",
        ylabel=r"$G_n / Y$",
        title="moduli from the derivatives (cf. Fig. 4e)",
    )
    b2.set_ylabel(r"$G_s / Y$")
    _twin_colors(b2, "tab:orange")
    _align_zeros(a2, b2)
    b2.legend(
        handles=[
            Line2D([], [], ls="", marker="o", color="k", ms=4, label=r"$G_n / Y$, left axis"),
            Line2D([], [], ls="", marker="o", color="tab:orange", ms=4,
                   label=r"$G_s / Y$, right axis"),
        ],
        loc="upper left",
        bbox_to_anchor=(1.1, 1.0),
        borderaxespad=0,
        title="points beside a loss of\nstability are left out",
    )  # fmt: skip
    for ax in (b, b2):
        ax.grid(False)
    return fig


def _twin_colors(ax, color):
    ax.tick_params(axis="y", colors=color)
    ax.yaxis.label.set_color(color)
    ax.spines["right"].set_color(color)


# --- the benchmarks ---------------------------------------------------------------------


def geometry_tradeoff_png(points: list[dict], resolution_mm: float, default_tol: float) -> bytes:
    """Build time against accuracy (log-log), one curve per strategy and part size."""
    return _draw(_geometry_tradeoff, points, resolution_mm, default_tol)


def _geometry_tradeoff(points, resolution_mm, default_tol):
    from matplotlib.lines import Line2D

    fig, gs = _figure(12.4, 5.2, left=0.8, right=0.3, bottom=1.35, top=0.4)
    g = gs(1, 2, wspace=0.22)
    axes = [fig.add_subplot(g[0, 0]), fig.add_subplot(g[0, 1])]
    marks = {"symmetric": "o-", "batch": "s--", "naive": "^:"}
    good = [r for r in points if r.get("ok") and _finite(r.get("seconds"))]
    keys = sorted({(r["strategy"], r["layers"]) for r in good})
    for metric, a, label in (
        ("max_deviation_mm", axes[0], "largest deviation from the exact surface (mm)"),
        ("ligament_error_mm", axes[1], "thinnest-ligament error (mm; 1e-6 = none)"),
    ):
        for k, (strat, layers) in enumerate(keys):
            rows = sorted(
                (r for r in good if r["strategy"] == strat and r["layers"] == layers),
                key=lambda r: r["tolerance_mm"],
            )
            x = [max(r[metric], 1e-6) if _finite(r[metric]) else np.nan for r in rows]
            y = [r["seconds"] * 1e3 for r in rows]
            style = marks.get(strat, "o-")
            if metric != "max_deviation_mm":
                style = style[0]  # the ligament error is not monotonic: points only
            a.plot(x, y, style, color=f"C{k}", ms=5, label=f"{strat}, {layers} layers")
            for r, xx, yy in zip(rows, x, y, strict=True):
                if r["tolerance_mm"] == default_tol and strat == "symmetric":
                    a.plot(xx, yy, "*", color="gold", ms=17, mec="k", mew=0.8, zorder=5)
        a.axvline(resolution_mm, color="k", lw=1, ls="--")
        a.text(
            resolution_mm,
            0.98,
            f"print resolution {resolution_mm:g} mm",
            transform=a.get_xaxis_transform(),
            rotation=90,
            ha="right",
            va="top",
            fontsize=9,
            bbox={"boxstyle": "square,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8},
        )
        a.set(xscale="log", yscale="log", xlabel=label, ylabel="build time (ms, median)")
        a.grid(True, which="both", alpha=0.3)
        _log_ticks(a)
    axes[0].set_title("geometry: build time against the error of the mesh")
    axes[1].set_title("the thinnest ligament as the mesh has it")
    handles, labels = axes[0].get_legend_handles_labels()
    handles.append(Line2D([], [], ls="", marker="*", color="gold", mec="k", mew=0.8, ms=15))
    labels.append(f"default tolerance {default_tol:g} mm (symmetric)")
    fig.legend(
        handles,
        labels,
        loc="lower center",
        bbox_to_anchor=(0.5, 0.01),
        ncol=min(4, len(handles)),
        title="strategy, part size (each point: one chord tolerance)",
    )
    return fig


def model_pareto_png(res: dict) -> bytes:
    """Seconds per solve against force error, per method, with the formulas' tier."""
    return _draw(_model_pareto, res)


def _model_pareto(res):
    fig, gs = _figure(12.4, 5.6, left=0.85, right=0.3, bottom=1.95, top=0.4)
    g = gs(1, 2, wspace=0.25)
    a, b = fig.add_subplot(g[0, 0]), fig.add_subplot(g[0, 1])
    for k, r in enumerate(res["methods"]):
        err, sec = r.get("max_force_rel_error"), r.get("seconds_per_solve")
        lab = f"{r['name']} ({r['success_rate']:.0%} within 1e-6)"
        if not (_finite(err) and _finite(sec)):
            lab += ": no result"
        x = max(err, 1e-16) if _finite(err) else np.nan
        a.plot(x, sec if _finite(sec) else np.nan, "o", color=f"C{k}", ms=9, label=lab)
    a.axvline(1e-6, color="k", ls="--", lw=1)
    a.text(
        1e-6,
        0.5,
        " relative error 1e-6: the success threshold",
        transform=a.get_xaxis_transform(),
        rotation=90,
        ha="left",
        va="center",
        fontsize=9,
    )
    a.set(
        xscale="log",
        yscale="log",
        xlabel="largest force error over the sweep (relative; 1e-16 = the reference)",
        ylabel="seconds per solve",
        title=r"fixed-gap $G_n$, $G_s$ sweep: every method",
    )
    a.margins(x=0.08, y=0.1)
    a.grid(True, which="both", alpha=0.3)
    _log_ticks(a)
    _legend(a, loc="upper center", bbox_to_anchor=(0.5, -0.17), ncol=2, title="method")
    for k, f in enumerate(res["formulas"]):
        err, sec = f.get("abs_error"), f.get("seconds")
        x = max(err, 1e-16) if _finite(err) else np.nan
        b.plot(x, sec if _finite(sec) else np.nan, "s", color=f"C{k}", ms=9, label=f["name"])
    b.set(
        xscale="log",
        yscale="log",
        xlabel="absolute error against the model's exact value (1e-16 = exact)",
        ylabel="seconds per evaluation",
        title="the analytic tier",
    )
    b.margins(x=0.08, y=0.1)  # no marker on the frame
    b.grid(True, which="both", alpha=0.3)
    _log_ticks(b)
    _legend(b, loc="upper center", bbox_to_anchor=(0.5, -0.17), ncol=1, title="formula")
    return fig


def fe_tradeoff_png(rows: list[dict], default_level: str) -> bytes:
    """The FE tier: time against the change of Y_eff, k_b and delta_b from the finest mesh."""
    return _draw(_fe_tradeoff, rows, default_level)


def _fe_tradeoff(rows, default_level):
    fig, gs = _figure(7.6, 5.0, left=0.9, right=2.6, bottom=0.7, top=0.45)
    ax = fig.add_subplot(gs(1, 1)[0, 0])
    ref = rows[-1]["level"]
    for k, (key, label) in enumerate(
        (("Yeff_over_Y", "$Y_{eff}/Y$"), ("kb_N_m", "$k_b$"), ("delta_b", r"$\delta_b$"))
    ):
        pts = [(r[f"{key}_change"], r["seconds"], r["level"]) for r in rows[:-1]]
        pts = [(max(x, 1e-5), y, lv) for x, y, lv in pts if _finite(x)]
        if not pts:
            continue
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", color=f"C{k}", label=label)
        for x, y, lv in pts:
            if lv == default_level:
                ax.plot(x, y, "*", color="gold", ms=16, mec="k", mew=0.8, zorder=5)
    for r in rows[:-1]:  # each level named once, at the left edge, at its time
        ax.annotate(
            f"{r['level']} ({r['dofs']:,} dofs)" if "dofs" in r else r["level"],
            (0.0, r["seconds"]),
            xycoords=("axes fraction", "data"),
            textcoords="offset points",
            xytext=(4, 5),
            fontsize=8,
            color="0.3",
        )
    for goal, ls in ((0.02, ":"), (0.05, "--")):
        ax.axvline(goal, color="0.4", lw=1, ls=ls, label=f"goal {goal:.0%}")
    ax.set(
        xscale="log",
        yscale="log",
        xlabel=f"relative change against the {ref} mesh",
        ylabel="seconds for the three analyses",
    )
    ax.grid(True, which="both", alpha=0.3)
    _log_ticks(ax)
    from matplotlib import ticker

    secs = [r["seconds"] for r in rows[:-1] if _finite(r.get("seconds"))]
    ax.yaxis.set_major_locator(ticker.FixedLocator(secs))  # each level's own time
    ax.yaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _p: f"{v:.1f}"))
    ax.yaxis.set_minor_formatter(ticker.NullFormatter())
    _title(ax, "FE tier, the paper's design: time against mesh error")
    handles, labels = ax.get_legend_handles_labels()
    from matplotlib.lines import Line2D

    handles.append(Line2D([], [], ls="", marker="*", color="gold", mec="k", mew=0.8, ms=14))
    labels.append(f"default mesh ({default_level})")
    ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    return fig
