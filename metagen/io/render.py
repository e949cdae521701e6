"""A shaded picture of a mesh as PNG bytes: a small numpy z-buffer, encoded by Pillow.

Orthographic view, back faces culled, Lambert shading, a depth cue, and colours by surface
(outer skin, pore walls, bore) so the pores read clearly. The part is rasterised at twice the
output resolution (exact pixel-centre coverage, scanline spans) and box-filtered down, so its
edges are antialiased; a 10 mm scale bar (horizontal lengths are true in the orthographic
view), a key to the colours, an optional title and caption lines are set in DejaVu Sans.
No display and no matplotlib import (Pillow comes with matplotlib; its font file is found
without importing it). Deterministic: identical input gives identical bytes.
"""

from __future__ import annotations

import functools
import io
import os

import numpy as np

SUPERSAMPLE = 2  # rasterised at 2x, box-filtered down: 5 coverage levels along every edge
OUTER, WALL, BORE = (0.55, 0.72, 0.90), (0.93, 0.62, 0.30), (0.30, 0.38, 0.52)
KEY = (("outer skin", OUTER), ("pore walls", WALL), ("bore", BORE))
INK, GREY = (20, 20, 20), (90, 90, 90)


def _view_basis(elev_deg: float, azim_deg: float) -> np.ndarray:
    """Rows: screen right, screen up, toward the viewer (a proper rotation)."""
    e, a = np.radians(elev_deg), np.radians(azim_deg)
    toward = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    right = np.array([-np.sin(a), np.cos(a), 0.0])
    up = np.cross(toward, right)
    return np.vstack([right, up, toward])


def _surface_colors(tri: np.ndarray, n: np.ndarray, axis_xy: np.ndarray) -> np.ndarray:
    """Outer skin light blue, pore walls orange, bore dark: faces classed by how radial
    their unit normal ``n`` is (about the vertical axis through ``axis_xy``) and which way
    it points."""
    c = tri.mean(axis=1)
    r = c[:, :2] - axis_xy
    radial = r / np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 1e-300)
    dot = np.einsum("ij,ij->i", n[:, :2], radial)
    colors = np.tile(np.array(WALL), (len(tri), 1))
    colors[dot > 0.95] = OUTER
    colors[dot < -0.95] = BORE
    colors[np.abs(n[:, 2]) > 0.999] = OUTER  # the clamps' end faces
    return colors


