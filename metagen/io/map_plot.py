"""The picture of a design map: delta_b, delta_c and the G_n sign over a 2-D grid."""

from __future__ import annotations

import numpy as np

STAIRS_MAX_CELLS = 250_000  # the picture's region edges follow the cells up to this many


def map_png(
    grid,
    A: dict,
    *,
    delta: float,
    paper_xy: tuple[float, float] | None = None,
    printer_name: str = "",
    label: str = "screen map",
) -> bytes:
    """Four panels over the grid: delta_b, delta_c, the sign of G_n at ``delta`` and the
    relative width of delta_b's 90 % band; invalid designs grey, the printable region's
    edge a black line and the edge of the FE data (where the surrogate's own uncertainty
    says it is extrapolating) a dashed one on every panel, the paper's design a star at
    ``paper_xy`` where the plane holds it. ``grid``: the map's
    :class:`~metagen.search.maps.Grid` (its axes' names and values); ``A``: its
    :func:`~metagen.search.maps.arrays`. (io draws what the search computed, and imports
    none of it.)"""
    from matplotlib import rc_context

    from .plots import STYLE, _png

    with rc_context({**STYLE, "axes.grid": False, "hatch.color": "0.55"}):
        return _png(_map_figure(grid, A, delta, paper_xy, printer_name, label))


def _edges(v: np.ndarray) -> np.ndarray:
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def _stairs(mask: np.ndarray, xe: np.ndarray, ye: np.ndarray):
    """``mask`` (ny, nx) on a grid with two points inside each cell, a hair from its edges,
    so contour lines at 0.5 follow the cells' edges, as the cells are drawn (fast, unlike a
    collection of one polygon a cell)."""

    def inner(e):
        hair = 1e-6 * np.diff(e)
        return np.column_stack([e[:-1] + hair, e[1:] - hair]).ravel()

    z = np.repeat(np.repeat(mask.astype(float), 2, axis=0), 2, axis=1)
    return inner(xe), inner(ye), z


def _label(axis: str) -> str:
    words = {
        "a": "a (pore shape: cos 4u term)",
        "b": "b (pore shape: cos 8u term)",
        "c": "c, pore size (mm)",
        "pitch_z": "pitch_z, axial pitch (mm)",
    }
    return words[axis]


