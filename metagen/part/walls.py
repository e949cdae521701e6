"""The thinnest wall of any mesh, measured on the mesh: rays from sample points on every
facet, inward along the normal, to the first facet they meet, on a uniform grid of facets
(numpy), within :class:`CheckLimits` of work."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import MetagenError


class MeshTooLargeError(MetagenError):
    """A mesh too big to check within the work limits (exit 1: it has not been shown to print).

    Raised before the work is done, where it can be counted, or when memory runs out anyway.
    """

    exit_code = 1

    @classmethod
    def exceeded(cls, what: str, count: int, limit: int, hint: str = "") -> MeshTooLargeError:
        """The error for a count of work over its limit, both in the message."""
        hint = hint or "Export it with fewer triangles, or check it in parts."
        return cls(
            f"the mesh is too large to check: {count:,} {what} exceed the limit of {limit:,}."
            f" {hint}"
        )


@dataclass(frozen=True)
class CheckLimits:
    """The most work one mesh check may take, so that it stays under about 2 GB and a minute.

    ``triangles``: faces in the mesh (about 450 bytes each at the peak); ``grid_entries``:
    facet-in-cell entries of the wall search's grid (2 to 3 per facet of a fine mesh, about
    8 per mm2 of surface for large facets; about 25 bytes each at the peak); ``pairs``:
    ray-facet pairs tested (they bound the time: some 10 million a second; the memory is
    bounded by chunks); ``fine_rays``: rays of the second, fine pass (beyond it only the
    thinnest facets are refined).
    """

    triangles: int = 3_000_000
    grid_entries: int = 30_000_000
    pairs: int = 200_000_000
    fine_rays: int = 1_000_000


DEFAULT_LIMITS = CheckLimits()
_GRID_HINT = (
    "Its triangles cover too much surface, or too finely, for the wall search: check it in parts."
)

_CHUNK = 1 << 20  # elements per vectorised step: bounds the temporaries at some 100 MB
_RAY_BATCH = 1 << 15  # rays per grid look-up (and per progress call)


def _lo_hi(x: np.ndarray, axis: int):
    """Min and max over a short axis (a triangle's corners): elementwise, which numpy runs
    many times faster than a reduction over an axis of length 3."""
    parts = np.moveaxis(x, axis, 0)
    lo, hi = parts[0].copy(), parts[0].copy()
    for p in parts[1:]:
        np.minimum(lo, p, out=lo)
        np.maximum(hi, p, out=hi)
    return lo, hi


def _expand(counts: np.ndarray):
    """(owner, local): row ``i`` repeated ``counts[i]`` times, and 0..counts[i]-1 for each."""
    owner = np.repeat(np.arange(len(counts)), counts)
    local = np.arange(len(owner)) - np.repeat(np.cumsum(counts) - counts, counts)
    return owner, local


def _chunks(cost: np.ndarray, budget: int):
    """Slices of consecutive rows whose summed ``cost`` stays within ``budget`` (a row costing
    more than the budget goes alone)."""
    cum = np.cumsum(cost)
    start, done = 0, 0
    while start < len(cost):
        stop = max(int(np.searchsorted(cum, done + budget, side="right")), start + 1)
        yield slice(start, stop)
        done, start = int(cum[stop - 1]), stop


_SIDE = 3  # each face of the cube of normal directions cut into 3 x 3 bins: 54 bins


def _bin_geometry():
    """The centre (unit vector) and angular radius of each bin of normal directions: a
    normal's bin is its dominant axis and sign, then where it meets that face of the cube
    [-1, 1]^3, in a 3 x 3 grid (the axis itself at a bin's centre)."""
    centres, radii = [], []
    edges = np.linspace(-1.0, 1.0, _SIDE + 1)
    for table in range(6):
        k, sign = table // 2, 1.0 - 2.0 * (table % 2)
        a, b = (k + 1) % 3, (k + 2) % 3
        for iu in range(_SIDE):
            for iv in range(_SIDE):

                def unit(u, v, k=k, a=a, b=b, sign=sign):
                    w = np.zeros(3)
                    w[k], w[a], w[b] = sign, u, v
                    return w / np.linalg.norm(w)

                c = unit(0.5 * (edges[iu] + edges[iu + 1]), 0.5 * (edges[iv] + edges[iv + 1]))
                # a bin is a convex spherical quadrilateral: farthest from its centre at a corner
                corners = [unit(edges[iu + x], edges[iv + y]) for x in (0, 1) for y in (0, 1)]
                radii.append(max(np.arccos(np.clip(c @ w, -1.0, 1.0)) for w in corners))
                centres.append(c)
    return np.array(centres), np.array(radii) + 1e-9


_BIN_CENTRES, _BIN_RADII = _bin_geometry()
_BINS = len(_BIN_CENTRES)


def _normal_bin(n: np.ndarray) -> np.ndarray:
    """The bin of each unit normal (see ``_bin_geometry``)."""
    k = np.argmax(np.abs(n), axis=1)
    r = np.arange(len(n))
    nk = n[r, k]
    u = n[r, (k + 1) % 3] / np.where(nk == 0, 1.0, np.abs(nk))
    v = n[r, (k + 2) % 3] / np.where(nk == 0, 1.0, np.abs(nk))
    iu = np.clip(np.floor((u + 1.0) * 0.5 * _SIDE), 0, _SIDE - 1).astype(np.int64)
    iv = np.clip(np.floor((v + 1.0) * 0.5 * _SIDE), 0, _SIDE - 1).astype(np.int64)
    return (2 * k + (nk < 0)) * _SIDE**2 + iu * _SIDE + iv


class _FacetGrid:
    """Facets bucketed in a uniform grid of cubes ``g`` wide, and within a cell by the direction
    of their normal (``_normal_bin``), so that a ray looks only at those that could face it.

    A facet is entered in every cell it touches, or a few more: seen along its dominant axis,
    row by row of columns, the columns its outline meets (an interval per row), and in each
    the cells its plane crosses within its bounding box; a hair of slack keeps a facet that
    lies on a cell face in both cells. A ray then meets every facet it crosses in the cells
    its segment passes through (``cells_along``). All of it is numpy sorts and repeats, no
    loop over facets. ``max_entries`` bounds the entries: an estimate from the facets' areas
    refuses a mesh before any work, the count while building before the memory is used.
    """

    def __init__(self, tri, n, ok, g: float, max_entries: int, area2=None):
        self.g = g
        lo, hi = _lo_hi(tri, 1)
        lo[~ok] = hi[~ok] = 0.0  # left out, but kept finite for the integer casts below
        ids = np.flatnonzero(ok)
        self.origin = lo[ids].min(axis=0) - g
        self.dims = np.floor((hi[ids].max(axis=0) - self.origin) / g).astype(np.int64) + 2
        pad = 1e-6 * g  # the slack: rounding at a cell face must not lose a facet
        side = 0.5 * g + pad  # half a column's width, slack included
        c0 = np.floor((lo - pad - self.origin) / g).astype(np.int64)
        c1 = np.floor((hi + pad - self.origin) / g).astype(np.int64)
        axis = np.argmax(np.abs(n), axis=1)
        normal_bin = _normal_bin(n)
        # a facet covers at least its area seen along its axis in columns: refuse up front
        if area2 is None:  # twice each facet's area
            area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        about = int((area2[ids] * np.abs(n[ids, axis[ids]])).sum() / (2 * g**2))
        if about > max_entries:
            raise MeshTooLargeError.exceeded(
                f"wall-search grid entries (about, in {g:g} mm cells)",
                about,
                max_entries,
                _GRID_HINT,
            )
        cells = math.prod(int(x) for x in self.dims)  # in Python ints: no overflow here
        if cells * _BINS >= 1 << 62:  # keys are int64 (a part kilometres across)
            raise MeshTooLargeError.exceeded(
                f"wall-search grid cells ({g:g} mm)", cells, (1 << 62) // _BINS, _GRID_HINT
            )
        bits = max(int(len(tri) - 1).bit_length(), 1)
        packed = cells * _BINS < (1 << (62 - bits))
        plans, bound = [], 0
        for k in range(3):
            sel = ids[axis[ids] == k]
            a, b = (k + 1) % 3, (k + 2) % 3
            cols = (c1[sel, a] - c0[sel, a] + 1) * (c1[sel, b] - c0[sel, b] + 1)
            # the plane rises at most `half` over half a column: the cells per column
            half = (np.abs(n[sel, a]) + np.abs(n[sel, b])) * side / np.abs(n[sel, k])
            rise = np.minimum(2 * half, hi[sel, k] - lo[sel, k])
            most = cols * (np.floor((rise + 2 * pad) / g).astype(np.int64) + 2)
            bound += int(most.sum())
            plans.append((k, a, b, sel, most, half))
        # room for the most entries there can be; pages never written are never used
        room = min(bound, max_entries)
        keys = np.empty(room, dtype=np.int64)
        tris = None if packed else np.empty(room, dtype=np.int32)
        entries = 0
        for k, a, b, sel, most, half in plans:
            for part in _chunks(most, _CHUNK):
                t = sel[part]
                (f, ia, ib), (k0, depth) = self._rasterise(
                    tri[t], n[t], k, a, b, pad, side, half[part]
                )
                col, kk = _expand(depth)
                stop = entries + len(col)
                if stop > max_entries:
                    raise MeshTooLargeError.exceeded(
                        "wall-search grid entries (counted so far)", stop, max_entries, _GRID_HINT
                    )
                xyz = [None, None, None]
                xyz[a], xyz[b], xyz[k] = ia[col], ib[col], k0[col] + kk
                owner = t[f[col]]
                del col, kk, f, ia, ib, k0, depth
                key = (xyz[0] + self.dims[0] * (xyz[1] + self.dims[1] * xyz[2])) * _BINS
                key += normal_bin[owner]
                if packed:
                    keys[entries:stop] = (key << bits) | owner
                else:
                    keys[entries:stop], tris[entries:stop] = key, owner
                entries = stop
                del xyz, key, owner
        self.entries = entries
        keys = keys[:entries]
        if packed:
            keys.sort()
            self.tri = np.empty(entries, dtype=np.int32)
            for s in range(0, entries, _CHUNK):  # in pieces: no second full-size temporary
                self.tri[s : s + _CHUNK] = keys[s : s + _CHUNK] & ((1 << bits) - 1)
            keys >>= bits
        else:
            order = np.argsort(keys, kind="stable")
            self.tri = tris[:entries][order]
            keys = keys[order]
            del order, tris
        # the index: each group's key (cell * bins + bin) and where its facets start
        starts = [np.zeros(min(entries, 1), dtype=np.int32)]
        for s in range(1, entries, _CHUNK):
            e = min(s + _CHUNK, entries)
            starts.append((np.flatnonzero(keys[s:e] != keys[s - 1 : e - 1]) + s).astype(np.int32))
        starts = np.concatenate(starts)
        self.keys = keys[starts]
        self.starts = np.append(starts, np.int32(entries)).astype(np.int32)

    def _rasterise(self, tri, n, k, a, b, pad, side, half):
        """The cells of facets ``tri`` whose dominant axis is ``k``: ((facet, ia, ib) per
        column, (first k cell, cells) per column)."""
        g, origin = self.g, self.origin
        lo, hi = _lo_hi(tri, 1)
        c0 = np.floor((lo - pad - origin) / g).astype(np.int64)
        c1 = np.floor((hi + pad - origin) / g).astype(np.int64)
        v0 = tri[:, 0]
        # the outline seen along k, edge by edge: outward normals (a, b, k is right-handed)
        flat = tri[:, :, [a, b]] - v0[:, None, [a, b]]
        edge = np.roll(flat, -1, axis=1) - flat
        out = np.stack([edge[..., 1], -edge[..., 0]], axis=2) * np.sign(n[:, k])[:, None, None]
        # a column (centre c relative to v0) misses the outline if out . c > reach for an edge
        reach = np.einsum("tec,tec->te", out, flat) + side * np.abs(out).sum(axis=2)
        del flat, edge
        # rows of columns (fixed ib), then per row the interval of ia the outline lets in
        f, r = _expand(c1[:, b] - c0[:, b] + 1)
        ib = c0[f, b] + r
        cb = origin[b] + (ib + 0.5) * g - v0[f, b]
        first = c0[f, a].astype(np.float64)
        last = c1[f, a].astype(np.float64)
        shift = origin[a] + 0.5 * g - v0[f, a]  # ca = ia * g + shift
        for e in range(3):
            oa, ob = out[f, e, 0], out[f, e, 1]
            room = reach[f, e] - ob * cb  # oa * ca <= room
            with np.errstate(divide="ignore", invalid="ignore"):
                edge_ia = (room / oa - shift) / g
            last = np.where(oa > 0, np.minimum(last, np.floor(edge_ia + 1e-9)), last)
            first = np.where(oa < 0, np.maximum(first, np.ceil(edge_ia - 1e-9)), first)
            last = np.where((oa == 0) & (room < 0), first - 1, last)
        width = np.maximum(last - first + 1, 0).astype(np.int64)
        row, q = _expand(width)
        f, ib, cb = f[row], ib[row], cb[row]
        ia = first[row].astype(np.int64) + q
        del row, q, first, last, width, shift
        ca = origin[a] + (ia + 0.5) * g - v0[f, a]
        # the plane over the column: its height at the centre, +- half
        mid = v0[f, k] - (n[f, a] * ca + n[f, b] * cb) / n[f, k]
        low = np.maximum(mid - half[f], lo[f, k])
        high = np.minimum(mid + half[f], hi[f, k])
        k0 = np.floor((low - pad - origin[k]) / g).astype(np.int64)
        k1 = np.floor((high + pad - origin[k]) / g).astype(np.int64)
        return (f, ia, ib), (k0, np.maximum(k1 - k0 + 1, 0))

    def _linear(self, c: np.ndarray) -> np.ndarray:
        """The linear index of integer cell coordinates (..., 3), -1 outside the grid."""
        inside = ((c >= 0) & (c < self.dims)).all(axis=-1)
        c = np.where(inside[..., None], c, 0).astype(np.int64)
        cell = c[..., 0] + self.dims[0] * (c[..., 1] + self.dims[1] * c[..., 2])
        return np.where(inside, cell, -1)

    def cell_of(self, p: np.ndarray) -> np.ndarray:
        """The linear cell index of each point, -1 outside the grid."""
        return self._linear(np.floor((p - self.origin) / self.g))

    def cells_along(self, o: np.ndarray, d: np.ndarray, length: float):
        """(cells, enter), each (rays, w): the cells each segment from ``o`` along ``d`` over
        ``length`` passes through, in order (-1 where there are fewer), and how far along
        the segment enters each. The segment is cut where it crosses a cell face; the
        midpoint of each piece names its cell."""
        p0 = (o - self.origin) / self.g
        p1 = p0 + d * (length / self.g)
        most = int(np.floor(length / self.g)) + 1  # crossings per axis at most
        cuts = [np.zeros((len(o), 1)), np.ones((len(o), 1))]
        step = np.arange(1, most + 1)
        for k in range(3):
            a, b = p0[:, k], p1[:, k]
            plane = np.floor(np.minimum(a, b))[:, None] + step
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (plane - a[:, None]) / (b - a)[:, None]
            crossed = plane <= np.maximum(a, b)[:, None]
            cuts.append(np.where(crossed, np.clip(t, 0.0, 1.0), 1.0))
        cuts = np.sort(np.concatenate(cuts, axis=1), axis=1)
        mid = 0.5 * (cuts[:, 1:] + cuts[:, :-1])
        cells = np.zeros(mid.shape, dtype=np.int64)
        inside = cuts[:, 1:] > cuts[:, :-1]  # an empty piece: a padding cut, a corner
        scale = 1
        for k in range(3):
            c = np.floor(p0[:, k : k + 1] + (p1 - p0)[:, k : k + 1] * mid).astype(np.int64)
            inside &= (c >= 0) & (c < self.dims[k])
            cells += c * scale
            scale *= int(self.dims[k])
        cells[~inside] = -1
        return cells, cuts[:, :-1] * length

    def lookup(self, cell: np.ndarray, d: np.ndarray, cos_reach: np.ndarray):
        """The facets listed in each cell (-1: none) that a ray along ``d`` (one per cell) has
        to look at: those in the bins whose centre is within the bin's ``cos_reach`` of it.
        Returns (query, start, count) per group, in the order of the queries; the facets are
        ``self.tri[start:start + count]``."""
        q = np.flatnonzero(cell >= 0)
        none = np.zeros(0, dtype=np.int64)
        if not len(self.keys) or not len(q):
            return none, none, none
        c = cell[q]
        order = np.argsort(c, kind="stable")  # sorted queries keep the search in cache
        first = np.empty(len(q), dtype=np.int64)
        last = np.empty(len(q), dtype=np.int64)
        first[order] = np.searchsorted(self.keys, c[order] * _BINS)
        last[order] = np.searchsorted(self.keys, c[order] * _BINS + _BINS)
        which, local = _expand(last - first)
        group = first[which] + local
        q = q[which]
        b = self.keys[group] - cell[q] * _BINS
        dq = d[q]
        centre = _BIN_CENTRES[b]
        use = (
            dq[:, 0] * centre[:, 0] + dq[:, 1] * centre[:, 1] + dq[:, 2] * centre[:, 2]
            > cos_reach[b]
        )
        q, group = q[use], group[use]
        start = self.starts[group].astype(np.int64)
        return q, start, self.starts[group + 1] - start


def _row_layout(tri: np.ndarray, spacing: float):
    """Each triangle turned to start at its longest edge, with the points per row along that
    edge and the number of rows towards the opposite corner, about ``spacing`` apart."""
    e = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2)
    longest = np.argmax(e, axis=1)
    roll = (np.arange(3)[None, :] + longest[:, None]) % 3
    t = np.take_along_axis(tri, roll[:, :, None], axis=1)
    base = t[:, 1] - t[:, 0]
    length = np.linalg.norm(base, axis=1)
    height = np.linalg.norm(np.cross(base, t[:, 2] - t[:, 0]), axis=1) / np.maximum(length, 1e-300)
    n_a = np.ceil(length / spacing).astype(np.int64) + 1
    n_b = np.ceil(height / spacing).astype(np.int64) + 1
    return t, n_a, n_b


def _barycentric_points(tri: np.ndarray, spacing: float):
    """Points on each triangle about ``spacing`` apart, rows along its longest edge (so a
    long sliver costs what its area costs): (points, owner index)."""
    t, n_a, n_b = _row_layout(tri, spacing)
    owner, local = _expand(n_a * n_b)
    a = (local % n_a[owner]) / np.maximum(n_a[owner] - 1, 1)
    b = (local // n_a[owner]) / np.maximum(n_b[owner] - 1, 1)
    p0, p1, p2 = t[owner, 0], t[owner, 1], t[owner, 2]
    pts = (1 - b)[:, None] * ((1 - a)[:, None] * p0 + a[:, None] * p1) + b[:, None] * p2
    return pts, owner


def _moller_trumbore(o, d, v0, e1, e2):
    """Distance along each ray (o, d) to its paired triangle (corner v0, edges e1, e2), inf if
    it misses; each argument is three component arrays (x, y, z), since numpy runs faster on
    those than on (n, 3) rows."""
    (ox, oy, oz), (dx, dy, dz), (ax, ay, az), (bx, by, bz) = o, d, e1, e2
    px, py, pz = dy * bz - dz * by, dz * bx - dx * bz, dx * by - dy * bx
    det = ax * px + ay * py + az * pz
    good = np.abs(det) > 1e-14
    inv = 1.0 / np.where(good, det, 1.0)
    tx, ty, tz = ox - v0[0], oy - v0[1], oz - v0[2]
    u = (tx * px + ty * py + tz * pz) * inv
    del px, py, pz
    qx, qy, qz = ty * az - tz * ay, tz * ax - tx * az, tx * ay - ty * ax
    v = (dx * qx + dy * qy + dz * qz) * inv
    t = (bx * qx + by * qy + bz * qz) * inv
    hit = good & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
    return np.where(hit, t, np.inf)


def _exit_distance(o, d, tri):
    """Moller-Trumbore: distance along d from o to each paired triangle (inf if missed)."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    return _moller_trumbore(o.T, d.T, tri[:, 0].T, e1.T, e2.T)


class _WallSearch:
    """Rays cast inward against the grid, in bounded chunks; counts the work as it goes."""

    def __init__(self, tri, n, grid, search_mm, opposite, max_pairs, progress):
        self.tri, self.n, self.grid = tri, n, grid
        # the facets by component, for gathers by candidate (see _moller_trumbore)
        self.v0 = np.ascontiguousarray(tri[:, 0].T)
        self.e1 = np.ascontiguousarray((tri[:, 1] - tri[:, 0]).T)
        self.e2 = np.ascontiguousarray((tri[:, 2] - tri[:, 0]).T)
        self.nt = np.ascontiguousarray(n.T)
        self.search, self.opposite = search_mm, opposite
        self.max_pairs, self.progress = max_pairs, progress
        self.pairs = 0
        self.rays = 0
        # a bin can hold a facet facing against the ray (n_j . d > opposite) only if its
        # centre is within acos(opposite) + its radius of the ray: the others (the ray's own
        # surface among them) are not looked in at all
        reach = np.arccos(np.clip(opposite, -1.0, 1.0)) + _BIN_RADII
        self.cos_reach = np.where(reach < np.pi, np.cos(np.minimum(reach, np.pi)) - 1e-9, -2.0)

    def _count(self, pairs: int) -> None:
        self.pairs += pairs
        if self.pairs > self.max_pairs:
            raise MeshTooLargeError.exceeded(
                "ray-facet pairs of the wall search (counted so far)",
                self.pairs,
                self.max_pairs,
                "The mesh has very many facets close together: check it in parts.",
            )

    def cast(self, o, d):
        """The nearest exit along each ray (o, d) within the search length, inf if none."""
        best = np.full(len(o), np.inf)
        for s in range(0, len(o), _RAY_BATCH):
            e = min(s + _RAY_BATCH, len(o))
            self._batch(o[s:e], d[s:e], best[s:e])
            self.rays += e - s
            if self.progress is not None:
                self.progress(e, len(o))
        return best

    def _batch(self, o, d, best):
        g = self.grid
        cells, enter = g.cells_along(o, d, self.search)
        oT, dT = np.ascontiguousarray(o.T), np.ascontiguousarray(d.T)
        # cell by cell along the rays: a ray whose exit so far comes before the next cell is
        # done (a facet crossing it earlier is listed in an earlier cell), so in a dense part
        # most rays stop after a cell or two
        for w in range(cells.shape[1]):
            rays = np.flatnonzero((cells[:, w] >= 0) & (best > enter[:, w]))
            if not len(rays):
                continue
            q, start, count = g.lookup(cells[rays, w], d[rays], self.cos_reach)
            self._count(int(count.sum()))
            for part in _chunks(count, _CHUNK // 2):
                slot, local = _expand(count[part])
                cand = g.tri[start[part][slot] + local]
                ray = rays[q[part][slot]]
                del slot, local
                # only facets facing against the ray can be its wall's far side
                dt = [c[ray] for c in dT]
                keep = self.nt[0][cand] * dt[0] + self.nt[1][cand] * dt[1] > self.opposite - (
                    self.nt[2][cand] * dt[2]
                )
                if not keep.any():
                    continue
                cand, ray = cand[keep], ray[keep]
                t = _moller_trumbore(
                    [c[ray] for c in oT],
                    [c[keep] for c in dt],
                    [c[cand] for c in self.v0],
                    [c[cand] for c in self.e1],
                    [c[cand] for c in self.e2],
                )
                t[t > self.search] = np.inf
                first = np.flatnonzero(np.r_[True, ray[1:] != ray[:-1]])
                r = ray[first]
                best[r] = np.minimum(best[r], np.minimum.reduceat(t, first))

    def refine(self, facets, spacing, best, done=0):
        """The thinnest wall seen from points ``spacing`` apart over ``facets`` (the points of
        ``_barycentric_points``), each cast inward as in ``cast`` but no farther than ``best``
        (a longer exit cannot win): the wall, the point it is seen from (None if none is
        thinner than ``best``) and the number of points.

        The points of a facet share its direction, so their candidates are gathered once per
        facet: the facets listed in the cells of the box around the facet swept ``best``
        inward (a ray's exit lies in that prism, and a cell lists every facet in it), kept if
        they face against the ray, have a corner within reach and, projected along the ray,
        overlap the facet. Along one row of points the ray's barycentric coordinates on a
        candidate and its length are linear in the point's index, so the points that hit
        form an interval and the nearest exit is at one of its ends: each row costs one
        evaluation per candidate, not one per point, and gives the same minimum.
        """
        g, tri = self.grid, self.tri
        rot, n_a, n_b = _row_layout(tri[facets], spacing)
        rays = int((n_a * n_b).sum())
        d = -self.n[facets]
        sweep = np.concatenate([tri[facets], tri[facets] + best * d[:, None, :]], axis=1)
        low, high = _lo_hi(sweep, 1)
        c0 = np.floor((low - g.origin) / g.g).astype(np.int64)
        c1 = np.floor((high - g.origin) / g.g).astype(np.int64)
        del low, high
        del sweep
        c0, c1 = np.clip(c0, 0, g.dims - 1), np.clip(c1, 0, g.dims - 1)
        span = c1 - c0 + 1
        at, seen = None, 0
        for part in _chunks(span.prod(axis=1), _CHUNK // 8):
            fac = np.arange(part.start, part.stop)
            f, local = _expand(span[fac].prod(axis=1))
            f = fac[f]
            x = c0[f, 0] + local % span[f, 0]
            y = c0[f, 1] + (local // span[f, 0]) % span[f, 1]
            z = c0[f, 2] + local // (span[f, 0] * span[f, 1])
            del local
            # only the cells that reach into the slab the rays sweep (a slanted facet's box
            # holds many that do not): the cube's heights above the facet's plane
            xyz = np.stack([x, y, z], axis=1)
            h = np.einsum("ij,ij->i", g.origin + (xyz + 0.5) * g.g - tri[facets[f], 0], d[f])
            r = 0.5 * g.g * np.abs(d[f]).sum(axis=1) + 1e-6 * g.g
            near = (h + r >= 0) & (h - r <= best)
            f, x, y, z = f[near], x[near], y[near], z[near]
            q, start, count = g.lookup(x + g.dims[0] * (y + g.dims[1] * z), d[f], self.cos_reach)
            del x, y, z, xyz, h, r, near
            self._count(int(count.sum()))
            slot, local = _expand(count)
            cand = g.tri[start[slot] + local]
            i = f[q[slot]]
            del slot, local, start, count, q
            keep = np.einsum("ij,ij->i", self.n[cand], d[i]) > self.opposite
            key = np.sort(i[keep] * len(tri) + cand[keep])
            key = key[np.r_[True, key[1:] != key[:-1]]]  # each pair once
            i, cand = key // len(tri), key % len(tri)
            del key, keep
            keep = self._reachable(facets[i], cand, d[i], best)
            i, cand = i[keep], cand[keep]
            for sub in _chunks(n_b[i], _CHUNK // 4):
                found = self._rows(rot[i[sub]], n_a[i[sub]], n_b[i[sub]], d[i[sub]], cand[sub])
                if found is not None and found[0] < best:
                    best, at = found
            seen += int((n_a[fac] * n_b[fac]).sum())
            if self.progress is not None:
                self.progress(done + seen, done + rays)
        self.rays += rays
        return best, at, rays

    def _rows(self, rot, n_a, n_b, d, cand):
        """The nearest exit over rows of points (see ``refine``) of each facet ``rot`` (turned
        as by ``_row_layout``) through its paired facet ``cand``: (length, point) or None."""
        tri = self.tri[cand]
        e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        pvec = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, pvec)
        good = np.abs(det) > 1e-14
        inv = np.where(good, 1.0 / np.where(good, det, 1.0), 0.0)[:, None]
        # Moller-Trumbore's u, v, t are linear in the ray's origin o: (o - v0) . (U, V, W)
        uvw = np.stack([pvec * inv, np.cross(e1, d) * inv, np.cross(e1, e2) * inv], axis=1)
        base = np.einsum("kcj,kj->kc", uvw, rot[:, 0] - tri[:, 0])  # at the first corner
        along = np.einsum("kcj,kj->kc", uvw, rot[:, 1] - rot[:, 0])  # per unit of a
        up = np.einsum("kcj,kj->kc", uvw, rot[:, 2] - rot[:, 0])  # per unit of b
        del tri, e1, e2, pvec, uvw
        pair, row = _expand(n_b)
        b = row / np.maximum(n_b[pair] - 1, 1)
        step = (1.0 - b) / np.maximum(n_a[pair] - 1, 1)
        a0 = base[pair] + b[:, None] * up[pair]  # (u, v, t) at the row's first point
        a1 = step[:, None] * along[pair]  # and their change per point along the row
        eps = 1e-9  # a ray through an edge hits (as Moller-Trumbore's u >= 0 lets it)
        lo = np.zeros(len(pair))
        hi = (n_a[pair] - 1).astype(np.float64)
        for c0, c1 in (
            (a0[:, 0] + eps, a1[:, 0]),
            (a0[:, 1] + eps, a1[:, 1]),
            (1.0 + eps - a0[:, 0] - a0[:, 1], -a1[:, 0] - a1[:, 1]),
            (a0[:, 2] - 1e-9, a1[:, 2]),  # ahead of the origin, as in _exit_distance
        ):  # c0 + k c1 >= 0
            with np.errstate(divide="ignore", invalid="ignore"):
                bound = -c0 / c1
            lo = np.where(c1 > 0, np.maximum(lo, bound), lo)
            hi = np.where(c1 < 0, np.minimum(hi, bound), hi)
            hi = np.where((c1 == 0) & (c0 < 0), -1.0, hi)
        lo, hi = np.ceil(lo), np.floor(hi)
        ok = good[pair] & (lo <= hi)
        k = np.where(a1[:, 2] >= 0, lo, hi)  # the nearer end of the interval
        t = np.where(ok, a0[:, 2] + k * a1[:, 2], np.inf)
        self._count(len(t))
        if not len(t) or not np.isfinite(t.min()):
            return None
        j = int(np.argmin(t))
        p, r = pair[j], rot[pair[j]]
        a = k[j] / max(n_a[p] - 1, 1)
        point = (1 - b[j]) * ((1 - a) * r[0] + a * r[1]) + b[j] * r[2]
        return float(t[j]), point

    def _reachable(self, src, cand, d, reach):
        """Which pairs (facet ``src``, facet ``cand``) a ray from ``src`` along ``d`` can leave
        through within ``reach``: ``cand`` has a corner ahead of the facet's plane and one
        within reach, and the two overlap when projected along ``d`` (no separating axis)."""
        keep = np.zeros(len(src), dtype=bool)
        step = _CHUNK // 8
        for s in range(0, len(src), step):
            a, b, dd = self.tri[src[s : s + step]], self.tri[cand[s : s + step]], d[s : s + step]
            h = np.einsum("kvj,kj->kv", b - a[:, :1], dd)
            h_lo, h_hi = _lo_hi(h, 1)
            near = np.flatnonzero((h_hi > 1e-9) & (h_lo <= reach))
            a, b, dd = a[near], b[near], dd[near]
            # both triangles in a basis of the facet's plane (a projection along d)
            u = a[:, 1] - a[:, 0]
            u /= np.linalg.norm(u, axis=1)[:, None]
            basis = np.stack([u, np.cross(dd, u)], axis=2)  # (k, 3, 2)
            pa = np.einsum("kvj,kjc->kvc", a, basis)
            pb = np.einsum("kvj,kjc->kvc", b, basis)
            edges = np.concatenate([np.roll(pa, -1, axis=1) - pa, np.roll(pb, -1, axis=1) - pb], 1)
            axes = np.stack([-edges[..., 1], edges[..., 0]], axis=2)  # the 6 edge normals
            axes /= np.maximum(np.linalg.norm(axes, axis=2), 1e-300)[..., None]
            qa = np.einsum("kvc,kac->kav", pa, axes)
            qb = np.einsum("kvc,kac->kav", pb, axes)
            (a_lo, a_hi), (b_lo, b_hi) = _lo_hi(qa, 2), _lo_hi(qb, 2)
            gap = np.maximum(b_lo - a_hi, a_lo - b_hi)
            keep[s + near] = _lo_hi(gap, 1)[1] <= 1e-7
        return keep


def thinnest_wall(
    mesh,
    search_mm: float = 1.0,
    opposite: float = 0.5,
    fine_mm: float = 0.05,
    *,
    cell_mm: float | None = None,
    limits: CheckLimits = DEFAULT_LIMITS,
    progress=None,
) -> dict:
    """The thinnest wall measured on the mesh itself, by rays cast inward from its surface.

    A ray leaves the material through the far side of its wall; only facets facing roughly
    the other way (normals more than 120 degrees apart, ``opposite`` = 0.5) count as that far
    side, since at a convex edge a ray from a small facet would otherwise "exit" through its
    neighbour a hair away. First every facet's centroid casts a ray; then the facets within
    1.5x of the thinnest wall so found (the thinnest first, up to ``limits.fine_rays`` rays)
    cast again from points ``fine_mm`` apart over them, where the thinnest spot is (a hinge
    sits at a facet's edge, not at its centroid). Walls thicker than ``search_mm`` are
    reported as such.

    The rays look up the facets near them in a grid of ``cell_mm`` cells (``search_mm / 2``
    by default; see ``_FacetGrid``), so time and memory grow with the number of facets, not
    with its square. ``progress(done, total)``, if given, is called after each batch of rays;
    ``total`` grows once, by the fine pass's rays, when the first pass ends. Raises
    ``MeshTooLargeError`` past ``limits``. Returns the wall, where it is, and the work done
    (rays cast, grid entries, ray-facet pairs tested).
    """
    # our own float64 copy, not trimesh's cached `triangles` (which would stay in memory)
    tri = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces, dtype=np.int64)]
    if len(tri) > limits.triangles:
        raise MeshTooLargeError.exceeded("triangles", len(tri), limits.triangles)
    g = 0.5 * search_mm if cell_mm is None else float(cell_mm)
    with np.errstate(invalid="ignore", over="ignore"):  # non-finite facets are left out
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area2 = np.linalg.norm(n, axis=1)
        ok = (area2 > 1e-12) & np.isfinite(area2) & np.isfinite(tri).all(axis=(1, 2))
    n[ok] /= area2[ok, None]
    n[~ok] = 0.0
    result = {
        "thinnest_mm": float("inf"),
        "at": None,
        "rays": 0,
        "searched_mm": search_mm,
        "grid_entries": 0,
        "pairs": 0,
    }
    if not ok.any():
        return result
    grid = _FacetGrid(tri, n, ok, g, limits.grid_entries, area2)
    del area2
    result["grid_entries"] = grid.entries
    search = _WallSearch(tri, n, grid, search_mm, opposite, limits.pairs, progress)
    src = np.flatnonzero(ok)
    # rays in cell order: neighbouring rays look up neighbouring cells (cache-friendly)
    src = src[np.argsort(grid.cell_of(tri[src].mean(axis=1)), kind="stable")]
    cen = tri[src].mean(axis=1)
    t = search.cast(cen, -n[src])
    result.update(rays=search.rays, pairs=search.pairs)
    if not np.isfinite(t).any():
        return result
    i = int(np.argmin(t))
    best, at = float(t[i]), cen[i]
    # refine where it matters: the facets within 1.5x of the thinnest centroid wall, the
    # thinnest first, dense origins over them
    thin = np.flatnonzero(t <= min(search_mm, 1.5 * best))
    thin = thin[np.argsort(t[thin], kind="stable")]
    facets = src[thin]
    spacing = fine_mm
    _, n_a, n_b = _row_layout(tri[facets], spacing)
    if n_a[0] * n_b[0] > limits.fine_rays:  # one huge facet: coarser, not beyond the limit
        spacing *= float(np.sqrt(n_a[0] * n_b[0] / limits.fine_rays)) * 1.05
        _, n_a, n_b = _row_layout(tri[facets], spacing)
    keep = max(int(np.searchsorted(np.cumsum(n_a * n_b), limits.fine_rays, side="right")), 1)
    facets = facets[:keep]
    fine, fine_at, _ = search.refine(facets, spacing, best, done=len(src))
    if fine_at is not None:
        best, at = fine, fine_at
    result.update(
        thinnest_mm=best,
        at=[float(x) for x in at],
        rays=search.rays,
        pairs=search.pairs,
        fine_spacing_mm=spacing,
    )
    return result