def _rasterize(P: np.ndarray, F: np.ndarray, width: int, height: int):
    """z-buffer of triangles ``P[F]`` (image x right, y down, z toward the viewer; pixel
    (i, j) has its centre at (j + 0.5, i + 0.5)). Every pixel centre inside a triangle is
    one sample (scanline spans; the edges are evaluated in one orientation, so triangles
    sharing an edge leave no crack). Returns (triangle index per pixel, -1 where none;
    depth per pixel, -inf where none)."""
    nt = len(F)
    x, y, z = P[F, 0], P[F, 1], P[F, 2]  # (nt, 3)
    i0 = np.ceil(y.min(axis=1) - 0.5).astype(np.int64).clip(0, height)
    i1 = np.floor(y.max(axis=1) - 0.5).astype(np.int64).clip(-1, height - 1)
    nrows = np.maximum(i1 - i0 + 1, 0)
    S = int(nrows.sum())
    s_tri = np.repeat(np.arange(nt), nrows)
    s_row = i0[s_tri] + (np.arange(S) - np.repeat(np.cumsum(nrows) - nrows, nrows))
    yc = s_row + 0.5
    # the three edges, each from its lower vertex index to its higher one
    a_idx = F[:, [0, 1, 2]]
    b_idx = F[:, [1, 2, 0]]
    lo_i, hi_i = np.minimum(a_idx, b_idx), np.maximum(a_idx, b_idx)
    xa, ya, xb, yb = P[lo_i, 0], P[lo_i, 1], P[hi_i, 0], P[hi_i, 1]
    dy = yb - ya
    flat = dy == 0
    dxdy = np.where(flat, 0.0, (xb - xa) / np.where(flat, 1.0, dy))
    ylo, yhi = np.minimum(ya, yb), np.maximum(ya, yb)
    xl = np.full(S, np.inf)
    xr = np.full(S, -np.inf)
    for k in range(3):
        t = s_tri
        xs = xa[t, k] + (yc - ya[t, k]) * dxdy[t, k]
        ok = (yc >= ylo[t, k]) & (yc <= yhi[t, k]) & ~flat[t, k]
        xl = np.where(ok, np.minimum(xl, xs), xl)
        xr = np.where(ok, np.maximum(xr, xs), xr)
    eps = 1e-7
    j0 = np.ceil(xl - 0.5 - eps)
    j1 = np.floor(xr - 0.5 + eps)
    good = np.isfinite(j0) & np.isfinite(j1)
    j0 = np.where(good, j0, 0).astype(np.int64).clip(0, width)
    j1 = np.where(good, j1, -1).astype(np.int64).clip(-1, width - 1)
    m = np.maximum(j1 - j0 + 1, 0)
    # depth along the span: the triangle's plane at its first and last pixel, held inside
    # the triangle's depth range (nearly edge-on triangles have an ill-conditioned plane)
    e1x, e1y, e1z = x[:, 1] - x[:, 0], y[:, 1] - y[:, 0], z[:, 1] - z[:, 0]
    e2x, e2y, e2z = x[:, 2] - x[:, 0], y[:, 2] - y[:, 0], z[:, 2] - z[:, 0]
    det = e1x * e2y - e1y * e2x
    det = np.where(det == 0, 1e-300, det)
    gx = (e1z * e2y - e2z * e1y) / det
    gy = (e2z * e1x - e1z * e2x) / det
    t = s_tri
    zrow = z[t, 0] + gy[t] * (yc - y[t, 0])
    zmin, zmax = z.min(axis=1)[t], z.max(axis=1)[t]
    zf = np.clip(zrow + gx[t] * (j0 + 0.5 - x[t, 0]), zmin, zmax)
    zl = np.clip(zrow + gx[t] * (j1 + 0.5 - x[t, 0]), zmin, zmax)
    dz = (zl - zf) / np.maximum(m - 1, 1)
    # the samples: pixel index and depth, span by span
    N = int(m.sum())
    k = np.arange(N, dtype=np.int32) - np.repeat((np.cumsum(m) - m).astype(np.int32), m)
    pix = np.repeat((s_row * width + j0).astype(np.int32), m) + k
    zs = np.repeat(zf.astype(np.float32), m) + np.repeat(dz.astype(np.float32), m) * k.astype(
        np.float32
    )
    tid = np.repeat(s_tri.astype(np.int32), m)
    # the triangles come far to near, so a plain store leaves nearly every pixel right;
    # the few samples nearer than what was stored then take their maximum
    zbuf = np.full(height * width, -np.inf, dtype=np.float32)
    zbuf[pix] = zs
    nearer = zs > zbuf[pix]
    if nearer.any():
        np.maximum.at(zbuf, pix[nearer], zs[nearer])
    win = zs == zbuf[pix]
    ids = np.full(height * width, -1, dtype=np.int32)
    ids[pix[win]] = tid[win]
    return ids.reshape(height, width), zbuf.reshape(height, width)


CREASE_COS = np.cos(np.radians(35.0))  # faces meeting at a sharper angle are not smoothed