def _map_figure(grid, A: dict, delta: float, pp, printer_name: str, label: str):
    from matplotlib import colormaps
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from .plots import _figure

    fig, gs = _figure(20.0, 6.0, left=0.75, right=0.25, bottom=1.0, top=0.75)
    g = gs(1, 4, wspace=0.28)
    axes = [fig.add_subplot(g[0, k]) for k in range(4)]
    xe, ye = _edges(grid.x), _edges(grid.y)
    grey, blank = "0.62", "white"
    valid = A["valid"]
    state = np.where(valid, 0, 1)  # 0 drawn by the panel's own values, 1 invalid
    backdrop = ListedColormap([blank, grey])
    draw_extrap = (valid & A["extrapolation"]).any() and (valid & ~A["extrapolation"]).any()

    def cells(ax, z, **kw):  # the grid is uniform: an image is a mesh, at a fraction the cost
        return ax.imshow(
            z,
            extent=(xe[0], xe[-1], ye[0], ye[-1]),
            origin="lower",
            aspect="auto",
            interpolation="nearest",
            **kw,
        )

    def edge(mask):  # beyond ~500 x 500 cells the steps are below a pixel: plain contours
        if mask.size > STAIRS_MAX_CELLS:
            return grid.x, grid.y, mask.astype(float)
        return _stairs(mask, xe, ye)

    def outline(ax):
        cells(ax, state, cmap=backdrop, norm=BoundaryNorm([-0.5, 0.5, 1.5], 2), zorder=0)

    def lines(ax):
        bad = valid & ~A["printable"]
        if bad.any():
            ax.contourf(*edge(bad), levels=[0.5, 1.5], colors="none", hatches=["////"], zorder=3)
        if A["printable"].any() and not A["printable"].all():
            ax.contour(*edge(A["printable"]), levels=[0.5], colors="k", linewidths=1.8, zorder=4)
        if draw_extrap:
            ax.contour(
                *edge(valid & ~A["extrapolation"]),
                levels=[0.5],
                colors="k",
                linewidths=1.1,
                linestyles="--",
                zorder=4,
            )
        if pp is not None:
            ax.plot(*pp, "*", color="gold", ms=17, mec="k", mew=0.9, zorder=6)
        ax.set(xlabel=_label(grid.x_axis), ylabel=_label(grid.y_axis))
        ax.set_xlim(xe[0], xe[-1])
        ax.set_ylim(ye[0], ye[-1])

    def colorbar(mappable, ax, label, **kw):
        cb = fig.colorbar(
            mappable, ax=ax, orientation="horizontal", fraction=0.05, pad=0.17, aspect=35, **kw
        )
        cb.set_label(label)
        return cb

    for ax, key, sym, what, cmap in (
        (axes[0], "delta_b", r"$\delta_b$", "buckling onset", "viridis"),
        (axes[1], "delta_c", r"$\delta_c$", "self-contact onset", "plasma"),
    ):
        outline(ax)
        z = np.ma.masked_invalid(np.where(valid, A[key], np.nan))
        m = cells(ax, z, cmap=colormaps[cmap], zorder=1)
        if not z.count():
            m.set_clim(0.0, 1.0)
        colorbar(m, ax, f"{sym}, compression strain")
        lines(ax)
        ax.set_title(f"{what} {sym}")
    ax = axes[2]
    outline(ax)
    signs = ListedColormap(["tab:blue", "#f4f1e6", "tab:red"])
    sign_norm = BoundaryNorm([-1.5, -0.5, 0.5, 1.5], 3)
    z = np.ma.masked_where(~(valid & A["known"]), A["G_n_sign"].astype(float))
    m = cells(ax, z, cmap=signs, norm=sign_norm, zorder=1)
    cb = colorbar(m, ax, r"sign of $G_n$ (0: $|G_n|/Y < 0.005$)", ticks=[-1, 0, 1])
    cb.ax.set_xticklabels([r"$-$: contracts when twisted", "0", r"$+$: extends when twisted"])
    cb.ax.tick_params(length=0)
    lines(ax)
    ax.set_title(rf"sign of the Poynting modulus $G_n$ at $\delta$ = {delta:g}")
    ax = axes[3]
    outline(ax)
    with np.errstate(all="ignore"):
        width = (A["delta_b_band_hi"] - A["delta_b_band_lo"]) / A["delta_b"]
    z = np.ma.masked_invalid(np.where(valid, width, np.nan))
    m = cells(ax, z, cmap=colormaps["cividis"], zorder=1)
    if not z.count():
        m.set_clim(0.0, 1.0)
    colorbar(m, ax, r"90 % band of $\delta_b$, width / $\delta_b$")
    lines(ax)
    ax.set_title(r"how far to trust $\delta_b$: the surrogate's band")
    # one legend for all three panels, under them
    handles = [
        Patch(
            fc=grey, ec="0.3", lw=0.5, label="not a valid design (pores touch, or s(u) too thin)"
        ),
        Patch(
            fc=blank,
            ec="0.3",
            lw=0.5,
            label="valid, but no onset (never buckles or never in contact)",
        ),
        Patch(
            fc="none",
            ec="0.3",
            lw=0.5,
            hatch="////",
            label="valid, not printable" + (f" on {printer_name}" if printer_name else ""),
        ),
        Line2D([], [], color="k", lw=1.8, label="edge of the printable region"),
    ]
    if draw_extrap:
        handles.append(
            Line2D(
                [],
                [],
                color="k",
                lw=1.1,
                ls="--",
                label="edge of the FE data (outside: k_b's sd above half the prior's)",
            )
        )
    if pp is not None:
        handles.append(
            Line2D(
                [],
                [],
                ls="",
                marker="*",
                color="gold",
                mec="k",
                mew=0.9,
                ms=15,
                label="the paper's design (a = -0.21, b = 0.28, c = 4.7 mm)",
            )
        )
    fig.legend(
        handles=handles, loc="lower center", ncol=4, bbox_to_anchor=(0.5, 0.01), frameon=True
    )
    n_valid, n_print = int(valid.sum()), int(A["printable"].sum())
    fig.suptitle(
        f"{label}, {grid.nx} x {grid.ny} designs ({n_valid:,} valid, {n_print:,} printable); "
        f"fixed: {grid.describe_fixed()}",
        fontsize=11.5,
        y=1 - 0.15 / 6.0,
    )
    return fig
