"""A design's geometric measures, computed once: the record the model's constants follow
from (the fitted mapping and the surrogate read these, never the contour one measure at a
time), with its array form for the batch screen and the maps.

Pure numpy on the contour's mathematics (:mod:`metagen.part.contour`); every room may
import it. The measures (per unit Young's modulus where they are stiffnesses):

- ``compliance``: the beams' axial compliance, the integral of dz / A(z) over one pitch of
  one column (1/mm), A the material of one sector between the walls;
- ``bending``: the hinge ligaments' w^3 measure (mm^3), from the vertical beam's hinge
  width at the outer surface;
- ``notch``: the notch-hinge measure t^2.5 / sqrt(R_n) with the depth integral (mm^3);
  it follows the contour's curvature at the lobe's tip, which switches lobes, so it steps;
  the fitted laws used it, the surrogate does not;
- ``closing``: the throat over the lobe, min s / max s (how far the pore can close);
- ``hinge_mm``: the vertical beam's hinge width at the outer surface (mm).

And the contact geometry the FE tier measures on the contour (:func:`contact_rows`: theta_c
and the arm r), with the teeth test it rests on (:func:`toothed_rows`), vectorised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .contour import curvature, hinge_gaps, lobe_tip, s_of_u

# designs per block of a shared compliance grid (chosen when the grid was 121 x 161 points and
# 96 spilled the cache; the quarter grid is 81 x 61)
CHUNK = 32


GROUPS = 48  # one-design grids computed together (81 x 61 points each)


def compliance_rows(a, b, c, pores, r_outer, r_inner, pitch_z) -> np.ndarray:
    """The beams' axial compliance (see the module docstring) of N designs. The sampling
    grid depends on the pore count, the radii and the pitch only, so candidates sharing those
    share its angles and cosines, and each costs a few multiply-adds a grid point (the
    operations of :func:`metagen.part.contour.s_of_u`); designs with a grid of their own (a
    search with the pitch free) have theirs made GROUPS at a time."""
    a, b, c = (np.asarray(v, dtype=float) for v in (a, b, c))
    out = np.empty(len(a))
    key = np.stack([pores, r_outer, r_inner, pitch_z], axis=1).astype(float)
    groups, inverse = np.unique(key, axis=0, return_inverse=True)
    # each group's members, by one sort
    by_group = np.argsort(inverse.ravel(), kind="stable")
    starts = np.searchsorted(inverse.ravel()[by_group], np.arange(len(groups) + 1))
    sizes = np.diff(starts)
    for gi in np.flatnonzero(sizes > 1):
        members = by_group[starts[gi] : starts[gi + 1]]
        g = _Grids(*groups[gi : gi + 1].T)
        for lo in range(0, len(members), CHUNK):
            m = members[lo : lo + CHUNK]
            coef = np.stack([c[m], c[m] * a[m], c[m] * b[m]], axis=1)
            S = (coef @ g.basis[0]).reshape(len(m), *g.radius.shape[1:])
            out[m] = g.compliance(g.radius[0] >= S, 0)
    alone = np.flatnonzero(sizes == 1)
    for lo in range(0, len(alone), GROUPS):
        gi = alone[lo : lo + GROUPS]
        m = by_group[starts[gi]]
        g = _Grids(*groups[gi].T)
        coef = np.stack([c[m], c[m] * a[m], c[m] * b[m]], axis=1)[:, None, :]
        S = (coef @ g.basis).reshape(g.radius.shape)
        out[m] = g.compliance(g.radius >= S, slice(None))
    return out


class _Grids:
    """The sampling grids of G designs' beams (arrays of G pore counts, radii, pitches) for
    :func:`compliance_rows`: the quarter grid's radius and contour basis, and the matrix
    taking a sector's material angles on the zeta grid to its areas on the z grid."""

    def __init__(self, n, R, ri, p):
        n, R, ri, p = (np.asarray(v, dtype=float)[:, None] for v in (n, R, ri, p))
        self.n = n
        psi = np.linspace(-math.pi / n, math.pi / n, 121, axis=1)[..., 0]
        zeta = np.linspace(-0.5 * p / ri, 0.5 * p / ri, 161, axis=1)[..., 0]
        self.n_psi = psi.shape[1]
        # The contour and the radius are even in psi and in zeta, and both grids are odd in
        # length with 0 in the middle, so only the quarter psi >= 0, zeta >= 0 is sampled
        # and compared: a quarter of the work for the same counts. (zeta, psi): the angle
        # psi, summed over below, on the contiguous axis
        mz, mp = zeta.shape[1] // 2, psi.shape[1] // 2
        x = (R * np.tan(psi[:, mp:]))[:, None, :]
        y = zeta[:, mz:, None] * np.hypot(R[:, :, None], x)
        self.radius = np.hypot(x, y)
        # s(u) = c (1 + a (cos 4u - 1) + b (cos 8u - 1)) with cos 4u and cos 8u from
        # cos^2 u = x^2 / radius^2 (Chebyshev's polynomials: no arctan2, no cosine), and one
        # matrix product gives every member's contour radius at every grid point
        r2 = self.radius * self.radius
        cos2 = np.divide(x * x, r2, out=np.ones_like(r2), where=r2 > 0)  # u = 0 at the origin
        c4 = 8.0 * cos2 * (cos2 - 1.0)  # cos 4u - 1
        c8 = 2.0 * c4 * (c4 + 2.0)  # cos 8u - 1 = 2 (cos 4u - 1)(cos 4u + 1)
        G = len(n)
        self.basis = np.stack([np.ones_like(c4), c4, c8], axis=1).reshape(G, 3, -1)
        rho = np.linspace(ri, R, 17, axis=1)  # (G, 17, 1)
        self.z = np.linspace(-0.5 * p, 0.5 * p, 161, axis=1)[..., 0]  # (G, 161)
        nz = self.z.shape[1]
        # the sector's angle at (rho, z) is the tabulated one at zeta = z / rho, linearly
        # interpolated, and the area at z its trapezoidal integral over rho: both linear in
        # the tabulated angles and the same for every member of a grid, so one matrix
        # (zeta, z) takes a member's angles to its areas
        t = (self.z[:, None, :] / rho - zeta[:, :1, None]) / (
            zeta[:, 1:2, None] - zeta[:, :1, None]
        )
        i0 = np.clip(np.floor(t).astype(np.intp), 0, zeta.shape[1] - 2)
        w = t - i0
        dr = np.diff(rho[:, :, 0], axis=1)
        zero = np.zeros((G, 1))
        trap = np.concatenate([dr, zero], axis=1) / 2.0 + np.concatenate([zero, dr], axis=1) / 2.0
        weight = (trap * rho[:, :, 0])[:, :, None]
        zi = np.arange(nz)
        base = (np.arange(G) * zeta.shape[1] * nz)[:, None, None]
        # a bincount of each grid's two sets of terms, in np.add.at's order
        cells = np.concatenate([base + i0 * nz + zi, base + (i0 + 1) * nz + zi], axis=1)
        terms = np.concatenate([weight * (1.0 - w), weight * w], axis=1)
        self.to_area = np.bincount(
            cells.ravel(), terms.ravel(), minlength=G * zeta.shape[1] * nz
        ).reshape(G, zeta.shape[1], nz)

    def compliance(self, solid, grids) -> np.ndarray:
        """The compliance of designs whose quarter grids' material is ``solid`` (D, 81, 61),
        on the grid ``grids`` (an index: one for all D) or the grids (a slice: one each)."""
        count = 2 * np.count_nonzero(solid[:, :, 1:], axis=2) + solid[:, :, 0]
        count = np.concatenate([count[:, :0:-1], count], axis=1)  # zeta < 0 mirrored
        material = count * (2.0 * math.pi / self.n[grids] / self.n_psi)
        if isinstance(grids, int):  # one grid: a matrix product (the same bits as one each)
            area = material @ self.to_area[grids]
        else:
            area = (material[:, None, :] @ self.to_area[grids])[:, 0, :]
        return np.trapezoid(1.0 / np.maximum(area, 1e-9), self.z[grids], axis=-1)


