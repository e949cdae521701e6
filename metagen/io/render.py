"""A shaded picture of a mesh as PNG bytes: a small numpy z-buffer, encoded by Pillow.

Orthographic view, back faces culled, Lambert shading, a depth cue, and colours by surface
(outer skin, pore walls, bore) so the pores read clearly. No display and no matplotlib
import on the build path (Pillow comes with matplotlib).
"""

from __future__ import annotations

import io

import numpy as np


def _view_basis(elev_deg: float, azim_deg: float) -> np.ndarray:
    """Rows: screen right, screen up, toward the viewer."""
    e, a = np.radians(elev_deg), np.radians(azim_deg)
    toward = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    right = np.array([-np.sin(a), np.cos(a), 0.0])
    up = np.cross(toward, right)
    return np.vstack([right, up, toward])


def _rasterize(tri: np.ndarray, values: np.ndarray, width: int, height: int, spacing: float = 0.7):
    """z-buffer by point splatting: each triangle is sampled on a grid finer than a pixel
    (rows parallel to its longest edge, so slivers cost what their area costs); per pixel the
    sample nearest the viewer wins. Returns the image (height, width, channels)."""
    e = tri[:, [1, 2, 0], :2] - tri[:, :, :2]
    longest = np.argmax(np.linalg.norm(e, axis=2), axis=1)
    roll = (np.arange(3)[None, :] + longest[:, None]) % 3  # longest edge becomes v0 -> v1
    t = np.take_along_axis(tri, roll[:, :, None], axis=1)
    base = t[:, 1, :2] - t[:, 0, :2]
    length = np.linalg.norm(base, axis=1)
    apex = t[:, 2, :2] - t[:, 0, :2]
    h = np.abs(base[:, 0] * apex[:, 1] - base[:, 1] * apex[:, 0]) / np.maximum(length, 1e-12)
    n_a = np.ceil(length / spacing).astype(np.int64) + 1
    n_b = np.ceil(h / spacing).astype(np.int64) + 1
    counts = n_a * n_b
    tid = np.repeat(np.arange(len(t)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    na, nb = n_a[tid], n_b[tid]
    a = ((local % na) / np.maximum(na - 1, 1)).astype(np.float32)
    b = ((local // na) / np.maximum(nb - 1, 1)).astype(np.float32)
    t32 = t.astype(np.float32)
    p0, e1, e2 = t32[:, 0], t32[:, 1] - t32[:, 0], t32[:, 2] - t32[:, 0]
    w1 = a * (1.0 - b)
    pts = p0[tid] + w1[:, None] * e1[tid] + b[:, None] * e2[tid]
    col = np.clip(pts[:, 0].astype(np.int64), 0, width - 1)
    row = np.clip((height - 1 - pts[:, 1]).astype(np.int64), 0, height - 1)
    pix = row * width + col
    zbuf = np.full(height * width, -np.inf)
    np.maximum.at(zbuf, pix, pts[:, 2])
    win = pts[:, 2] == zbuf[pix]
    img = np.ones((height * width, values.shape[1]))
    img[pix[win]] = values[tid[win]]
    depth = np.full(height * width, np.nan)
    depth[pix[win]] = pts[win, 2]
    return img.reshape(height, width, -1), depth.reshape(height, width)


def _fill_pinholes(img, depth):
    """Pixels the splats missed but whose four neighbours were all hit take their mean."""
    hit = np.isfinite(depth)
    pad = np.pad(hit, 1)
    around = pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:]
    hole = ~hit & around
    if hole.any():
        pi = np.pad(img, ((1, 1), (1, 1), (0, 0)))
        pd = np.pad(np.nan_to_num(depth, nan=0.0), 1)
        mean = 0.25 * (pi[:-2, 1:-1] + pi[2:, 1:-1] + pi[1:-1, :-2] + pi[1:-1, 2:])
        dmean = 0.25 * (pd[:-2, 1:-1] + pd[2:, 1:-1] + pd[1:-1, :-2] + pd[1:-1, 2:])
        img[hole] = mean[hole]
        depth = depth.copy()
        depth[hole] = dmean[hole]
    return img, depth


OUTER, WALL, BORE = (0.55, 0.72, 0.90), (0.93, 0.62, 0.30), (0.30, 0.38, 0.52)


def _surface_colors(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Outer skin light blue, pore walls orange, bore dark: faces classed by how radial
    their normal is and which way it points."""
    tri = vertices[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    c = tri.mean(axis=1)
    radial = c[:, :2] / np.maximum(np.linalg.norm(c[:, :2], axis=1, keepdims=True), 1e-300)
    dot = np.einsum("ij,ij->i", n[:, :2], radial)
    colors = np.tile(np.array(WALL), (len(faces), 1))
    colors[dot > 0.95] = OUTER
    colors[dot < -0.95] = BORE
    colors[np.abs(n[:, 2]) > 0.999] = OUTER  # the clamps' end faces
    return colors


def render_png(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    title: str = "",
    elev: float = 18.0,
    azim: float = -60.0,
    height_px: int = 700,
) -> bytes:
    """PNG bytes of the mesh seen from (elev, azim) in degrees, ``height_px`` pixels tall."""
    basis = _view_basis(elev, azim)
    colors = _surface_colors(np.asarray(vertices, dtype=np.float64), faces)
    v = np.asarray(vertices, dtype=np.float64) @ basis.T
    lo, hi = v[:, :2].min(axis=0), v[:, :2].max(axis=0)
    pad = 0.04 * (hi - lo).max()
    scale = (height_px - 1) / (hi[1] - lo[1] + 2 * pad)
    width = int(np.ceil((hi[0] - lo[0] + 2 * pad) * scale)) + 1
    v[:, :2] = (v[:, :2] - lo + pad) * scale
    tri = v[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    keep = (n[:, 2] > 0) & (norm > 0)  # back faces culled
    tri, n, colors = tri[keep], n[keep] / norm[keep, None], colors[keep]
    light = np.array([-0.35, 0.55, 0.76])
    light /= np.linalg.norm(light)
    lam = np.clip(n @ light, 0.0, 1.0)
    shade = 0.30 + 0.70 * lam
    rgb = np.clip(shade[:, None] * colors + 0.18 * lam[:, None] ** 12, 0.0, 1.0)
    img, depth = _rasterize(tri, rgb, width, height_px)
    img, depth = _fill_pinholes(img, depth)
    # depth cue: what lies deeper (pore walls, the bore behind them) is darker
    hit = np.isfinite(depth)
    near, far = np.nanmax(depth), np.nanmin(depth)
    fade = 1.0 - 0.35 * (near - depth[hit]) / max(near - far, 1e-12)
    img[hit] *= fade[:, None]

    from PIL import Image, ImageDraw

    pic = Image.fromarray(np.round(255.0 * np.clip(img, 0.0, 1.0)).astype(np.uint8))
    if title:
        band = 28
        framed = Image.new("RGB", (max(width, 8 * len(title)), height_px + band), "white")
        framed.paste(pic, ((framed.width - width) // 2, band))
        ImageDraw.Draw(framed).text((6, 6), title, fill=(20, 20, 20))
        pic = framed
    buf = io.BytesIO()
    pic.save(buf, format="PNG", optimize=False)
    return buf.getvalue()
