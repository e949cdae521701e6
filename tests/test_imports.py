"""The rooms' doors are one-way. The package reads as the pipeline: the design record, the
part (contour, carving, printability), the two tiers that predict (the spring model, the FE
tier) and the joint that picks between them (calibration), io, then what runs on top (the
search, the virtual rheometer), the API, the benchmarks and the CLI. A room imports only the
rooms before it in that order, never one beside it (geometry and model never meet; the model
and the FE tier never meet); only the CLI imports typer, only io writes files."""

import ast
import json
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "metagen"

# what the rooms built on both tiers (the search, the rheometer) may import
ON_THE_TIERS = {
    "errors",
    "part.contour",
    "part.features",
    "design",
    "part",
    "model",
    "fe",
    "calibration",
    "io",
}
# room -> the rooms it may import (besides itself); a room is a module or a package
ALLOWED = {
    "errors": set(),
    "part.contour": set(),  # the contour's mathematics: everything may use it
    "part.features": {"part.contour"},  # a design's geometric measures: everything may too
    "design": {"errors", "part.contour"},
    "part": {"errors", "part.contour", "part.features", "design"},
    "model": {"errors", "part.contour", "part.features", "design"},
    "fe": {"errors", "part.contour", "part.features", "design"},
    "calibration": {"errors", "part.contour", "part.features", "design", "model", "fe"},
    "io": {"errors", "part.contour", "part.features", "design", "part", "model", "fe"},
    "search": ON_THE_TIERS,
    "rheometer": ON_THE_TIERS,  # the same rooms below it as the search
}
UPPER = {"api", "bench", "cli", ""}  # may import anything before them (the package root too)
# packages a room must not load (the heavy ones, where the room has no use for them)
EXTERNAL = {
    "design": ("trimesh", "manifold3d", "scipy", "matplotlib"),
    "part.contour": ("trimesh", "manifold3d", "scipy", "matplotlib"),
    "part.features": ("trimesh", "manifold3d", "scipy", "matplotlib"),
    "part": ("matplotlib",),
    "model": ("trimesh", "manifold3d", "matplotlib"),
    "fe": ("trimesh", "manifold3d", "matplotlib"),
    "calibration": ("trimesh", "manifold3d", "matplotlib"),
    "search": ("trimesh", "manifold3d", "matplotlib"),
}
# within the part: the kernel's side (carve, measure) builds solids with manifold3d alone;
# printability judges the mesh as written (trimesh, scipy), never the kernel's solid
WITHIN_PART = {
    "carve.py": ("trimesh", "scipy"),
    "measure.py": ("trimesh", "scipy"),
    "printability.py": ("manifold3d", "metagen.part.carve", "metagen.part.measure"),
}


def module_of(path: Path) -> list[str]:
    parts = ["metagen", *path.relative_to(PKG).with_suffix("").parts]
    return parts[:-1] if parts[-1] == "__init__" else parts


def imports_of(path: Path) -> set[str]:
    """Every module the file imports, absolute (``from . import x`` gives the module x)."""
    parts = module_of(path)
    pkg = parts if path.name == "__init__.py" else parts[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = pkg[: len(pkg) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            found.add(mod)
            found |= {f"{mod}.{a.name}" for a in node.names}
    return found


def room_of(module: str) -> str | None:
    """The room of a metagen module ('' the package root), None outside metagen."""
    parts = module.split(".")
    if parts[0] != "metagen":
        return None
    if len(parts) == 1:
        return ""
    if parts[1:3] in (["part", "contour"], ["part", "features"]):
        return ".".join(parts[1:3])
    return parts[1]


def _is_module(module: str) -> bool:
    p = PKG.parent.joinpath(*module.split("."))
    return p.with_suffix(".py").exists() or (p / "__init__.py").exists()


def sources():
    return sorted(PKG.rglob("*.py"))


@pytest.mark.parametrize("path", sources(), ids=lambda p: str(p.relative_to(PKG)))
def test_one_way_doors(path):
    me = room_of(".".join(module_of(path)))
    for imp in imports_of(path):
        if room_of(imp) is None:
            bad = EXTERNAL.get(me, ())
            assert imp.split(".")[0] not in bad, f"{path.name} imports {imp}"
            continue
        if not _is_module(imp):  # a name imported from a module, seen as that module
            continue
        them = room_of(imp)
        if them in (me, "") or me in UPPER:  # the root holds only the version
            continue
        assert them in ALLOWED[me], f"{path.name} ({me}) imports {imp} ({them})"
    if me == "part":
        for imp in imports_of(path):
            assert not imp.startswith(WITHIN_PART.get(path.name, ())), f"{path.name}: {imp}"


def test_the_rooms_are_the_pipeline():
    rooms = {p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert rooms == {"part", "model", "fe", "search", "rheometer", "io", "bench", "cli"}
    for path in sources():
        assert room_of(".".join(module_of(path))) in set(ALLOWED) | UPPER, path


def test_cli_is_a_package_with_a_module_per_command_family():
    names = {p.stem for p in (PKG / "cli").glob("*.py")}
    assert {"__init__", "common", "build", "predict", "check", "bench"} <= names
    assert not (PKG / "cli.py").exists()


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


def test_a_mapped_prediction_and_the_search_sample_load_no_scipy_stats():
    """scipy.stats costs 1.1-1.3 s to import here, half of `metagen predict` for a mapped
    design (the band's fixed draws are package data) and a quarter of a `metagen design
    --verify none` (its Sobol sample is metagen's own): neither process loads it."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import numpy as np\n"
        "from metagen.cli import main\n"
        "from metagen.search.inverse import DEFAULT_BOUNDS, Space\n"
        "sys.argv = ['metagen', 'predict', '--a', '-0.2', '--b', '0.3', '--json']\n"
        "try:\n    main()\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
        "free = tuple(DEFAULT_BOUNDS)\n"
        "u = Space(free, DEFAULT_BOUNDS).sample(2048, np.random.default_rng(0))\n"
        "assert len(u['a']) == 2048\n"
        "print('STATS', 'scipy.stats' in sys.modules, file=sys.stderr)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["uncertainty"]["delta_b"]  # it did draw a band
    assert "STATS False" in out.stderr