def notch_measure(t, u, a, b, c, r_outer, r_inner):
    """The notch-hinge measure from the outer vertical hinge's width
    ``t`` and the lobe's tip ``u`` (floats or arrays)."""
    curv = curvature(u, a, b, c)
    r_n = 1.0 / np.maximum(curv, 1e-12)
    ro, ri = r_outer, r_inner
    return t**2.5 / np.sqrt(r_n) * (ro**3 - ri**3) / (3.0 * ro * ro)


def closing_rows(a, b, c) -> np.ndarray:
    """The throat over the lobe, min s / max s, of N designs."""
    u = np.linspace(0.0, math.pi / 4.0, 2001)[None, :]
    s = s_of_u(u, a[:, None], b[:, None], c[:, None])
    return s.min(axis=1) / s.max(axis=1)


def bending_measure(w_out, r_outer, r_inner, pitch_z):
    """The hinges' w^3 measure from the outer vertical hinge's
    width (floats or arrays)."""
    return (w_out / r_outer) ** 3 * (r_outer**4 - r_inner**4) / 4.0 / pitch_z


class RowMemo:
    """A pure function of N rows of float columns, its results kept by input row: a row seen
    before (to the bit) is not computed again. Repeated searches in one process (the
    verified bench's targets, the API in a loop) share most of their candidates: over the
    search's tests half the rows were repeats. Bounded: past ``limit`` rows it starts over.
    Safe to share between threads (a threaded Dask worker): a call reads one snapshot of the
    store, and starting over replaces the store rather than emptying it under a reader."""

    def __init__(self, fn, limit: int = 200_000):
        self.fn, self.limit, self.store, self.names = fn, limit, {}, None

    def __call__(self, *cols):
        X = np.stack(np.broadcast_arrays(*(np.atleast_1d(np.asarray(c, float)) for c in cols)), 1)
        keys = [r.tobytes() for r in X]
        store = self.store
        todo = [i for i, k in enumerate(keys) if k not in store]
        if len(todo) == len(keys):  # nothing known (the first call, or no rows)
            got = self.fn(*X.T)
            self._remember(store, dict(zip(keys, self._rows(got), strict=True)))
            return got
        new = {}
        if todo:
            new = dict(zip([keys[i] for i in todo], self._rows(self.fn(*X[todo].T)), strict=True))
        rows = [new[k] if k in new else store[k] for k in keys]
        out = {n: np.array([r[j] for r in rows]) for j, n in enumerate(self.names)}
        self._remember(store, new)
        return out if self.names != [""] else out[""]

    def clear(self) -> None:
        """Forget every row (a benchmark's repeat measures the computation, not the memo)."""
        self.store = {}

    def _rows(self, got):
        named = got if isinstance(got, dict) else {"": got}
        self.names = list(named)
        return zip(*named.values(), strict=True)

    def _remember(self, store, new):
        if len(store) + len(new) > self.limit:
            self.store = new  # a new store; readers of the old one keep theirs
        else:
            store.update(new)


