"""metagen check on meshes broken in known ways, and on our own part."""

import json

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
