import json
import zipfile

import numpy as np
import pytest

from metagen.api import build
from metagen.design import FORM2_ELASTIC, Design
from metagen.errors import ExportError, ParameterError
from metagen.io import atomic
from metagen.io.meshfiles import load_mesh, stl_bytes, threemf_bytes
from metagen.io.templates import TEMPLATE_DIR, load_printer, load_template, template_design


def test_stl_round_trip(paper_build, tmp_path):
    path = tmp_path / "p.stl"
    path.write_bytes(stl_bytes(paper_build.vertices, paper_build.faces))
    assert len(path.read_bytes()) == 84 + 50 * len(paper_build.faces)
    mesh = load_mesh(path)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert len(mesh.faces) == len(paper_build.faces)
    # float32 storage: volume to float32 precision
    assert mesh.volume == pytest.approx(paper_build.stats.volume_mm3, rel=1e-5)
    assert np.allclose(
        mesh.bounds, [paper_build.stats.bbox_min, paper_build.stats.bbox_max], atol=1e-5
    )


def test_3mf_round_trip_in_mm(paper_build, tmp_path):
    path = tmp_path / "p.3mf"
    path.write_bytes(threemf_bytes(paper_build.vertices, paper_build.faces))
    with zipfile.ZipFile(path) as z:
        model = z.read("3D/3dmodel.model").decode()
        assert 'unit="millimeter"' in model
        assert all(i.date_time == (1980, 1, 1, 0, 0, 0) for i in z.infolist())
    mesh = load_mesh(path)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(paper_build.stats.volume_mm3, rel=1e-5)


def test_mesh_bytes_are_reproducible(paper_build):
    again = build(Design())
    assert stl_bytes(again.vertices, again.faces) == stl_bytes(
        paper_build.vertices, paper_build.faces
    )
    assert threemf_bytes(again.vertices, again.faces) == threemf_bytes(
        paper_build.vertices, paper_build.faces
    )


def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path, monkeypatch):
    path = tmp_path / "part.stl"
    path.write_bytes(b"old part")

    def broken_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic.os, "replace", broken_replace)
    with pytest.raises(ExportError):
        atomic.write_bytes(path, b"new part, half written")
    assert path.read_bytes() == b"old part"
    assert [p.name for p in tmp_path.iterdir()] == ["part.stl"]  # no temporary left behind


def test_atomic_write_replaces_completely(tmp_path):
    path = tmp_path / "x.bin"
    atomic.write_bytes(path, b"1" * 1000)
    atomic.write_bytes(path, b"2")
    assert path.read_bytes() == b"2"


TEMPLATES = sorted(p.stem for p in TEMPLATE_DIR.glob("*.toml"))


def test_the_four_templates_exist():
    assert {"paper", "circular", "tall", "fine-beams"} <= set(TEMPLATES)


@pytest.mark.parametrize("name", TEMPLATES)
def test_every_template_builds(name):
    design = template_design(name, tolerance=0.1)
    result = build(design)
    assert result.stats.watertight and result.stats.genus == design.expected_genus
    assert result.printability.printable


def test_paper_template_is_the_default():
    assert template_design("paper") == Design()
    assert template_design("fine-beams").ligaments_outer.circumferential_mid == pytest.approx(0.7)


def test_printer_profile_file_matches_the_builtin():
    assert load_printer("form2-elastic") == FORM2_ELASTIC


@pytest.mark.parametrize(
    "text,needle",
    [
        ("layers = 4\nlayers = [", "valid TOML"),
        ("lyers = 4\n", "'lyers'"),
        ('layers = "four"\n', "an integer"),
        ("c = true\n", "a number"),
        ("c = 60.0\n", "c (from template"),
    ],
)
def test_bad_templates_name_file_and_key(tmp_path, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ParameterError) as err:
        template_design(str(path))
    assert needle in str(err.value) and str(path) in str(err.value)


def test_unknown_template_lists_the_known_ones():
    with pytest.raises(ParameterError) as err:
        load_template("nope")
    assert "paper" in str(err.value)


def test_report_json_is_clean(paper_build):
    from metagen.io.report import build_report, json_bytes

    rep = json.loads(json_bytes(build_report(paper_build, "p", [], {"geometry": 0.1})))
    assert rep["mesh"]["genus"] == 49
    assert rep["derived"]["ligaments_inner"]["circumferential_hinge"] > 0