def feature_rows(a, b, c, pores, r_outer, r_inner, pitch_z, hinge_mm, tip) -> dict:
    """The measures of N designs (arrays) from their outer vertical hinge widths and lobe
    tips (the batch computes both vectorised; :meth:`Features.of` from the contour)."""
    return {
        "compliance": COMPLIANCE(a, b, c, pores, r_outer, r_inner, pitch_z),
        "bending": bending_measure(hinge_mm, r_outer, r_inner, pitch_z),
        "notch": notch_measure(hinge_mm, tip, a, b, c, r_outer, r_inner),
        "closing": closing_rows(a, b, c),
        "hinge_mm": np.asarray(hinge_mm, dtype=float),
    }


@dataclass(frozen=True)
class Features:
    """One design's geometric measures (see the module docstring), with the design fields
    the constants also depend on directly."""

    a: float
    b: float
    c: float
    pitch_z: float
    pores: int
    layers: int
    r_outer: float
    r_inner: float
    compliance: float
    bending: float
    notch: float
    closing: float
    hinge_mm: float

    @classmethod
    def of(cls, design) -> Features:
        """The record of a :class:`~metagen.design.Design` (the batch's arithmetic on one row,
        so the two agree to round-off)."""
        d = design
        t = hinge_gaps(d.a, d.b, d.c, d.pores, d.r_outer, d.pitch_z, d.r_outer)[0]
        u = lobe_tip(d.a, d.b, d.c)
        one = [np.array([v], dtype=float) for v in (d.a, d.b, d.c, d.pores, d.r_outer, d.r_inner)]
        rows = feature_rows(*one, np.array([d.pitch_z]), np.array([t]), np.array([u]))
        return cls(
            a=d.a,
            b=d.b,
            c=d.c,
            pitch_z=d.pitch_z,
            pores=d.pores,
            layers=d.layers,
            r_outer=d.r_outer,
            r_inner=d.r_inner,
            **{k: float(v[0]) for k, v in rows.items()},
        )

    def arrays(self) -> dict:
        """The record as length-1 arrays (the batch's form)."""
        return {k: np.array([v]) for k, v in self.__dict__.items()}


