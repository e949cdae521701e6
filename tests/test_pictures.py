"""The pictures: the part's render and every chart, on small synthetic inputs (quick)."""

from __future__ import annotations

import io
import math
import subprocess
import sys
import warnings

import numpy as np
import pytest
from PIL import Image

from metagen.io import plots
from metagen.io.render import _font, _view_basis, render_png

PNG = b"\x89PNG\r\n\x1a\n"
NAN = float("nan")


def _image(png: bytes) -> np.ndarray:
    assert png[:8] == PNG
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def _tube(r_out=12.5, r_in=7.5, height=50.0, sides=48):
    """A closed thick-walled tube (outer skin, bore, two end rings), base at z = 0."""
    t = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    ring = [(r, z) for z in (0.0, height) for r in (r_out, r_in)]
    v = np.array([(r * np.cos(a), r * np.sin(a), z) for r, z in ring for a in t])
    o0, i0, o1, i1 = (k * sides for k in range(4))
    faces = []
    for k in range(sides):
        n = (k + 1) % sides
        faces += [(o0 + k, o0 + n, o1 + n), (o0 + k, o1 + n, o1 + k)]  # outer, outward
        faces += [(i0 + k, i1 + n, i0 + n), (i0 + k, i1 + k, i1 + n)]  # bore, inward
        faces += [(o1 + k, o1 + n, i1 + n), (o1 + k, i1 + n, i1 + k)]  # top, up
        faces += [(o0 + k, i0 + n, o0 + n), (o0 + k, i0 + k, i0 + n)]  # bottom, down
    return v.astype(np.float32), np.array(faces, dtype=np.int64)


def _facing_square(elev=18.0, azim=-60.0, side=20.0, turn_deg=20.0):
    """Two triangles of a square that faces the viewer, turned in the picture plane (so
    every edge is slanted): one flat colour, one shared diagonal."""
    c, s = math.cos(math.radians(turn_deg)), math.sin(math.radians(turn_deg))
    corners = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
    view = np.array(
        [(side / 2 * (c * x - s * y), side / 2 * (s * x + c * y), 0.0) for x, y in corners]
    )
    world = view @ _view_basis(elev, azim)  # rows of the basis: right, up, toward
    return world.astype(np.float64), np.array([(0, 1, 2), (0, 2, 3)])


def _ink_bands(img: np.ndarray, start: int) -> int:
    """Runs of rows below ``start`` that hold dark pixels (text, the scale bar)."""
    dark = (img[start:].min(axis=2) < 110).any(axis=1)
    return int(np.count_nonzero(dark[1:] & ~dark[:-1]) + dark[0])


def test_render_is_a_png_of_the_requested_height_and_reproducible():
    v, f = _tube()
    a = render_png(v, f, title="tube", caption=("one line",), height_px=480)
    assert a[:8] == PNG
    assert Image.open(io.BytesIO(a)).height == 480
    assert render_png(v, f, title="tube", caption=("one line",), height_px=480) == a
    square = _facing_square()
    assert Image.open(io.BytesIO(render_png(*square))).height == 1200  # the default


def test_render_edges_are_antialiased_and_shared_edges_leave_no_crack():
    v, f = _facing_square()
    img = _image(render_png(v, f, height_px=600))
    grey = img.mean(axis=2)
    part = grey[: int(0.75 * len(grey))]  # above the scale bar and the key
    inside = part < 250
    rows, cols = np.nonzero(inside)
    face = np.median(part[inside])
    # the interior (well inside the square, across its shared diagonal) is one flat colour
    r0, r1 = np.percentile(rows, [30, 70]).astype(int)
    c0, c1 = np.percentile(cols, [30, 70]).astype(int)
    assert np.ptp(part[r0:r1, c0:c1]) <= 1
    # along the slanted edges the coverage shows as grey levels between face and paper
    between = part[(part > face + 8) & (part < 247)]
    assert len(np.unique(np.round(between))) > 2
    assert len(between) > 0.5 * (rows.max() - rows.min())


def test_render_caption_lines_appear_under_the_part():
    v, f = _tube()
    caps = ("ABC 123 mm", "XYZ 456 mm")
    plain = _image(render_png(v, f, height_px=900))
    with_caps = _image(render_png(v, f, caption=caps, height_px=900))
    assert plain.shape[0] == with_caps.shape[0] == 900
    start = 700  # below the tube in both
    assert _ink_bands(with_caps, start) == _ink_bands(plain, start) + len(caps)


def test_render_does_not_depend_on_where_the_part_sits():
    v, f = _tube()
    a = _image(render_png(v, f, height_px=400))
    b = _image(render_png(v + np.float32([40.0, -25.0, 8.0]), f, height_px=400))
    assert a.shape == b.shape
    assert np.abs(a - b).mean() < 0.5


def test_render_sets_text_in_a_truetype_font():
    from PIL import ImageFont

    assert isinstance(_font(20), ImageFont.FreeTypeFont)


