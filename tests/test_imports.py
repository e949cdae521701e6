"""The rooms' doors are one-way: geometry and model never import each other, only the CLI
imports typer, only io writes files, the design imports no heavy package."""

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "metagen"


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = "." * node.level + (node.module or "")
            found.add(base)
            found |= {f"{base}.{a.name}" for a in node.names}
    return found


def files(room: str):
    p = PKG / room
    return [p] if p.suffix == ".py" else sorted(p.rglob("*.py"))


FORBIDDEN = {
    "design.py": (
        "trimesh",
        "manifold3d",
        "scipy",
        "matplotlib",
        "typer",
        ".geometry",
        ".model",
        ".io",
    ),
    "shape.py": ("trimesh", "manifold3d", "scipy", "matplotlib", "typer", ".design"),
    "geometry": ("trimesh", "scipy", "matplotlib", "typer", "..model", "..io", "..cli"),
    "model": ("trimesh", "manifold3d", "matplotlib", "typer", "..geometry", "..io", "..cli"),
    "io": ("typer", "..cli"),
    "printability.py": ("typer", "manifold3d", ".geometry", ".model"),
    "api.py": ("typer", ".cli"),
    "fe": (
        "trimesh",
        "manifold3d",
        "matplotlib",
        "typer",
        "..geometry",
        "..model",
        "..io",
        "..cli",
    ),
    "calibration.py": ("typer", ".cli", ".geometry", ".io"),
    # the cheap tier on arrays and the search on top: no mesh, no files, no FE
    "batch.py": ("typer", "trimesh", "manifold3d", "matplotlib", ".cli", ".geometry", ".io", ".fe"),
    "inverse.py": (
        "typer",
        "trimesh",
        "manifold3d",
        "matplotlib",
        ".cli",
        ".geometry",
        ".io",
        ".fe",
    ),
    "mapping_fit.py": ("typer", ".cli", ".geometry", ".io", ".fe"),
}


def test_cli_is_a_package_with_a_module_per_command_family():
    names = {p.stem for p in (PKG / "cli").glob("*.py")}
    assert {"__init__", "common", "build", "predict", "check", "bench"} <= names
    assert not (PKG / "cli.py").exists()


@pytest.mark.parametrize("room", sorted(FORBIDDEN))
def test_one_way_doors(room):
    for path in files(room):
        for imp in imports_of(path):
            for bad in FORBIDDEN[room]:
                assert not (imp == bad or imp.startswith(bad + ".")), f"{path.name} imports {imp}"


def _in_cli(path: Path) -> bool:
    return PKG / "cli" in path.parents


def test_only_cli_imports_typer():
    for path in PKG.rglob("*.py"):
        if not _in_cli(path):
            assert not any(i.split(".")[0] == "typer" for i in imports_of(path)), path


def test_no_print_in_the_library():
    for path in PKG.rglob("*.py"):
        if _in_cli(path):
            continue
        tree = ast.parse(path.read_text())
        calls = [
            n
            for n in ast.walk(tree)
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == "print"
        ]
        assert not calls, path