TEETH_SAMPLES = 4000  # points of the quarter contour the teeth are found on (as the FE data)


def toothed_rows(a, b, c, r_outer, samples: int = TEETH_SAMPLES) -> np.ndarray:
    """Whether each contour has teeth, the innermost points on either side of the lobe
    strictly between the lobe's tip and the beams' middles, on the unrolled outer surface:
    the contact arms the model's self-contact needs. Without them the walls meet only as
    the pore closes flat, which the spring model does not describe
    (:func:`metagen.fe.contact.contact_geometry` measures the arms where they exist)."""
    a, b, c, R = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (a, b, c, r_outer))
    a, b, c, R = np.broadcast_arrays(a, b, c, R)
    grid = _QuarterGrid(samples)
    out = np.zeros(len(a), dtype=bool)
    for lo in range(0, len(a), 512):
        sl = slice(lo, lo + 512)
        out[sl] = grid.landmarks(a[sl, None], b[sl, None], c[sl, None], R[sl, None])[-1]
    return out


class _QuarterGrid:
    """The quarter contour's fixed parameter grid (u in [0, pi/2]) and its trigonometry."""

    STRIDE = 8  # the coarse pass of :meth:`landmarks` takes every STRIDE-th point

    def __init__(self, samples: int):
        self.samples = samples
        u = np.linspace(0.0, 0.5 * math.pi, samples)
        self.cos4, self.cos8, self.cu, self.su = np.cos(4 * u), np.cos(8 * u), np.cos(u), np.sin(u)
        self.nq = int((u <= 0.25 * math.pi).sum())
        coarse = np.r_[np.arange(0, samples, self.STRIDE), self.nq - 1, self.nq, samples - 1]
        self.coarse = np.unique(coarse)

    def points(self, A, B, C, RR, cols=None):
        """Rows' unrolled outer-surface points (X, Z) on the grid (or on its columns
        ``cols``, an index array broadcasting against the rows)."""
        at = slice(None) if cols is None else cols
        s = C * ((1.0 - (A + B)) + A * self.cos4[at] + B * self.cos8[at])  # s_of_u
        x, y = s * self.cu[at], s * self.su[at]
        # surface_points at rho = R (a square root, not hypot: a third of its cost)
        return RR * np.arctan(x / RR), y * RR / np.sqrt(RR * RR + x * x)

    def landmarks(self, A, B, C, RR):
        """Rows' hinge index i_h (where X peaks, the lobe's closest approach to the beam's
        mid-line), the teeth's ia and ib (the innermost points on either side of the lobe)
        and whether both teeth lie strictly between the lobe's tip and the beams' middles.

        Each extremum is found on every STRIDE-th point first, then on every point within
        two coarse steps of the coarse one and of the best coarse point beyond those (two
        near-equal peaks, the lobe's tip and the hinge, do occur): the full grid's indices
        on 400 000 random designs over the search box, 5.5x faster."""
        X, Z = self.points(A, B, C, RR, self.coarse)
        rad2 = X * X + Z * Z
        span = np.arange(-2 * self.STRIDE, 2 * self.STRIDE + 1)
        found = []
        for peak, lo, hi in ((True, 0, self.samples), (False, 0, self.nq), (False, self.nq, None)):
            hi = self.samples if hi is None else hi
            at = self.coarse[(self.coarse >= lo) & (self.coarse < hi)]
            v = X[:, np.searchsorted(self.coarse, at)]
            v = v if peak else -rad2[:, np.searchsorted(self.coarse, at)]
            first = np.argmax(v, axis=1)
            v = np.where(np.abs(at[None, :] - at[first][:, None]) <= 2 * self.STRIDE, -np.inf, v)
            second = np.argmax(v, axis=1)
            cols = np.concatenate([at[first][:, None] + span, at[second][:, None] + span], axis=1)
            cols = np.clip(cols, lo, hi - 1)
            Xf, Zf = self.points(A, B, C, RR, cols)
            j = np.argmax(Xf, axis=1) if peak else np.argmin(Xf * Xf + Zf * Zf, axis=1)
            found.append(np.take_along_axis(cols, j[:, None], 1)[:, 0])
        i_h, ia, ib = found
        toothed = (ia > 0) & (ia < i_h) & (i_h < ib) & (ib < self.samples - 1)
        return i_h, ia, ib, toothed