def test_render_does_not_import_matplotlib():
    code = (
        "import sys, numpy as np; from metagen.io.render import render_png; "
        "v = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1]], float); "
        "render_png(v, np.array([[0, 1, 2]]), height_px=100, caption=['x']); "
        "assert 'matplotlib' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# --- the charts ---------------------------------------------------------------------------


def _harness_data(buckles: bool) -> dict:
    d = np.linspace(0.0, 0.25, 11)
    phi = np.linspace(0.0, 0.2, 6)
    db, dc = (0.0127, 0.128) if buckles else (NAN, NAN)
    sigma = 0.01 * d
    gn = np.where(d > 0.1, 0.4, 0.0)
    gn[3] = NAN  # a fit that failed
    F = 1.0 + np.outer(phi, d) * 10
    Fs = np.outer(phi, np.r_[1e-3, 1e-3, np.ones(len(d) - 2)])
    n = 41
    big_phi = np.r_[np.linspace(0, 3, 11), np.linspace(3, 0, 11)[1:], np.linspace(0, -3, 11)[1:]]
    big_phi = np.r_[big_phi, np.linspace(-3, 0, n - len(big_phi) + 1)[1:]]
    snapped = np.zeros(n, bool)
    if buckles:
        snapped[5] = True
    return {
        "compression": {
            "delta": d,
            "sigma_free": sigma,
            "sigma_clamped": sigma,
            "phi_free": np.where(d > 0.0127, np.sqrt(np.clip(d - 0.0127, 0, None)), 0.0)
            if buckles
            else np.zeros_like(d),
            "A": 5.5 if buckles else NAN,
            "A_formula": 5.7 if buckles else NAN,
            "delta_b": db,
            "delta_c": dc,
        },
        "fixed_gap": {
            "delta": d,
            "phi": phi,
            "F": F,
            "Fs": Fs,
            "G_n": gn,
            "G_s": 0.01 * d,
            "G_n_limit": np.where(d < 0.0127, -0.04, NAN) if buckles else np.full_like(d, NAN),
            "G_s_limit": np.where(d < 0.0127, 0.001, NAN) if buckles else np.full_like(d, NAN),
            "curves": [0, 1, 5, 10],
            "delta_b": db,
            "delta_c": dc,
            "delta_load": d[::3],
            "G_n_load": gn[::3],
            "G_s_load": np.r_[NAN, 0.01 * d[3::3]],
        },
        "fixed_load": {
            "force": np.array([0.5, 1.4, 7.5]),
            "phi": phi,
            "strain": np.outer(np.ones_like(phi), [0.005, 0.1, 0.2]),
            "Fs": np.where(np.outer(phi, [1, 1, 1]) == 0.2, NAN, np.outer(phi, [0.01, 0.02, 10])),
        },
        "large_torsion": {
            "delta": 0.13,
            "phi": big_phi,
            "F": np.cos(3 * big_phi),
            "Fs": big_phi,
            "snapped": snapped,
            "flipped": np.roll(snapped, 2),
            "G_n": np.where(snapped, NAN, 0.1 * np.sin(big_phi)),
            "G_s": np.r_[NAN, 0.01 * np.ones(n - 1)],
        },
    }


def _bench_data(with_nan: bool):
    points = [
        {
            "strategy": s,
            "layers": 4,
            "tolerance_mm": t,
            "seconds": 0.01 / t**0.5,
            "max_deviation_mm": 0.9 * t,
            "ligament_error_mm": 0.0 if t == 0.05 else 0.2 * t,
            "ok": True,
        }
        for s in ("symmetric", "batch")
        for t in (0.2, 0.1, 0.05, 0.025)
    ]
    methods = [
        {"name": "chain", "seconds_per_solve": 5e-5, "max_force_rel_error": 0.0, "success_rate": 1},
        {
            "name": "newton",
            "seconds_per_solve": 2e-5,
            "max_force_rel_error": 0.02,
            "success_rate": 0.8,
        },
    ]
    formulas = [
        {"name": "delta_b formula", "seconds": 6e-7, "abs_error": 1.6e-4},
        {"name": "exact", "seconds": 1.3e-5, "abs_error": 0.0},
    ]
    if with_nan:
        points.append(
            {
                "strategy": "naive",
                "layers": 4,
                "tolerance_mm": 0.1,
                "seconds": NAN,
                "max_deviation_mm": NAN,
                "ligament_error_mm": NAN,
                "ok": False,
                "error": "kernel failed",
            }
        )
        points[1]["ligament_error_mm"] = NAN
        methods.append(
            {
                "name": "lbfgs",
                "seconds_per_solve": NAN,
                "max_force_rel_error": NAN,
                "success_rate": 0,
            }
        )
        formulas.append({"name": "screen", "seconds": 5e-5, "abs_error": NAN})
    return points, {"methods": methods, "formulas": formulas}


def _quiet(fn, *args) -> bytes:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        png = fn(*args)
    img = Image.open(io.BytesIO(png))
    assert png[:8] == PNG and img.width > 600 and img.height > 300
    return png


def test_every_chart_draws_data_with_gaps_without_a_warning():
    data = _harness_data(buckles=True)  # failed fits (NaN) here and there
    points, model = _bench_data(with_nan=True)  # a failed build, a method without result
    _quiet(plots.compression_png, data["compression"])
    _quiet(plots.fixed_gap_png, data["fixed_gap"])
    _quiet(plots.fixed_load_png, data["fixed_load"])
    _quiet(plots.large_torsion_png, data["large_torsion"])
    _quiet(plots.geometry_tradeoff_png, points, 0.1, 0.05)
    _quiet(plots.model_pareto_png, model)


def test_charts_of_a_design_that_never_buckles():
    data = _harness_data(buckles=False)  # NaN delta_b, delta_c, twist fit and limits
    _quiet(plots.compression_png, data["compression"])
    _quiet(plots.fixed_gap_png, data["fixed_gap"])


def test_charts_are_reproducible_and_carry_no_date():
    data = _harness_data(True)["fixed_load"]
    a, b = plots.fixed_load_png(data), plots.fixed_load_png(data)
    assert a == b
    info = Image.open(io.BytesIO(a)).info
    assert not any(k.lower() in ("creation time", "date", "software") for k in info)


def test_curves_flat_at_full_scale_get_an_enlarged_panel():
    assert plots._small_curves(np.outer([0, 1, 2], [0.001, 0.5, 1.0])) == [0]
    assert plots._small_curves(np.outer([0, 1, 2], [1.0, 0.5])) == []
    assert plots._small_curves(np.full((3, 2), NAN)) == []


def test_twin_axes_put_their_zeros_level():
    from matplotlib.figure import Figure

    ax = Figure().add_subplot()
    tw = ax.twinx()
    ax.plot([0, 1], [-6, 4])
    tw.plot([0, 1], [-1, 18])
    plots._align_zeros(ax, tw)
    (a0, a1), (b0, b1) = ax.get_ylim(), tw.get_ylim()
    assert -a0 / (a1 - a0) == pytest.approx(-b0 / (b1 - b0))
    assert a0 <= -6 and a1 >= 4 and b0 <= -1 and b1 >= 18


def test_log_tick_labels_are_plain_numbers():
    assert [plots._plain(x) for x in (0.002, 0.05, 0.1, 20, 1000)] == [
        "0.002",
        "0.05",
        "0.1",
        "20",
        "1000",
    ]
    assert plots._plain(1e-16) == r"$10^{-16}$"
    assert plots._plain(5e-5) == r"$5\times10^{-5}$"


def test_the_fe_chart_draws_levels_without_a_warning():
    rows = [
        {
            "level": lv,
            "seconds": s,
            **{f"{k}_change": c for k in ("Yeff_over_Y", "kb_N_m", "delta_b")},
        }
        for lv, s, c in (("coarse", 7.0, 0.03), ("default", 9.6, 0.01), ("finest", 41.0, 0.0))
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        png = plots.fe_tradeoff_png(rows, "default")
    assert Image.open(io.BytesIO(png)).size[0] > 500


def test_the_nonlinear_bench_chart_draws_its_tiers_without_pyplot(monkeypatch):
    """`metagen bench fe-nonlinear`'s chart draws, a tier without a time among them (a run
    not on file), and leaves matplotlib's global state alone (no pyplot, no backend
    switched: it once called matplotlib.use("Agg"))."""
    import sys

    import matplotlib

    from metagen.bench.fe_nonlinear import chart_png

    def use(*_a, **_k):
        raise AssertionError("the chart switched matplotlib's backend")

    monkeypatch.setattr(matplotlib, "use", use)
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", None)  # importing it now fails
    rows = [
        {"tier": "spring model", "seconds": 0.3, "median_factor": 3.1},
        {"tier": "nonlinear FE and its torsions", "seconds": 700.0, "median_factor": 1.3},
        {"tier": "not run", "seconds": None, "median_factor": None},
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        png = chart_png({"rows": rows})
    assert Image.open(io.BytesIO(png)).size[0] > 500


def test_the_nonlinear_bench_table_gives_a_fast_tier_its_time_not_zero():
    """The spring model's rows take 0.02-0.05 s: printed to one decimal they read "0.0", a
    time that was never measured."""
    from metagen.bench.fe_nonlinear import EXPERIMENT, format_fe_nonlinear

    nums = dict.fromkeys(EXPERIMENT, 0.1)
    rows = [
        {"tier": "spring model (mapped)", "seconds": 0.0176, **nums},
        {"tier": "nonlinear FE (coarse)", "seconds": 674.86, **nums},
        {"tier": "nonlinear FE (default)", "seconds": None, "note": "not run"},
    ]
    for r in rows[:2]:
        r["median_factor"] = r["worst_factor"] = 1.5
    lines = format_fe_nonlinear({"rows": rows}).splitlines()
    assert lines[2].startswith("spring model (mapped) | 0.0176 |")
    assert lines[3].startswith("nonlinear FE (coarse) | 675 |")
    assert lines[4] == "nonlinear FE (default) | not run"
