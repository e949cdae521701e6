"""Design maps: the cheap tier over a 2-D grid of two design parameters, as CSV rows and a PNG,
and a resumable sweep runner (in-process or on Dask) for any per-point function.

A map holds two of a, b, c (mm), pitch_z (mm) on a grid and the others fixed; each grid point
is evaluated by :func:`metagen.search.screen.evaluate` and reported as one row: validity,
printability, the thinnest hinge ligament, the buckling onset ``delta_b``, the self-contact
onset ``delta_c`` and the sign of the Poynting modulus ``G_n`` at one pre-compression
``delta`` (the paper's names). Rows never hold NaN: a missing value is an empty cell and the
row's ``reason`` says, per column, why it is empty.

:func:`run_sweep` is the runner for sweeps too long for one process: tasks (chunks of points,
each with a stable key) go to a Dask cluster, and each finished chunk's rows are appended to
the CSV as one block, so an interrupted file holds whole chunks only; run again, it skips the
chunks already there. The screen itself (a fraction of a millisecond a point) needs none of
this below ~1e5 points: :func:`map_table` evaluates in-process, a chunk at a time.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..design import PAPER, Design, PrinterProfile
from ..errors import ParameterError
from ..io import sweep
from ..io.sweep import Task, cell, iter_csv, read_csv, read_csv_text  # noqa: F401 (the map's API)
from ..model.params import PAPER_Y

AXES = ("a", "b", "c", "pitch_z")
UNITS = {"a": "", "b": "", "c": "mm", "pitch_z": "mm"}
# each axis's allowed values: a Design's own bounds for the field alone (the pairing rules,
# min s(u)/c and touching pores, vary over the grid: they are the map's invalid region)
AXIS_LIMITS = {  # (lo, hi, lo_open)
    "a": (-1.0, 1.0, False),
    "b": (-1.0, 1.0, False),
    "c": (0.0, 1000.0, True),
    "pitch_z": (0.0, 1000.0, True),
}
DEFAULT_RANGES = {"a": (-0.35, 0.0), "b": (0.0, 0.4), "c": (3.0, 6.0), "pitch_z": (8.0, 12.0)}
FIXED_KEYS = ("a", "b", "c", "pitch_z", "pores", "layers", "r_outer", "r_inner", "min_beam")
MAX_POINTS = 1_000_000
MIN_SPAN = 1e-6  # an axis narrower than this is one design (values are kept to 12 decimals)
DEFAULT_DELTA = 0.06
CHUNK_POINTS = 256  # grid points per task: ~0.2 s of screen, far above Dask's per-task cost
PARAMS = ("a", "b", "c", "pitch_z", "pores", "layers", "r_outer", "r_inner")
COLUMNS = (
    "chunk",
    "ix",
    "iy",
    *PARAMS,
    "delta",
    "valid",
    "invalid",
    "printable",
    "warning",
    "thinnest_mm",
    "delta_b",
    "delta_c",
    "G_n_sign",
    "extrapolation",
    "delta_b_band_lo",
    "delta_b_band_hi",
    "reason",
    "model",
)
SIGNS = {-1: "-", 0: "0", 1: "+"}


# ----------------------------------------------------------------------------- the grid
@dataclass(frozen=True, eq=False)
class Grid:
    """A 2-D grid: ``x`` (nx values of ``x_axis``) by ``y`` (ny of ``y_axis``), the other
    parameters in ``fixed`` (``min_beam``, mm, when it sets c). Points are numbered
    k = iy * nx + ix (rows of constant y)."""

    x_axis: str
    y_axis: str
    x: np.ndarray
    y: np.ndarray
    fixed: dict = field(default_factory=dict)

    @property
    def nx(self) -> int:
        return len(self.x)

    @property
    def ny(self) -> int:
        return len(self.y)

    def __len__(self) -> int:
        return self.nx * self.ny

    def candidates(self, lo: int = 0, hi: int | None = None) -> dict:
        """Points lo..hi as arrays of every parameter (c from min_beam where it is fixed),
        with their ``ix``, ``iy``."""
        k = np.arange(lo, len(self) if hi is None else min(hi, len(self)))
        ix, iy = k % self.nx, k // self.nx
        out = {"ix": ix, "iy": iy}
        for name in PARAMS:
            if name == self.x_axis:
                out[name] = self.x[ix]
            elif name == self.y_axis:
                out[name] = self.y[iy]
            else:
                out[name] = np.full(len(k), self.fixed[name])
        mb = self.fixed.get("min_beam")
        if mb is not None:
            out["c"] = c_for_min_beam(mb, out["pores"], out["r_outer"])
        return out

    def describe_fixed(self) -> str:
        """The fixed parameters, in words, for titles and summaries."""
        f = self.fixed
        parts = []
        if f.get("min_beam") is not None:
            parts.append(
                f"min_beam = {f['min_beam']:g} mm (c = {self.candidates(0, 1)['c'][0]:.4g} mm)"
            )
        for name in ("a", "b", "c", "pitch_z"):
            if name not in (self.x_axis, self.y_axis) and not (
                name == "c" and f.get("min_beam") is not None
            ):
                parts.append(f"{name} = {f[name]:g}{' mm' if UNITS[name] else ''}")
        parts.append(f"{f['pores']} pores x {f['layers']} layers")
        parts.append(f"r {f['r_inner']:g}..{f['r_outer']:g} mm")
        return ", ".join(parts)


def c_for_min_beam(min_beam, pores, r_outer):
    """c (mm) that makes the vertical mid-beam at the outer surface ``min_beam`` wide, as
    :class:`~metagen.design.Design` derives it."""
    return r_outer * np.tan(0.5 * (2.0 * np.pi / pores - min_beam / r_outer))


def _axis_values(name: str, rng, n: int, which: str) -> np.ndarray:
    lo, hi = (float(v) for v in rng)
    a_lo, a_hi, lo_open = AXIS_LIMITS[name]
    left = "(" if lo_open else "["
    allowed = f"{name} values in {left}{a_lo:g}, {a_hi:g}]{' mm' if UNITS[name] else ''}"
    if not (math.isfinite(lo) and math.isfinite(hi)) or not hi - lo >= MIN_SPAN:
        raise ParameterError(
            f"{which}_range",
            f"{lo:g}:{hi:g}",
            f"LO:HI with HI - LO at least {MIN_SPAN:g}, {allowed}",
        )
    if (lo <= a_lo if lo_open else lo < a_lo) or hi > a_hi:
        raise ParameterError(f"{which}_range", f"{lo:g}:{hi:g}", allowed)
    # 12 decimals: a grid from -0.37 to -0.05 in 9 steps holds -0.21 exactly
    return np.round(np.linspace(lo, hi, n), 12)


def _check_fixed(fixed: dict, axes: tuple[str, str]) -> dict:
    """The fixed parameters with the Design's defaults filled in, each checked on its own
    (the field's range as a Design has it)."""
    bad = set(fixed) - set(FIXED_KEYS)
    if bad:
        raise ParameterError("fixed", sorted(bad), "keys among " + ", ".join(FIXED_KEYS))
    for name in axes:
        if fixed.get(name) is not None:
            raise ParameterError(name, fixed[name], f"no fixed value: {name} is an axis of the map")
    given = {k: v for k, v in fixed.items() if v is not None}
    if "min_beam" in given and "c" in given:
        raise ParameterError(
            "c and min_beam", (given["c"], given["min_beam"]), "only one of them (min_beam sets c)"
        )
    if "min_beam" in given and "c" in axes:
        raise ParameterError("min_beam", given["min_beam"], "no value when c is an axis")
    d0 = Design()
    out = {k: getattr(d0, k) for k in PARAMS if k not in axes}
    out.update({k: v for k, v in given.items() if k != "min_beam"})
    # the fields that have ranges of their own: a Design with a tiny circular pore holds every
    # value a map can (the pores' shape and size vary over the map and are checked per point)
    probe = {k: out[k] for k in ("pores", "layers", "r_outer", "r_inner", "pitch_z") if k in out}
    try:
        Design(**probe, a=0.0, b=0.0, c=1e-3)
    except ParameterError as exc:
        if exc.name in probe:
            raise
    for name in ("a", "b", "c"):
        if name in out and name not in axes:
            lo, hi, lo_open = AXIS_LIMITS[name]
            v = out[name]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ParameterError(name, v, "a finite number")
            if (v <= lo if lo_open else v < lo) or v > hi:
                left = "(" if lo_open else "["
                raise ParameterError(
                    name, v, f"a value in {left}{lo:g}, {hi:g}]{' mm' if UNITS[name] else ''}"
                )
    if "min_beam" in given:
        mb = given["min_beam"]
        top = 2.0 * math.pi * out.get("r_outer", d0.r_outer) / out["pores"]
        if isinstance(mb, bool) or not isinstance(mb, (int, float)) or not 0.0 < mb < top:
            raise ParameterError(
                "min_beam",
                mb,
                f"a value in (0, {top:.4g}) mm (below the circumferential pitch "
                "2 pi r_outer / pores)",
            )
        out["min_beam"] = float(mb)
        out["c"] = float(c_for_min_beam(mb, out["pores"], out["r_outer"]))
    for k in ("pores", "layers"):
        out[k] = int(out[k])
    return out


def grid(
    x_axis: str = "a",
    x_range=None,
    y_axis: str = "b",
    y_range=None,
    nx: int = 41,
    ny: int = 41,
    fixed: dict | None = None,
) -> Grid:
    """The grid of two axes (any of a, b, c, pitch_z; ranges default to
    :data:`DEFAULT_RANGES`), the other parameters fixed (the Design's defaults where not
    given; ``min_beam`` sets c as a Design does). Raises :class:`ParameterError` naming the
    argument (``x_axis``, ``x_range``, ``nx``, a fixed field) for anything a map cannot hold."""
    for which, name in (("x", x_axis), ("y", y_axis)):
        if name not in AXES:
            raise ParameterError(f"{which}_axis", name, "one of " + ", ".join(AXES))
    if x_axis == y_axis:
        raise ParameterError("y_axis", y_axis, f"an axis other than x_axis ({x_axis})")
    for which, n in (("nx", nx), ("ny", ny)):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
            raise ParameterError(which, n, "an integer >= 2")
    if nx * ny > MAX_POINTS:
        raise ParameterError(
            "nx, ny", (nx, ny), f"at most {MAX_POINTS:,} points in all (this is {nx * ny:,})"
        )
    xs = _axis_values(x_axis, x_range or DEFAULT_RANGES[x_axis], nx, "x")
    ys = _axis_values(y_axis, y_range or DEFAULT_RANGES[y_axis], ny, "y")
    xs.setflags(write=False)
    ys.setflags(write=False)
    return Grid(x_axis, y_axis, xs, ys, _check_fixed(dict(fixed or {}), (x_axis, y_axis)))


# ----------------------------------------------------------------------------- the rows
def _reason(valid, model_ok, invalid, model_error, has_db, has_dc, q, theta_c, db, at) -> str:
    """Why a row's cells are empty, per column ('' when none is)."""
    if not valid:
        return (
            "thinnest_mm, delta_b, delta_c, G_n_sign, extrapolation: not a valid design "
            f"({invalid})"
        )
    if not model_ok:
        return f"delta_b, delta_c, G_n_sign: the model has no constants here ({model_error})"
    if not has_db:
        return (
            f"delta_b, delta_c: the column never buckles (2 k_b/(k a0^2) = {q:.3g} >= 1/4), "
            "so it has no twist buckling and its beams never tilt to contact"
        )
    if not has_dc:
        from ..model.predict import contact_reason

        return "delta_c: " + contact_reason(theta_c, db, at)
    return ""


def _bands(res) -> np.ndarray:
    """The 90 % band of delta_b (N, 2) from the surrogate's uncertainty
    (:func:`metagen.model.band.band_rows`), NaN where the model has none; the paper's own
    design (the paper's constants) has no band."""

    from ..model.band import band_rows
    from ..model.params import MM

    out = np.full((len(res), 2), np.nan)
    ok = np.flatnonzero(res.valid & res.model_ok & np.isfinite(res.delta_b))
    if not len(ok):
        return out
    a0 = res.pitch_z[ok] * MM
    ro, ri = res.r_outer[ok] * MM, res.r_inner[ok] * MM
    sd = {k: getattr(res, f"sd_{k}")[ok] for k in ("k", "kb", "theta_c", "r")}
    b = band_rows(
        res.k[ok],
        res.kb[ok],
        res.theta_c[ok],
        res.r_mm[ok] * MM,
        sd,
        a0,
        res.layers[ok] * a0,
        0.5 * (ro + ri),
        res.pores[ok],
        0.5 * math.pi * (ro**4 - ri**4),
        np.full(len(ok), PAPER_Y),
        res.toothed[ok],
    )["delta_b"]
    paper = np.all(np.stack([sd[k] == 0.0 for k in sd]), axis=0)
    b[paper] = np.nan
    out[ok] = b
    return out


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


def evaluate_points(
    grid: Grid,
    lo: int = 0,
    hi: int | None = None,
    *,
    delta: float = DEFAULT_DELTA,
    printer: PrinterProfile | None = None,
) -> list[dict]:
    """Rows for points lo..hi of ``grid`` (plain Python values, None where empty)."""
    from .screen import evaluate, gn_sign_at

    p = grid.candidates(lo, hi)
    res = evaluate(
        p["a"],
        p["b"],
        p["c"],
        pores=p["pores"],
        layers=p["layers"],
        pitch_z=p["pitch_z"],
        r_outer=p["r_outer"],
        r_inner=p["r_inner"],
        printer=printer,
    )
    sign = gn_sign_at(res, delta)
    band = _bands(res)
    rows = []
    for i in range(len(res)):
        valid, model_ok = bool(res.valid[i]), bool(res.model_ok[i])
        db, dc = _num(res.delta_b[i]), _num(res.delta_c[i])
        known = valid and model_ok
        row = {"chunk": None, "ix": int(p["ix"][i]), "iy": int(p["iy"][i])}
        for name in PARAMS:
            v = p[name][i]
            row[name] = int(v) if name in ("pores", "layers") else float(v)
        row.update(
            delta=float(delta),
            valid=valid,
            invalid=str(res.invalid[i]),
            printable=bool(res.printable[i]),
            warning=bool(res.warning[i]),
            thinnest_mm=_num(res.thinnest_mm[i]) if valid else None,
            delta_b=db if known else None,
            delta_c=dc if known and db is not None else None,
            G_n_sign=SIGNS[int(sign[i])] if known else None,
            extrapolation=bool(res.extrapolation[i]) if valid else None,
            delta_b_band_lo=_num(band[i, 0]) if known and db is not None else None,
            delta_b_band_hi=_num(band[i, 1]) if known and db is not None else None,
            model=model_stamp(),
            reason=_reason(
                valid,
                model_ok,
                str(res.invalid[i]),
                str(res.model_error[i]),
                db is not None,
                dc is not None,
                float(res.bending_ratio[i]),
                float(res.theta_c[i]),
                db,
                float(res.contact_compression[i]),
            ),
        )
        if row["delta_b_band_lo"] is None:
            row["reason"] = _band_reason(row["reason"], db is not None, float(res.sd_kb[i]))
        rows.append(row)
    return rows


def _band_reason(reason: str, has_db: bool, sd_kb: float) -> str:
    """The reason, with why delta_b's band is empty added."""
    if not has_db:
        why = "delta_b_band_lo, delta_b_band_hi: no delta_b to band"
    elif sd_kb == 0.0:
        why = "delta_b_band_lo, delta_b_band_hi: the paper's calibrated constants carry no band"
    else:
        why = (
            "delta_b_band_lo, delta_b_band_hi: more than a tenth of the band's draws never "
            "buckle, so the band is no band"
        )
    return f"{reason}; {why}" if reason else why


def tasks_for(grid: Grid, chunk_points: int = CHUNK_POINTS, **kw) -> list[Task]:
    """The grid as tasks of ``chunk_points`` consecutive points each, keyed 0, 1, ...; each
    task's payload is what :func:`screen_chunk` takes (``kw``: delta, printer)."""
    if isinstance(chunk_points, bool) or not isinstance(chunk_points, int) or chunk_points < 1:
        raise ParameterError("chunk_points", chunk_points, "an integer >= 1")
    n = len(grid)
    return [
        Task(str(j), (grid, lo, min(lo + chunk_points, n), kw), min(chunk_points, n - lo))
        for j, lo in enumerate(range(0, n, chunk_points))
    ]


def screen_chunk(payload) -> list[dict]:
    """One task of a screen map: its points' rows (a module-level function, so Dask's
    process workers can unpickle it)."""
    grid, lo, hi, kw = payload
    return evaluate_points(grid, lo, hi, **kw)


# ----------------------------------------------------------------------------- the FE tier
FE_COLUMNS = (*COLUMNS, "tier", "k_N_per_m", "kb_N_m")
FE_LEVELS = ("coarse", "default")


def _sign_in(regimes: list[dict], delta: float) -> str | None:
    for w in regimes:
        if w["from"] <= delta and (w["to"] is None or delta < w["to"]):
            return w["G_n_sign"]
    return None


def fe_points(grid: Grid, lo: int, hi: int, *, delta: float, printer, level: str) -> list[dict]:
    """Rows for points lo..hi with the model's constants from the FE tier: each valid point
    calibrated at mesh ``level`` (cached by design, so a rerun or a resumed sweep reads it),
    its fe-anchored constants fed to the screen's closed forms. A point the FE tier has no
    constants for (a mesh that fails, a contour without contact arms) keeps its validity and
    printability, and its onsets are empty with the FE tier's reason: no silent fall back to
    the mapping."""
    from ..calibration import params_for
    from ..errors import MetagenError
    from ..model.predict import screen

    tier = f"fe-anchored ({level} mesh)"
    rows = evaluate_points(grid, lo, hi, delta=delta, printer=printer)
    for r in rows:
        r.update(tier=tier, k_N_per_m=None, kb_N_m=None, model=model_stamp(fe=True))
        if not r["valid"] or "the model has no constants" in r["reason"]:
            continue  # not a design, or not one the model takes: nothing to calibrate
        d = Design(**{k: r[k] for k in PARAMS})
        try:
            p, _ = params_for(d, "fe-anchored", level=level)
        except MetagenError as exc:
            r.update(delta_b=None, delta_c=None, G_n_sign=None)
            r["reason"] = f"delta_b, delta_c, G_n_sign: the FE tier has none: {exc}"
            continue
        sc = screen([p])[0]
        r.update(
            k_N_per_m=p.k,
            kb_N_m=p.kb,
            delta_b=sc["delta_b"],
            delta_c=sc["delta_c"] if sc["delta_b"] is not None else None,
            G_n_sign=_sign_in(sc["regimes"], delta),
        )
        empty = [k for k in ("delta_b", "delta_c", "G_n_sign") if r[k] is None]
        why = "; ".join(sc["reasons"].get(k, "") for k in empty if sc["reasons"].get(k))
        r["reason"] = f"{', '.join(empty)}: {why}" if empty else ""
    return rows


def fe_chunk(payload) -> list[dict]:
    """One task of an FE map (module level, for Dask's process workers)."""
    grid, lo, hi, kw = payload
    return fe_points(grid, lo, hi, **kw)


def map_rows(
    grid: Grid,
    *,
    delta: float = DEFAULT_DELTA,
    printer: PrinterProfile | None = None,
    chunk_points: int = CHUNK_POINTS,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict]:
    """Every grid point's row, evaluated in this process, chunk by chunk (``progress(done,
    total)`` after each), keyed as :func:`tasks_for` keys them."""
    tasks = tasks_for(grid, chunk_points, delta=delta, printer=printer)
    rows = []
    for j, t in enumerate(tasks):
        for r in screen_chunk(t.payload):
            r["chunk"] = t.key
            rows.append(r)
        if progress is not None:
            progress(j + 1, len(tasks))
    return rows


def map_table(
    grid: Grid,
    *,
    delta: float = DEFAULT_DELTA,
    printer: PrinterProfile | None = None,
    chunk_points: int = CHUNK_POINTS,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[bytes, dict]:
    """:func:`map_rows` as the CSV's bytes and the (ny, nx) :func:`arrays`, chunk by chunk,
    holding no row longer than its chunk (a 1e6-point map in a few hundred MB)."""
    tasks = tasks_for(grid, chunk_points, delta=delta, printer=printer)
    A = empty_arrays(grid)
    parts = [csv_bytes([], COLUMNS)]
    for j, t in enumerate(tasks):
        rows = screen_chunk(t.payload)
        for r in rows:
            r["chunk"] = t.key
        fill(A, rows)
        parts.append(csv_bytes(rows, COLUMNS, header=False))
        if progress is not None:
            progress(j + 1, len(tasks))
    return b"".join(parts), A


@functools.lru_cache(maxsize=2)
def model_stamp(fe: bool = False) -> str:
    """Which model made a row: metagen's version and a digest of the surrogate (and the
    FE tier's version for an FE map), so a resumed sweep never mixes rows of two models."""
    import hashlib

    from .. import __version__
    from ..model.surrogate import digest

    blob = digest()
    if fe:
        from ..fe.cache import FE_VERSION

        blob += f" fe {FE_VERSION}"
    return f"metagen {__version__} {hashlib.sha256(blob.encode()).hexdigest()[:10]}"


def grid_check(
    grid: Grid, chunk_points: int = CHUNK_POINTS, delta: float = DEFAULT_DELTA, fe: bool = False
):
    """For :func:`run_sweep`'s resume: a function that raises where rows already in a CSV
    are not this grid's (another grid, other fixed values, another delta or chunking) or
    were made by another model (:func:`model_stamp`)."""

    def check(key: str, rows: list[dict]) -> None:
        lo = int(key) * chunk_points
        want = grid.candidates(lo, lo + len(rows))
        for i, r in enumerate(rows):
            expect = {n: cell(want[n][i]) for n in ("ix", "iy", *PARAMS)}
            expect["delta"] = cell(float(delta))
            expect["model"] = model_stamp(fe)
            for name, v in expect.items():
                if r.get(name) != v:
                    raise ParameterError(
                        "existing CSV",
                        f"chunk {key}: {name} = {r.get(name)}",
                        f"{name} = {v} as this sweep has it",
                        "The file is from another sweep: remove it, or write to another folder.",
                    )

    return check


# ----------------------------------------------------------------------------- CSV and sweeps
def csv_bytes(rows: Sequence[dict], columns: Sequence[str] = COLUMNS, header: bool = True) -> bytes:
    """Map rows as CSV (:func:`metagen.io.sweep.csv_bytes` with the map's columns)."""
    return sweep.csv_bytes(rows, columns, header)


def run_sweep(tasks, fn, csv_path, scheduler=None, progress=None, **kw):
    """:func:`metagen.io.sweep.run_sweep` with the map's columns (unless given)."""
    kw.setdefault("columns", COLUMNS)
    return sweep.run_sweep(tasks, fn, csv_path, scheduler, progress, **kw)


# ----------------------------------------------------------------------------- the arrays
FLOATS = ("c", "thinnest_mm", "delta_b", "delta_c", "delta_b_band_lo", "delta_b_band_hi")
FLAGS = ("valid", "printable", "warning", "extrapolation")
_TRUTH = {True: True, False: False, "true": True, "false": False, None: False, "": False}
_CODE = {"-": -1, "0": 0, "+": 1}


def empty_arrays(grid: Grid) -> dict:
    """(ny, nx) arrays for :func:`fill`: floats NaN, flags False, G_n_sign 0, known False."""
    shape = (grid.ny, grid.nx)
    out = {k: np.full(shape, np.nan) for k in FLOATS}
    out.update({k: np.zeros(shape, dtype=bool) for k in (*FLAGS, "known")})
    out["G_n_sign"] = np.zeros(shape, dtype=np.int8)
    return out


def fill(A: dict, rows) -> dict:
    """Put rows (values or CSV text cells) into the arrays at their (iy, ix): floats (NaN
    where empty), flags, G_n_sign as -1/0/+1 with ``known`` True where it has one."""
    for r in rows:
        j, i = int(r["iy"]), int(r["ix"])
        for k in FLOATS:
            v = r.get(k)
            if v is not None and v != "":
                A[k][j, i] = float(v)
        for k in FLAGS:
            A[k][j, i] = _TRUTH[r.get(k)]
        s = r.get("G_n_sign")
        if s is not None and s != "":
            A["G_n_sign"][j, i] = _CODE[s]
            A["known"][j, i] = True
    return A


def arrays(grid: Grid, rows) -> dict:
    """The rows as (ny, nx) arrays (see :func:`fill`)."""
    return fill(empty_arrays(grid), rows)


def paper_point(grid: Grid, tol: float = 1e-3) -> tuple[float, float] | None:
    """Where the paper's design (a = -0.21, b = 0.28, c = 4.7 mm, the Design's defaults
    otherwise) lies in the grid's plane, or None when the plane or its ranges miss it. The
    fixed values must match to ``tol`` (relative): c = 4.7002 mm from min_beam = 0.826 mm
    counts."""
    d0 = Design()
    want = {**{k: getattr(d0, k) for k in PARAMS}, **PAPER}
    for k, v in grid.fixed.items():
        if k in PARAMS and not math.isclose(v, want[k], rel_tol=tol, abs_tol=1e-12):
            return None
    x, y = want[grid.x_axis], want[grid.y_axis]
    if not (grid.x[0] <= x <= grid.x[-1] and grid.y[0] <= y <= grid.y[-1]):
        return None
    return x, y


def summary(grid: Grid, A: dict, delta: float) -> dict:
    """Counts, where G_n > 0 at delta, and the paper's cell (nearest grid point) if the
    plane holds it, from the map's :func:`arrays`: what the CLI prints and --json reports."""
    plus = A["known"] & (A["G_n_sign"] == 1)
    out = {
        "grid": {
            "x": {
                "axis": grid.x_axis,
                "from": float(grid.x[0]),
                "to": float(grid.x[-1]),
                "n": grid.nx,
            },
            "y": {
                "axis": grid.y_axis,
                "from": float(grid.y[0]),
                "to": float(grid.y[-1]),
                "n": grid.ny,
            },
            "fixed": dict(grid.fixed),
            "points": len(grid),
        },
        "delta": float(delta),
        "valid": int(A["valid"].sum()),
        "printable": int(A["printable"].sum()),
        "G_n_positive": int(plus.sum()),
        "G_n_positive_where": None,
        "paper": None,
    }
    if plus.any():
        jj, ii = np.nonzero(plus)
        out["G_n_positive_where"] = {
            grid.x_axis: [float(grid.x[ii.min()]), float(grid.x[ii.max()])],
            grid.y_axis: [float(grid.y[jj.min()]), float(grid.y[jj.max()])],
        }
    pp = paper_point(grid)
    if pp is not None:
        i = int(np.argmin(np.abs(grid.x - pp[0])))
        j = int(np.argmin(np.abs(grid.y - pp[1])))
        known = bool(A["known"][j, i])
        out["paper"] = {
            "exact": bool(grid.x[i] == pp[0] and grid.y[j] == pp[1]),
            grid.x_axis: float(grid.x[i]),
            grid.y_axis: float(grid.y[j]),
            **{k: _num(A[k][j, i]) for k in ("c", "delta_b", "delta_c")},
            "G_n_sign": SIGNS[int(A["G_n_sign"][j, i])] if known else None,
            "valid": bool(A["valid"][j, i]),
            "printable": bool(A["printable"][j, i]),
        }
    return out