CONTACT_SAMPLES = 500  # the moving wall's points in the bisection (the FE tier: 4000)
CONTACT_BISECTIONS = 22  # halvings of the right angle: the tilt to 4e-7 rad
_WALL_GRID = 1024  # the facing wall's radius tabulated on this many angles
END_WINDOW = 64  # points of the moving wall's end by the hinge kept at full resolution


def contact_rows(a, b, c, pores, r_outer, samples: int = CONTACT_SAMPLES) -> dict:
    """The contact tilt theta_c (rad) and arm r (mm) of N contours, vectorised: the
    construction of :func:`metagen.fe.contact.contact_geometry` (the vertical beam's wall
    turned rigidly about its hinge until it first crosses the horizontal beam's, on the
    unrolled outer surface; the walls near the hinge left out), with the facing wall's
    radius tabulated on a uniform grid of angles about the pore's centre and the arm taken
    at the deepest point across at first contact. NaN where the contour has no teeth or the
    walls do not meet below a right angle; ``toothed``: :func:`toothed_rows`. theta_c within
    2e-5 rad and r within 0.6 % of the FE tier's 4000-point construction at the default
    ``samples`` (tests/test_contact_rows.py)."""
    a, b, c, n, R = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (a, b, c, pores, r_outer))
    a, b, c, n, R = np.broadcast_arrays(a, b, c, n, R)
    theta = np.full(len(a), np.nan)
    arm = np.full(len(a), np.nan)
    toothed = np.zeros(len(a), dtype=bool)
    quarter = _QuarterGrid(TEETH_SAMPLES)
    for lo in range(0, len(a), 128):
        rows = np.arange(lo, min(lo + 128, len(a)))
        i_h, ia, ib, has = quarter.landmarks(*(v[rows, None] for v in (a, b, c, R)))
        toothed[rows] = has
        if not has.any():
            continue
        rows = rows[has]
        X, Z = quarter.points(*(v[rows, None] for v in (a, b, c, R)))
        w = _Walls(X, Z, i_h[has], ia[has], ib[has], R[rows] * math.pi / n[rows], samples)
        meets = w.crossed(np.full(len(rows), 0.5 * math.pi))
        if not meets.any():
            continue
        rows, w = rows[meets], w.take(meets)  # walls that never meet: no bisection
        lo_t, hi_t = np.zeros(len(rows)), np.full(len(rows), 0.5 * math.pi)
        for _ in range(CONTACT_BISECTIONS):
            mid = 0.5 * (lo_t + hi_t)
            crossed = w.crossed(mid)
            hi_t, lo_t = np.where(crossed, mid, hi_t), np.where(crossed, lo_t, mid)
        dep, mx, mz = w.depth(hi_t)
        deepest = np.argmax(dep, axis=1)[:, None]
        theta[rows] = hi_t
        arm[rows] = np.hypot(
            np.take_along_axis(mx, deepest, 1)[:, 0] - w.hx,
            np.take_along_axis(mz, deepest, 1)[:, 0] - w.hz,
        )
    return {"theta_c": theta, "arm_mm": arm, "toothed": toothed}


def _direction(x, z):
    """The direction of (x, z) about the pore's centre as the 'diamond angle': a monotone
    function of the polar angle on (-pi, pi] (the same order and cut as arctan2), with
    values in (-2, 2], at a quarter of arctan2's cost."""
    q = z / (np.abs(x) + np.abs(z))
    return np.where(x >= 0.0, q, np.copysign(2.0, z) - q)


