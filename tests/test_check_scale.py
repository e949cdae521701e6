"""metagen check at scale: the wall search's accuracy and bounded work, too-large meshes,
and mesh files that cannot be read."""

import struct
import tracemalloc
import warnings
import zipfile

import numpy as np
import pytest
import trimesh

from metagen.design import FORM2_ELASTIC
from metagen.errors import ParameterError
from metagen.io.meshfiles import load_mesh
from metagen.part.printability import check_file, mesh_stats
from metagen.part.walls import (
    CheckLimits,
    MeshTooLargeError,
    _barycentric_points,
    _exit_distance,
    thinnest_wall,
)

MESH_FILE = "an STL (binary or ASCII) or 3MF file"


def as_mesh(vertices, faces):
    return trimesh.Trimesh(vertices, faces, process=False, validate=False)


def soup(tri):
    tri = np.asarray(tri, dtype=np.float64)
    return as_mesh(tri.reshape(-1, 3), np.arange(3 * len(tri)).reshape(-1, 3))


def write_stl(path, tri):
    """A binary STL written by hand (trimesh would warn about, or fix, what we test)."""
    tri = np.asarray(tri, dtype="<f4").reshape(-1, 3, 3)
    rec = np.zeros(len(tri), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = tri
    path.write_bytes(b"\0" * 80 + struct.pack("<I", len(tri)) + rec.tobytes())
    return path


def no_warnings(fn, *args, **kwargs):
    """Call fn, failing if it warns; returns what it returned or raised."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with np.errstate(all="warn"):
            try:
                out = fn(*args, **kwargs)
            except Exception as exc:  # the caller checks what was raised
                out = exc
    assert not caught, [str(w.message) for w in caught]
    return out


def box(extents, rotate=None, subdivide=0):
    m = trimesh.creation.box(extents)
    for _ in range(subdivide):
        m = m.subdivide()
    if rotate is not None:
        m.apply_transform(rotate)
    return m


# --- the wall: accuracy ----------------------------------------------------------------


def test_the_default_part_reads_the_same_wall(paper_build):
    """0.366 mm before the grid search (the k-d tree of proxies), 0.366 mm now."""
    part = as_mesh(paper_build.vertices, paper_build.faces)
    wall = thinnest_wall(part)
    assert wall["thinnest_mm"] == pytest.approx(0.36575, abs=0.002)
    # the fine pass found it (between centroids), and the work stays small
    assert wall["rays"] > len(part.faces) and wall["fine_spacing_mm"] == 0.05
    assert wall["grid_entries"] < 40 * len(part.faces)
    assert wall["pairs"] < 100 * len(part.faces)
    verdict = check_file(part, FORM2_ELASTIC)
    assert verdict.checks["thinnest_wall_mm"] == wall["thinnest_mm"]
    assert verdict.checks["thinnest_wall_rays"] == wall["rays"]
    assert verdict.verdict == "warning"


@pytest.mark.parametrize("thickness", [0.15, 0.33, 0.7])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_plate_at_any_orientation(thickness, seed):
    rot = trimesh.transformations.random_rotation_matrix(np.random.default_rng(seed).random(3))
    rot[:3, 3] = np.random.default_rng(seed).uniform(-30, 30, 3)  # off the grid's cell faces
    plate = box((12, 9, thickness), rot, subdivide=seed)
    assert thinnest_wall(plate)["thinnest_mm"] == pytest.approx(thickness, abs=0.005)


def test_an_axis_aligned_plate_on_the_cell_faces():
    # faces exactly on the 0.5 mm grid's planes, rays exactly along the axes
    plate = box((4.0, 3.0, 0.5), subdivide=2)
    plate.apply_translation((2.0, 1.5, 0.25))
    assert thinnest_wall(plate)["thinnest_mm"] == pytest.approx(0.5, abs=1e-9)


def test_the_fine_pass_finds_a_wedge_edge():
    # thickness 0.2 mm at x = 0 rising to 0.6 mm at x = 20: centroids see ~0.33, the edge 0.2
    v = np.array(
        [[0, 0, 0], [20, 0, 0], [20, 20, 0], [0, 20, 0], [0, 0, 0.2], [20, 0, 0.6], [20, 20, 0.6]]
        + [[0, 20, 0.2]],
        dtype=float,
    )
    wedge = trimesh.convex.convex_hull(v)
    wall = thinnest_wall(wedge)
    assert wall["thinnest_mm"] == pytest.approx(0.2, abs=0.005)
    assert wall["at"][0] < 0.1  # at the thin edge


def brute_force_wall(mesh, search=1.0, opposite=0.5, fine=0.05):
    """The wall search's definition, every ray against every facet."""
    tri = np.asarray(mesh.vertices, dtype=float)[mesh.faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    a = np.linalg.norm(n, axis=1)
    ok = a > 1e-12
    n[ok] /= a[ok, None]

    def cast(o, d, length):
        best = np.full(len(o), np.inf)
        for r in range(len(o)):
            j = np.flatnonzero(ok & (n @ d[r] > opposite))
            t = _exit_distance(np.tile(o[r], (len(j), 1)), np.tile(d[r], (len(j), 1)), tri[j])
            best[r] = min(t[t <= length].min(initial=np.inf), best[r])
        return best

    src = np.flatnonzero(ok)
    t = cast(tri[src].mean(axis=1), -n[src], search)
    if not np.isfinite(t).any():
        return np.inf
    thin = src[t <= min(search, 1.5 * t.min())]
    pts, own = _barycentric_points(tri[thin], fine)
    return min(t.min(), cast(pts, -n[thin[own]], search).min())


@pytest.mark.parametrize("seed", [3, 4])
def test_the_grid_finds_what_every_pair_finds(seed):
    """Spheres, a rotated box, a cylinder and loose slanted triangles, close together."""
    rng = np.random.default_rng(seed)
    parts = [
        trimesh.creation.icosphere(1, radius=rng.uniform(0.3, 0.8)),
        box(
            rng.uniform(0.2, 2.0, 3), trimesh.transformations.random_rotation_matrix(rng.random(3))
        ),
        trimesh.creation.cylinder(rng.uniform(0.2, 0.6), 2.0, sections=7),
        soup(rng.uniform(-1.2, 1.2, (30, 3, 3))),
    ]
    mesh = trimesh.util.concatenate(parts)
    assert thinnest_wall(mesh)["thinnest_mm"] == pytest.approx(brute_force_wall(mesh), abs=1e-9)
    for cell in (0.3, 0.9):
        assert thinnest_wall(mesh, cell_mm=cell)["thinnest_mm"] == pytest.approx(
            brute_force_wall(mesh), abs=1e-9
        )


# --- the wall: bounded work ------------------------------------------------------------


def test_a_big_sphere_has_no_thin_wall_and_linear_work():
    small = trimesh.creation.icosphere(5, radius=50)  # 20,480 triangles
    big = trimesh.creation.icosphere(6, radius=50)  # 81,920: about 1e5
    tracemalloc.start()
    try:
        wall = thinnest_wall(big)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert wall["thinnest_mm"] == float("inf") and wall["at"] is None
    assert wall["rays"] == len(big.faces)
    # the ray's own surface is never a candidate; each facet sits in a few cells
    assert wall["pairs"] == 0
    assert wall["grid_entries"] <= 10 * len(big.faces)
    ratio = wall["grid_entries"] / thinnest_wall(small)["grid_entries"]
    assert ratio < 4.5  # 4x the triangles, not 16x the work
    assert peak < 1500 * len(big.faces)  # bytes: linear, some 120 MB here at most


def test_progress_is_reported_up_to_the_end(paper_build):
    calls = []
    part = as_mesh(paper_build.vertices, paper_build.faces)
    check_file(part, FORM2_ELASTIC, progress=lambda done, total: calls.append((done, total)))
    assert len(calls) >= 2
    assert all(0 < d <= t for d, t in calls)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)
    assert (
        calls[-1][0] == calls[-1][1] == check_file(part, FORM2_ELASTIC).checks["thinnest_wall_rays"]
    )


# --- too large -------------------------------------------------------------------------


def test_limits_raise_mesh_too_large():
    plate = box((20, 20, 0.3), subdivide=2)  # 192 triangles
    for limits, needle in [
        (CheckLimits(triangles=100), "192 triangles exceed the limit of 100"),
        (CheckLimits(grid_entries=1000), "exceed the limit of 1,000"),
        (CheckLimits(pairs=50), "exceed the limit of 50"),
    ]:
        with pytest.raises(MeshTooLargeError, match=needle) as info:
            check_file(plate, FORM2_ELASTIC, limits=limits)
        assert info.value.exit_code == 1
    with pytest.raises(MeshTooLargeError, match="192 triangles exceed the limit of 191"):
        thinnest_wall(plate, limits=CheckLimits(triangles=191))


def test_huge_triangles_are_refused_up_front(tmp_path):
    """Large random triangles (the 2 M of the report, in small): refused at the estimate,
    before any grid, instead of asking for gigabytes."""
    tri = np.random.default_rng(0).uniform(0, 200, (5000, 3, 3))
    mesh = load_mesh(write_stl(tmp_path / "big.stl", tri))
    tracemalloc.start()
    try:
        with pytest.raises(MeshTooLargeError, match="grid entries.*the limit of 30,000,000"):
            check_file(mesh, FORM2_ELASTIC)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 50e6


def test_load_mesh_refuses_too_many_triangles(tmp_path):
    path = write_stl(tmp_path / "m.stl", box((1, 1, 1)).triangles)
    with pytest.raises(MeshTooLargeError, match="12 triangles exceed the limit of 11"):
        load_mesh(path, max_triangles=11)
    ascii_path = tmp_path / "a.stl"
    box((1, 1, 1)).export(ascii_path, file_type="stl_ascii")
    with pytest.raises(MeshTooLargeError, match="exceed the limit of 11"):
        load_mesh(ascii_path, max_triangles=11)
    assert len(load_mesh(path, max_triangles=12).faces) == 12


# --- reading files ---------------------------------------------------------------------


def test_non_finite_vertices_are_a_parameter_error_without_warnings(tmp_path):
    tri = box((10, 10, 10)).triangles.copy()
    for bad in (np.nan, np.inf, -np.inf):
        tri[3, 1, 2] = bad
        err = no_warnings(load_mesh, write_stl(tmp_path / "bad.stl", tri))
        assert isinstance(err, ParameterError)
        assert err.name == "FILE" and err.value == str(tmp_path / "bad.stl")
        assert err.expected == "a mesh with finite vertex coordinates"
        assert err.exit_code == 2


def garbage(tmp_path):
    rng = np.random.default_rng(7)
    files = {
        "random.stl": rng.bytes(5000),
        "text.stl": b"hello world\nthis is not a mesh\n",
        "solid-text.stl": b"solid hello\nno facets here\nendsolid hello\n",
        "empty.stl": b"",
        "no-triangles.stl": b"\0" * 80 + struct.pack("<I", 0),
        "bad-number.stl": b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 1 2 x\n"
        b"vertex 1 2 3\nvertex 1 3 3\nendloop\nendfacet\nendsolid x\n",
        "two-corners.stl": b"solid x\nvertex 1 2 3\nvertex 1 2 4\nendsolid x\n",
        "short-binary.stl": b"\0" * 80 + struct.pack("<I", 3) + b"\0" * 60,
        "random.3mf": rng.bytes(3000),
    }
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    with zipfile.ZipFile(tmp_path / "no-model.3mf", "w") as z:
        z.writestr("readme.txt", "not a model")
    return sorted(tmp_path.iterdir())


def test_unreadable_files_are_a_parameter_error_without_warnings(tmp_path):
    for path in garbage(tmp_path):
        err = no_warnings(load_mesh, path)
        assert isinstance(err, ParameterError), (path.name, err)
        assert err.name == "FILE" and err.value == str(path), path.name
        assert err.expected == MESH_FILE, path.name
        assert len(str(err)) < 300, path.name  # one short reason


def test_ascii_and_binary_stl_and_3mf_load_alike(tmp_path):
    part = box((10, 6, 2), subdivide=1)
    part.export(tmp_path / "a.stl", file_type="stl_ascii")
    write_stl(tmp_path / "b.stl", part.triangles)
    part.export(tmp_path / "c.3mf")
    loaded = [load_mesh(tmp_path / name) for name in ("a.stl", "b.stl", "c.3mf")]
    for mesh in loaded:
        assert len(mesh.faces) == len(part.faces)
        assert len(mesh.vertices) == len(part.vertices)  # corners merged by position
        assert mesh.is_watertight and mesh.is_winding_consistent
        assert mesh.volume == pytest.approx(part.volume, rel=1e-6)
    unmerged = load_mesh(tmp_path / "b.stl", merge=False)
    assert len(unmerged.vertices) == 3 * len(part.faces)


# --- bodies ----------------------------------------------------------------------------


def test_a_single_triangle_is_one_body():
    s = mesh_stats(soup([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]]))
    assert (s.bodies, s.cavities, s.watertight) == (1, 0, False)


