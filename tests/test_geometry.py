import math
from dataclasses import replace

import numpy as np
import pytest
from exact import part_volume

from metagen.design import Design
from metagen.part.carve import STRATEGIES, build_part, cylinder_segments, pore_polygon
from metagen.part.contour import contour_xy, sample_contour


def test_default_part_invariants(paper, paper_build):
    s = paper_build.stats
    assert s.genus == 49 == paper.expected_genus
    assert s.watertight and s.winding_consistent
    assert s.bodies == 1 and s.cavities == 0
    # the print frame: the base on the build plate, z = 0 .. total height
    assert s.bbox_min[2] == 0.0
    assert s.bbox_max[2] == pytest.approx(40.1 + 10.025 + 6, abs=1e-5)
    assert paper_build.z_offset_mm == pytest.approx(10.025 / 2 + 3, abs=1e-6)
    # inscribed polygons: within the tolerance of the radius, never outside it
    for lo, hi in zip(s.bbox_min[:2], s.bbox_max[:2], strict=True):
        assert 12.5 - paper.tolerance - 1e-5 <= -lo <= 12.5 + 1e-5
        assert 12.5 - paper.tolerance - 1e-5 <= hi <= 12.5 + 1e-5


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"clamps": False},
        {"a": 0.0, "b": 0.0},
        {"pores": 5, "layers": 1},
        {"layers": 7, "pitch_z": 12.0},
    ],
)
def test_volume_against_the_contour_integral(kw):
    d = Design(tolerance=0.01, **kw)
    solid = build_part(d)
    exact = part_volume(d)
    # inscribed facets err by ~0.14 tol per unit area; one missing pore is ~200 mm^3
    assert abs(solid.volume() - exact) <= 0.25 * d.tolerance * solid.surface_area()
    assert solid.genus() == d.expected_genus


def test_volume_converges_with_tolerance():
    errs = []
    for tol in (0.05, 0.01, 0.002):
        d = Design(tolerance=tol)
        errs.append(abs(build_part(d).volume() - part_volume(d)))
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 0.001 * part_volume(Design())


@pytest.mark.parametrize("kw", [{}, {"clamps": False}, {"layers": 2, "pores": 6}])
def test_strategies_agree(kw):
    d = Design(tolerance=0.05, **kw)
    vols = {name: f(d).volume() for name, f in STRATEGIES.items() if name != "naive" or kw == {}}
    ref = vols["batch"]
    for v in vols.values():  # the symmetric build's cylinders start half a facet turned
        assert v == pytest.approx(ref, abs=0.25 * d.tolerance * 14000)


def test_contour_polygon_within_tolerance_and_not_wasteful():
    a, b, c = -0.21, 0.28, 4.7
    for tol in (0.1, 0.025, 0.005):
        u = sample_contour(a, b, c, tol)
        assert np.all(np.diff(u) > 0) and len(u) % 8 == 0
        pts = contour_xy(u, a, b, c)
        # densely sample the exact curve between vertices, measure distance to the chords
        dev = 0.0
        for i in range(len(u)):
            u0, u1 = u[i], u[(i + 1) % len(u)] + (2 * math.pi if i == len(u) - 1 else 0)
            q = contour_xy(np.linspace(u0, u1, 50), a, b, c)
            p0, p1 = pts[i], pts[(i + 1) % len(u)]
            d = p1 - p0
            n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
            dev = max(dev, np.abs((q - p0) @ n).max())
        assert dev <= tol * (1 + 1e-9)
        assert dev > 0.5 * tol  # adaptive: chords use the tolerance they are given


def test_adaptive_sampling_is_cheaper_than_uniform():
    a, b, c, tol = -0.21, 0.28, 4.7, 0.025
    n_adaptive = len(sample_contour(a, b, c, tol))
    n = 8
    while True:  # the fewest uniform-in-u points meeting the same tolerance
        u = np.linspace(0, 2 * math.pi, n, endpoint=False)
        p = contour_xy(u, a, b, c)
        mid = contour_xy(u + math.pi / n, a, b, c)
        chord_mid = 0.5 * (p + np.roll(p, -1, axis=0))
        if np.linalg.norm(mid - chord_mid, axis=1).max() <= tol:
            break
        n += 8
    assert n_adaptive < 0.75 * n