def _corner_normals(n: np.ndarray, area: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Per face corner, the area-weighted mean of the unit normals ``n`` of the faces around
    its vertex that lie within the crease angle of its own face (so a cylinder reads
    smooth and the rims of the pores stay sharp). Shape (faces, 3, 3)."""
    vc = faces.ravel()
    order = np.argsort(vc, kind="stable")
    sv = vc[order]
    starts = np.flatnonzero(np.r_[True, sv[1:] != sv[:-1]])
    sizes = np.diff(np.r_[starts, len(sv)])
    g = np.repeat(sizes, sizes)  # per sorted corner: the size of its vertex's group
    s0 = np.repeat(starts, sizes)
    one = np.repeat(np.arange(len(sv)), g)  # pairs of corners at one vertex
    other = np.repeat(s0, g) + (np.arange(len(one)) - np.repeat(np.cumsum(g) - g, g))
    f1, f2 = order[one] // 3, order[other] // 3
    w = area[f2] * (np.einsum("ij,ij->i", n[f1], n[f2]) > CREASE_COS)
    acc = np.stack([np.bincount(one, w * n[f2, k], minlength=len(sv)) for k in range(3)], 1)
    out = np.empty(acc.shape)
    out[order] = acc
    out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-300)
    return out.reshape(-1, 3, 3)


def _shade(vertices: np.ndarray, faces: np.ndarray, basis: np.ndarray):
    """View-space vertices; the front faces, far to near; their Lambert terms per corner
    (front faces, 3) and their base colours (front faces, RGB)."""
    tri = vertices[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    unit = n / np.maximum(norm, 1e-300)[:, None]
    keep = ((n @ basis[2]) > 0) & (norm > 0)  # back faces culled
    corner = _corner_normals(unit, 0.5 * norm, faces)[keep]
    # the axis: the centre of the bounding box in x, y (not where the part sits)
    axis_xy = 0.5 * (vertices[:, :2].min(axis=0) + vertices[:, :2].max(axis=0))
    colors = _surface_colors(tri[keep], unit[keep], axis_xy)
    light = basis.T @ (np.array([-0.35, 0.55, 0.76]) / np.linalg.norm([-0.35, 0.55, 0.76]))
    lam = np.clip(corner @ light, 0.0, 1.0)
    v = vertices @ basis.T
    F = faces[keep]
    order = np.argsort(v[F, 2].mean(axis=1), kind="stable")
    return v, F[order], lam[order], colors[order]


def _pixels(P, F, lam, colors, ids, depth) -> list[np.ndarray]:
    """Three uint8 planes (R, G, B) of the picture: per covered pixel the Lambert term
    interpolated from its triangle's corners (barycentric), shaded, a highlight, and a
    depth cue (what lies deeper, the pore walls and the bore behind them, is darker)."""
    pix = np.flatnonzero(ids >= 0)
    t = ids.ravel()[pix]
    x, y = P[F, 0], P[F, 1]
    e1x, e1y = x[:, 1] - x[:, 0], y[:, 1] - y[:, 0]
    e2x, e2y = x[:, 2] - x[:, 0], y[:, 2] - y[:, 0]
    det = e1x * e2y - e1y * e2x
    inv = 1.0 / np.where(np.abs(det) < 1e-12, 1e-12, det)

    def at(a):
        return np.ascontiguousarray(a, dtype=np.float32)[t]

    row, col = np.divmod(pix, ids.shape[1])
    dx = col.astype(np.float32) + np.float32(0.5) - at(x[:, 0])
    dy = row.astype(np.float32) + np.float32(0.5) - at(y[:, 0])
    l1 = np.clip(at(e2y * inv) * dx - at(e2x * inv) * dy, 0.0, 1.0)
    l2 = np.clip(at(e1x * inv) * dy - at(e1y * inv) * dx, 0.0, 1.0 - l1)
    L0 = at(lam[:, 0])
    li = L0 + l1 * (at(lam[:, 1]) - L0) + l2 * (at(lam[:, 2]) - L0)
    s2 = li * li
    s4 = s2 * s2
    spec = np.float32(0.18) * s4 * s4 * s4
    shade = np.float32(0.36) + np.float32(0.64) * li
    planes = []
    if len(pix):
        d = depth.ravel()[pix]
        near, far = float(d.max()), float(d.min())
        fade = np.float32(255.0) - np.float32(0.35 * 255.0 / max(near - far, 1e-12)) * (
            np.float32(near) - d
        )
    for ch in range(3):
        plane = np.full(ids.size, 255, dtype=np.uint8)
        if len(pix):
            c = np.clip(at(colors[:, ch]) * shade + spec, 0.0, 1.0) * fade
            plane[pix] = np.round(c).astype(np.uint8)
        planes.append(plane.reshape(ids.shape))
    return planes


@functools.lru_cache(maxsize=8)
def _font(size: int, bold: bool = False):
    """DejaVu Sans (matplotlib's copy, found without importing it, else the system's), else
    Pillow's own scalable default font."""
    from importlib.util import find_spec

    from PIL import ImageFont

    name = "DejaVuSans-Bold.ttf" if bold else "DejaVuSans.ttf"
    places = []
    try:
        spec = find_spec("matplotlib")
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.submodule_search_locations:
        for loc in spec.submodule_search_locations:
            places.append(os.path.join(loc, "mpl-data", "fonts", "ttf", name))
    places.append(os.path.join("/usr/share/fonts/truetype/dejavu", name))
    for path in places:
        if os.path.isfile(path):
            try:
                return ImageFont.truetype(path, size)
            except OSError:
                pass
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: the bitmap font
        return ImageFont.load_default()


def _scale_bar_mm(width_mm: float) -> float:
    """The longest of 1, 2, 5 x 10^k mm that is at most half the part's width."""
    target = max(width_mm / 2.0, 1e-9)
    k = np.floor(np.log10(target))
    for f in (5.0, 2.0, 1.0):
        if f * 10**k <= target:
            return float(f * 10**k)
    return float(10**k)


def render_png(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    title: str = "",
    caption=(),
    height_px: int = 1200,
    elev: float = 18.0,
    azim: float = -60.0,
) -> bytes:
    """PNG bytes of the mesh (mm) seen from (elev, azim) in degrees: the picture is
    ``height_px`` pixels tall in all, the title above the part and, below it, a scale bar,
    a key to the surface colours and the ``caption`` lines (short strings)."""
    from PIL import Image, ImageDraw

    H = int(height_px)
    caption = [str(c) for c in caption]
    fs = max(9, round(H / 52))
    font, small = _font(fs), _font(max(8, round(0.85 * fs)))
    bold = _font(max(9, round(1.1 * fs)), bold=True)
    line = round(1.35 * fs)
    margin = max(4, round(1.0 * fs))
    top = margin + (round(1.65 * fs) if title else 0)
    below = round(2.6 * fs) + line + len(caption) * line + margin  # bar, key, caption
    part_h = max(16, H - top - below)

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    basis = _view_basis(elev, azim)
    v, F, lam, colors = _shade(vertices, faces, basis)
    lo, hi = v[:, :2].min(axis=0), v[:, :2].max(axis=0)
    pad = 0.02 * (hi[1] - lo[1])
    scale = (part_h - 1) / (hi[1] - lo[1] + 2 * pad)  # output pixels per mm
    part_w = int(np.ceil((hi[0] - lo[0] + 2 * pad) * scale)) + 1
    ss = SUPERSAMPLE
    P = np.empty_like(v)
    P[:, 0] = (v[:, 0] - lo[0] + pad) * scale * ss
    P[:, 1] = (hi[1] + pad - v[:, 1]) * scale * ss
    P[:, 2] = v[:, 2] * scale * ss
    ids, depth = _rasterize(P, F, part_w * ss, part_h * ss)
    planes = _pixels(P, F, lam, colors, ids, depth)
    pic = Image.merge("RGB", [Image.fromarray(p) for p in planes])
    pic = pic.reduce(ss) if ss > 1 else pic

    bar_mm = _scale_bar_mm(hi[0] - lo[0])
    bar_px = bar_mm * scale
    bar_label = f"{bar_mm:g} mm"
    key_w = sum(font.getlength(k) + 2.2 * fs for k, _ in KEY) + fs
    texts = [font.getlength(c) for c in caption]
    if title:
        texts.append(bold.getlength(title))
    W = int(max(part_w, key_w, bar_px + font.getlength(bar_label) + fs, *texts, 0) + 2 * margin)
    canvas = Image.new("RGB", (W, H), "white")
    x0 = (W - part_w) // 2
    canvas.paste(pic, (x0, top))
    draw = ImageDraw.Draw(canvas)
    if title:
        draw.text((W / 2, margin), title, font=bold, fill=INK, anchor="ma")
    # the scale bar, centred under the part, with end ticks
    yb = top + part_h + round(0.9 * fs)
    xb = W / 2 - bar_px / 2
    tick = max(2, round(0.35 * fs))
    lw = max(2, round(fs / 8))
    draw.line([(xb, yb), (xb + bar_px, yb)], fill=INK, width=lw)
    for xx in (xb, xb + bar_px):
        draw.line([(xx, yb - tick), (xx, yb + tick)], fill=INK, width=max(1, lw - 1))
    draw.text((W / 2, yb + tick + 2), bar_label, font=small, fill=INK, anchor="ma")
    # the key to the colours (as lit from the front)
    yk = yb + round(1.7 * fs)
    xk = (W - key_w) / 2 + fs / 2
    sw = round(0.8 * fs)
    for label, c in KEY:
        col = tuple(round(255 * min(1.0, 0.9 * ch)) for ch in c)
        draw.rectangle([xk, yk + (line - sw) // 2, xk + sw, yk + (line + sw) // 2], fill=col)
        draw.text((xk + sw + 0.4 * fs, yk + line / 2), label, font=font, fill=GREY, anchor="lm")
        xk += font.getlength(label) + 2.2 * fs
    yc = yk + line
    for c in caption:
        draw.text((W / 2, yc), c, font=font, fill=INK, anchor="ma")
        yc += line
    buf = io.BytesIO()
    canvas.save(buf, format="PNG", optimize=False)
    return buf.getvalue()