class _Walls:
    """Toothed rows' two walls for :func:`contact_rows`: the landmarks (hinge, teeth) and
    the facing wall on the FE tier's 4000 points, the moving wall (which the bisection
    turns) on every stride-th of them plus the END_WINDOW next to its end by the hinge.
    The facing wall's radius is tabulated against the direction about the pore's centre
    (:func:`_direction`, uniform in it)."""

    def __init__(self, X, Z, i_h, ia, ib, hx, samples):
        idx = np.arange(X.shape[1])[None, :]
        self.hx, self.hz = hx, np.take_along_axis(Z, i_h[:, None], 1)[:, 0]
        dist2 = (X - self.hx[:, None]) ** 2 + (Z - self.hz[:, None]) ** 2
        near2 = 0.25 * np.minimum(
            np.take_along_axis(dist2, ia[:, None], 1), np.take_along_axis(dist2, ib[:, None], 1)
        )
        moving = (idx <= i_h[:, None]) & (dist2 > near2)
        fixed = (idx > i_h[:, None]) & (dist2 > near2)
        # the facing wall r(direction) on a uniform grid of directions, a sort and an
        # interpolation a row (a global sort was 4x slower)
        self.wall = np.empty((len(X), _WALL_GRID))
        self.amin, self.amax = np.empty(len(X)), np.empty(len(X))
        # every row's facing points at once (directions and radii elementwise), then a sort
        # and an interpolation a row on its slice
        xf, zf = X[fixed], Z[fixed]
        af_all, rf_all = _direction(xf, zf), np.sqrt(xf * xf + zf * zf)
        ends = np.concatenate([[0], np.cumsum(fixed.sum(axis=1))])
        ramp = np.arange(_WALL_GRID, dtype=float)
        for i in range(len(X)):
            af, rf = af_all[ends[i] : ends[i + 1]], rf_all[ends[i] : ends[i + 1]]
            o = np.argsort(af)
            lo, hi = af[o[0]], af[o[-1]]
            self.amin[i], self.amax[i] = lo, hi
            # np.linspace(lo, hi, _WALL_GRID) by its own arithmetic, without its overhead
            grid = ramp * ((hi - lo) / (_WALL_GRID - 1)) + lo
            grid[-1] = hi
            self.wall[i] = np.interp(grid, af[o], rf[o])
        self.wall2 = self.wall * self.wall
        # the moving wall (up to the hinge) on every stride-th point, and on every point
        # next to its end by the hinge (the walls left out there), where it mostly first
        # meets the facing wall: strided, that end missed the contact by up to 0.01 rad
        stride = max(1, X.shape[1] // samples)
        cols = np.arange(0, int(i_h.max()) + 1, stride)[None, :].repeat(len(X), 0)
        end = np.where(moving, idx, 0).max(axis=1)
        ends = np.clip(end[:, None] - np.arange(END_WINDOW), 0, X.shape[1] - 1)
        cols = np.concatenate([cols, ends], axis=1)
        self.dX = np.take_along_axis(X, cols, 1) - self.hx[:, None]
        self.dZ = np.take_along_axis(Z, cols, 1) - self.hz[:, None]
        self.moving = np.take_along_axis(moving, cols, 1)

    def take(self, keep) -> _Walls:
        """The walls of the rows ``keep`` (a mask or indices)."""
        out = object.__new__(_Walls)
        out.__dict__ = {k: v[keep] for k, v in self.__dict__.items()}
        return out

    def _turned(self, t):
        """The moving points turned by t about the hinge, where they lie over the facing
        wall, and the wall's radius table read at their directions (indices, weights)."""
        ct, st = np.cos(t)[:, None], np.sin(t)[:, None]
        mx = self.hx[:, None] + ct * self.dX + st * self.dZ
        mz = self.hz[:, None] - st * self.dX + ct * self.dZ
        am = _direction(mx, mz)
        amin, amax = self.amin[:, None], self.amax[:, None]
        over = self.moving & (am >= amin) & (am <= amax)
        g = (am - amin) / (amax - amin) * (_WALL_GRID - 1)
        # truncation is the floor where g >= 0; below, the point is not over the wall.
        # Clipped before the cast (the same indices: g < 0 and g > the last cell clip to the
        # ends either way), fmax / fmin taking NaN to 0 as nan_to_num did, without its copy
        g0 = np.fmin(np.fmax(g, 0.0), _WALL_GRID - 2).astype(np.intp)
        f = g - g0
        g0 += (np.arange(len(g0)) * _WALL_GRID)[:, None]  # into the flattened table
        return mx, mz, over, g0, f

    def crossed(self, t):
        """Whether any moving point lies beyond the facing wall at tilts t (radii squared:
        the sign of the depth without a square root)."""
        mx, mz, over, g0, f = self._turned(t)
        w2 = self.wall2.ravel()
        r2 = w2[g0] * (1.0 - f) + w2[g0 + 1] * f
        return (over & (mx * mx + mz * mz > r2)).any(axis=1)

    def depth(self, t):
        """How far each moving point lies beyond the facing wall at tilts t (-inf where it
        is not over the wall), and the turned points."""
        mx, mz, over, g0, f = self._turned(t)
        w = self.wall.ravel()
        r = w[g0] * (1.0 - f) + w[g0 + 1] * f
        return np.where(over, np.sqrt(mx * mx + mz * mz) - r, -np.inf), mx, mz


COMPLIANCE = RowMemo(compliance_rows)  # what the screen calls: computed once a row
CONTACT = RowMemo(contact_rows)