def test_bodies_open_and_closed_and_cavities():
    sheet = as_mesh([[30, 0, 0], [31, 0, 0], [30, 1, 0], [31, 1, 0]], [[0, 1, 2], [1, 3, 2]])
    inner = box((4, 4, 4))
    inner.invert()  # a closed shell wound inward: a cavity
    flipped_sheet = soup([[[40, 0, 0], [40, 1, 0], [41, 0, 0]]])
    mesh = trimesh.util.concatenate([box((10, 10, 10)), inner, sheet, flipped_sheet])
    s = mesh_stats(mesh)
    assert (s.bodies, s.cavities) == (3, 1)
    ref = trimesh.util.concatenate([box((10, 10, 10)), inner])
    s = mesh_stats(ref)
    assert (s.bodies, s.cavities, s.watertight) == (1, 1, True)
    assert s.euler_number == ref.euler_number and s.winding_consistent == ref.is_winding_consistent


def test_merging_survives_hash_collisions(tmp_path, monkeypatch):
    import metagen.io.meshfiles as meshfiles

    part = box((3, 2, 1), subdivide=2)
    path = write_stl(tmp_path / "m.stl", part.triangles)
    fast = load_mesh(path)
    monkeypatch.setattr(meshfiles, "_row_hash", lambda q: np.zeros(len(q), dtype=np.uint64))
    slow = load_mesh(path)  # every corner collides: sorted by rows instead
    assert len(fast.vertices) == len(slow.vertices) == len(part.vertices)
    assert np.array_equal(fast.vertices, slow.vertices) and np.array_equal(fast.faces, slow.faces)
    # mirrored corners, which a linear hash maps together, stay apart
    pts = np.array([[1.5, -2.25, 0.75], [-1.5, -2.25, -0.75], [0.1, 0.2, 0.3]])
    assert len(load_mesh(write_stl(tmp_path / "t.stl", pts[None]), merge=True).vertices) == 3