def test_cylinder_segments_meet_the_tolerance():
    for r, tol in ((12.5, 0.025), (7.5, 0.025), (12.5, 0.001), (7.5, 0.5)):
        n = cylinder_segments(r, tol, 8)
        assert r * (1 - math.cos(math.pi / n)) <= tol
        assert n % 8 == 0
        assert r * (1 - math.cos(math.pi / (n - 8))) > tol or n == 8


def test_half_pores_are_cut_exactly_on_the_axis():
    d = Design()
    upper = pore_polygon(d, "upper")
    assert upper[:, 1].min() == 0.0
    lower = pore_polygon(d, "lower")
    assert lower[:, 1].max() == 0.0


def _outline(stats_vertices, faces, radius, tol):
    """Vertices and edges of the pore outlines on one wall, in unrolled (arc, z) coordinates."""
    v = stats_vertices.astype(np.float64)
    r = np.hypot(v[:, 0], v[:, 1])
    on = np.abs(r - radius) < tol + 1e-4  # the inscribed polygon lies within tol inside
    tri = v[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    cen = tri.mean(axis=1)
    radial = cen[:, :2] / np.linalg.norm(cen[:, :2], axis=1, keepdims=True)
    wall = (np.abs(np.einsum("ij,ij->i", n[:, :2], radial)) < 0.95) & (np.abs(n[:, 2]) < 0.999)
    edges = np.vstack([faces[wall][:, [0, 1]], faces[wall][:, [1, 2]], faces[wall][:, [2, 0]]])
    edges = edges[on[edges].all(axis=1)]
    theta = np.arctan2(v[:, 1], v[:, 0])
    uv = np.column_stack([radius * theta, v[:, 2]])
    return uv, edges


def _seg_dist(p, a, b):
    ab = b - a
    t = np.clip(((p[:, None] - a[None]) * ab[None]).sum(-1) / (ab * ab).sum(-1)[None], 0, 1)
    q = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(p[:, None] - q, axis=-1).min()


@pytest.mark.parametrize("surface", ["outer", "inner"])
def test_hinge_ligaments_measured_on_the_mesh(paper, paper_build, surface):
    radius = paper.r_outer if surface == "outer" else paper.r_inner
    lig = paper.ligaments_outer if surface == "outer" else paper.ligaments_inner
    uv, edges = _outline(paper_build.vertices, paper_build.faces, radius, paper.tolerance)
    pts = np.unique(edges)
    # the two pores of the middle row at angles 0 and 45 degrees (row j = 1, z = 15.04 in the
    # design frame; the file is in the print frame)
    z0 = 1.5 * paper.pitch_z + paper_build.z_offset_mm
    theta = uv[:, 0] / radius

    def near(phi, z, idx):
        return idx[
            (np.abs(np.angle(np.exp(1j * (theta[idx] - phi)))) < math.pi / 8)
            & (np.abs(uv[idx, 1] - z) < paper.pitch_z / 2)
        ]

    A, B = near(0.0, z0, pts), near(math.pi / 4, z0, pts)
    eb = edges[np.isin(edges, B).all(axis=1)]
    d = _seg_dist(uv[A], uv[eb[:, 0]], uv[eb[:, 1]])
    assert d == pytest.approx(lig.circumferential_hinge, abs=2 * paper.tolerance)
    C = near(0.0, z0 + paper.pitch_z, pts)
    ec = edges[np.isin(edges, C).all(axis=1)]
    d_ax = _seg_dist(uv[A], uv[ec[:, 0]], uv[ec[:, 1]])
    assert d_ax == pytest.approx(lig.axial_hinge, abs=2 * paper.tolerance)


def test_no_clamps_genus_and_height():
    d = Design(clamps=False, tolerance=0.05)
    s = build_part(d)
    assert s.genus() == 1 + 8 * 4
    lo, hi = s.bounding_box()[2], s.bounding_box()[5]
    assert hi - lo == pytest.approx(5 * 10.025, abs=1e-9)


def test_genus_formula_on_small_builds():
    for layers, pores in ((1, 3), (2, 4), (3, 7)):
        d = Design(layers=layers, pores=pores, c=3.0, tolerance=0.1)
        assert build_part(d).genus() == 1 + pores * (layers + 2)


def test_build_time_grows_linearly_in_triangles():
    d = Design(tolerance=0.1)
    t4 = build_part(d).num_tri()
    t8 = build_part(replace(d, layers=8)).num_tri()
    t16 = build_part(replace(d, layers=16)).num_tri()
    assert t16 - t8 == 2 * (t8 - t4)  # every extra row adds the same cells
