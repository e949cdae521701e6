"""TOML templates (design presets) and printer profiles: loading and checking.

A template holds design fields at the top level (``layers``, ``a``, ``b``, ``c`` or
``min_beam``, ...), optional ``name`` and ``description``, and optionally a ``[model]`` table
of model constants. Unknown keys and wrong types are errors naming the file and the key.
"""

from __future__ import annotations

import tomllib
from dataclasses import fields
from pathlib import Path

from ..design import Design, PrinterProfile
from ..errors import ParameterError

TEMPLATE_DIR = Path(__file__).resolve().parents[2] / "templates"
PRINTER_DIR = TEMPLATE_DIR / "printers"
DESIGN_KEYS = {f.name: f.type for f in fields(Design)}
META_KEYS = {"name": str, "description": str}
FLOAT_KEYS = {
    "a",
    "b",
    "c",
    "r_outer",
    "r_inner",
    "pitch_z",
    "clamp_height",
    "tolerance",
    "min_beam",
}
INT_KEYS = {"layers", "pores"}
BOOL_KEYS = {"clamps"}
MODEL_KEYS = {"k": "N/m", "kb": "N m", "alpha": "rad", "arm_radius": "mm", "youngs": "MPa"}
MODEL_TEXT_KEYS = {"constants"}  # where the constants come from: paper, mapped, fe, ...


def resolve(name_or_path: str, folder: Path = TEMPLATE_DIR, what: str = "template") -> Path:
    """A template (or, with ``what="printer"``, a printer profile) by name (``paper``), file
    name (``paper.toml``) or path."""
    p = Path(name_or_path)
    candidates = [p] if p.suffix == ".toml" else []
    # the repository's templates/ (an editable install), then one in the working folder
    for base in (folder, Path.cwd() / folder.relative_to(TEMPLATE_DIR.parent)):
        candidates += [base / f"{p.name}.toml", base / p.name]
    for c in candidates:
        if c.is_file():
            return c
    known = ", ".join(sorted(x.stem for x in folder.glob("*.toml"))) or "none"
    flag = "--printer" if what == "printer" else "--template"
    raise ParameterError(flag, name_or_path, f"a {what} name ({known}) or the path of a .toml file")


def read_toml(path: Path, what: str = "template") -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{what} {path}", "(file)", "valid TOML", f"{exc}.") from exc
    except UnicodeDecodeError as exc:
        raise ParameterError(
            f"{what} {path}",
            "(file)",
            "a UTF-8 text file in TOML",
            f"Byte {exc.start} is not UTF-8 ({exc.reason}).",
        ) from exc
    except OSError as exc:
        raise ParameterError(
            f"{what} {path}", "(file)", "a readable file", exc.strerror or ""
        ) from exc


def _typed(path: Path, key: str, value, kind):
    ok = {
        float: isinstance(value, (int, float)) and not isinstance(value, bool),
        int: isinstance(value, int) and not isinstance(value, bool),
        bool: isinstance(value, bool),
        str: isinstance(value, str),
    }[kind]
    if not ok:
        what = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}
        raise ParameterError(f"{key} in {path}", value, what[kind])
    return float(value) if kind is float else value


def load_template(name_or_path: str) -> tuple[dict, dict, dict]:
    """(design fields, metadata, model table) of a template, types checked."""
    path = resolve(name_or_path)
    raw = read_toml(path)
    design, meta, model = {}, {}, {}
    for key, value in raw.items():
        if key in META_KEYS:
            meta[key] = _typed(path, key, value, str)
        elif key == "model":
            if not isinstance(value, dict):
                raise ParameterError(f"model in {path}", value, "a [model] table")
            for k in value:
                if k not in MODEL_KEYS and k not in MODEL_TEXT_KEYS:
                    raise ParameterError(
                        f"key 'model.{k}' in {path}",
                        value[k],
                        f"one of: {', '.join(sorted([*MODEL_KEYS, *MODEL_TEXT_KEYS]))}",
                    )
            model = {
                k: _typed(path, f"model.{k}", v, str if k in MODEL_TEXT_KEYS else float)
                for k, v in value.items()
            }
        elif key in FLOAT_KEYS:
            design[key] = _typed(path, key, value, float)
        elif key in INT_KEYS:
            design[key] = _typed(path, key, value, int)
        elif key in BOOL_KEYS:
            design[key] = _typed(path, key, value, bool)
        else:
            allowed = ", ".join(sorted([*DESIGN_KEYS, *META_KEYS, "model"]))
            raise ParameterError(f"key {key!r} in {path}", value, f"one of: {allowed}")
    if "c" in design and "min_beam" in design:
        raise ParameterError(
            f"keys 'c' and 'min_beam' in {path}",
            (design["c"], design["min_beam"]),
            "only one of them (min_beam determines c)",
        )
    return design, meta, model


def template_design(name_or_path: str, **overrides) -> Design:
    """A Design from a template, with keyword overrides; errors name the template file."""
    fields_, _, _ = load_template(name_or_path)
    merged = {**fields_, **overrides}
    if "c" in overrides and "min_beam" not in overrides:
        merged["min_beam"] = None  # an explicit c beats the template's min_beam
    try:
        return Design(**merged)
    except ParameterError as exc:
        if exc.name in overrides:
            raise
        raise ParameterError(
            f"{exc.name} (from template {resolve(name_or_path)})", exc.value, exc.expected
        ) from exc


def load_printer(name_or_path: str) -> PrinterProfile:
    """A printer profile TOML: name, build_volume = [x, y, z], layer_height, ligament_error,
    ligament_warning (mm), notes."""
    path = resolve(name_or_path, PRINTER_DIR, what="printer")
    raw = read_toml(path, what="printer")
    allowed = {
        "name",
        "build_volume",
        "layer_height",
        "ligament_error",
        "ligament_warning",
        "notes",
    }
    for key in raw:
        if key not in allowed:
            raise ParameterError(
                f"key {key!r} in {path}", raw[key], f"one of: {', '.join(sorted(allowed))}"
            )
    try:
        return PrinterProfile(**raw)
    except ParameterError as exc:
        raise ParameterError(f"{exc.name} in {path}", exc.value, exc.expected) from exc
