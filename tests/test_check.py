"""metagen check on meshes broken in known ways, and on our own part."""

import json
import warnings

import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from metagen.api import build
from metagen.cli import app
from metagen.design import Design

runner = CliRunner()


def check(path, *extra):
    res = runner.invoke(app, ["check", str(path), *extra])
    return res.exit_code, res.output


@pytest.fixture(scope="module")
def part():
    r = build(Design(tolerance=0.1))
    return trimesh.Trimesh(r.vertices, r.faces, process=False)


def save(mesh, tmp_path, name="m.stl"):
    path = tmp_path / name
    mesh.export(path)
    return path


def test_our_part_prints_with_the_hinge_warning(part, tmp_path):
    code, out = check(save(part, tmp_path))
    assert code == 0, out
    assert "1 body" in out and "watertight" in out and "warning" in out
    code, out = check(save(part, tmp_path, "m.3mf"), "--json")
    rep = json.loads(out)
    assert code == 0 and rep["printable"] and rep["checks"]["bodies"] == 1
    # measured along the normals on the mesh: near the analytic hinge (0.327 mm), above it
    assert 0.3 < rep["checks"]["thinnest_wall_mm"] < 0.4


def test_a_missing_triangle(part, tmp_path):
    broken = trimesh.Trimesh(part.vertices, part.faces[1:], process=False)
    code, out = check(save(broken, tmp_path))
    assert code == 1 and "not watertight" in out


def test_a_flipped_face(part, tmp_path):
    faces = part.faces.copy()
    faces[10] = faces[10][::-1]
    code, out = check(save(trimesh.Trimesh(part.vertices, faces, process=False), tmp_path))
    assert code == 1 and "consistently wound" in out


def test_two_overlapping_bodies(tmp_path):
    a = trimesh.creation.box((10, 10, 10))
    b = trimesh.creation.box((10, 10, 10))
    b.apply_translation((5, 0, 0))
    code, out = check(save(trimesh.util.concatenate([a, b]), tmp_path))
    assert code == 1 and "2 bodies" in out


def test_a_too_thin_wall(tmp_path):
    code, out = check(save(trimesh.creation.box((20, 20, 0.15)), tmp_path))
    assert code == 1 and "thinnest wall" in out and "0.150" in out


def test_a_wall_thick_enough(tmp_path):
    code, out = check(save(trimesh.creation.box((20, 20, 2.0)), tmp_path))
    assert code == 0, out


def test_bigger_than_the_build_volume(tmp_path):
    code, out = check(save(trimesh.creation.box((200, 20, 20)), tmp_path))
    assert code == 1 and "does not fit" in out


def test_an_enclosed_cavity(tmp_path):
    outer = trimesh.creation.box((20, 20, 20))
    inner = trimesh.creation.box((10, 10, 10))
    inner.invert()
    code, out = check(save(trimesh.util.concatenate([outer, inner]), tmp_path))
    assert code == 1 and "trap" in out


@pytest.mark.parametrize("content,needle", [(b"not a mesh at all", "FILE"), (None, "existing")])
def test_unreadable_or_missing_files_exit_2(tmp_path, content, needle):
    path = tmp_path / "x.stl"
    if content is not None:
        path.write_bytes(content)
    code, out = check(path)
    assert code == 2 and needle in out and "Traceback" not in out


def test_scaled_mesh_thickness_scales(tmp_path):
    box = trimesh.creation.box((20, 20, 0.5))
    code, out = check(save(box, tmp_path), "--json")
    assert json.loads(out)["checks"]["thinnest_wall_mm"] == pytest.approx(0.5, abs=1e-6)
    assert np.isfinite(json.loads(out)["checks"]["mesh"]["volume_mm3"])


def check_quietly(path, *extra):
    """check, failing if anything warns (pytest would otherwise swallow the warnings)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, out = check(path, *extra)
    assert not caught, [str(w.message) for w in caught]
    assert "Warning" not in out and "Traceback" not in out, out
    return code, out


def stl(path, tri):
    """A binary STL written by hand (trimesh would warn about NaN corners itself)."""
    tri = np.asarray(tri, dtype="<f4").reshape(-1, 3, 3)
    rec = np.zeros(len(tri), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = tri
    path.write_bytes(b"\0" * 80 + np.uint32(len(tri)).tobytes() + rec.tobytes())
    return path


@pytest.mark.parametrize(
    "content",
    [
        np.random.default_rng(0).bytes(4000),  # once: No module named 'charset_normalizer'
        b"plain text\nin a file named .stl\n",  # once: cannot unpack non-iterable NoneType
        b"",
        b"solid empty\nendsolid empty\n",
    ],
)
def test_garbage_named_stl_exits_2_with_a_reason(tmp_path, content):
    path = tmp_path / "x.stl"
    path.write_bytes(content)
    code, out = check_quietly(path)
    assert code == 2 and "FILE" in out and "an STL (binary or ASCII) or 3MF file" in out, out
    assert "charset_normalizer" not in out and "NoneType" not in out


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_vertices_exit_2_without_warnings(tmp_path, bad):
    tri = trimesh.creation.box((10, 10, 10)).triangles.copy()
    tri[0, 0, 0] = bad
    code, out = check_quietly(stl(tmp_path / "nan.stl", tri))
    assert code == 2 and "finite vertex coordinates" in out, out


def test_a_single_triangle_is_one_open_body(tmp_path):
    code, out = check_quietly(stl(tmp_path / "t.stl", [[[0, 0, 0], [1, 0, 0], [0, 1, 0]]]))
    assert code == 1 and "1 triangles, 1 body" in out and "not watertight" in out, out


def test_a_mesh_too_large_to_check_exits_1_and_says_so(tmp_path):
    # few triangles, but each tens of mm across: the wall search's grid would need too much
    tri = np.random.default_rng(1).uniform(0, 200, (5000, 3, 3))
    code, out = check_quietly(stl(tmp_path / "big.stl", tri))
    assert code == 1 and "too large to check" in out and "limit of" in out, out
