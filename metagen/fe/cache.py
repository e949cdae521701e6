"""A calibration cache keyed by the design and the FE settings (the only file writer here).

The key is a SHA-256 of the design's fields, the mesh level and its size controls, the
material and :data:`FE_VERSION` (bumped whenever the FE changes its numbers), so a second
request for the same design costs a file read. A failed calibration raises before anything
is written: nothing is cached but results.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import asdict, fields
from pathlib import Path

from ..design import Design
from .contact import ContactGeometry
from .geometry import MeshSize
from .material import RESIN, Material
from .results import LEVELS, FEAnalysis, FECalibration, MeshStats, Mode

FE_VERSION = 2  # 2: gmsh's curve integration at 1e-4 (fe/geometry.py), another mesh


def cache_key(design: Design, level: str, material: Material = RESIN) -> str:
    """Hex digest naming the calibration of ``design`` at ``level``."""
    blob = json.dumps(
        {
            "fe_version": FE_VERSION,
            "design": design.to_dict(),
            "level": level,
            "size": asdict(MeshSize().scaled(LEVELS[level])) if level in LEVELS else level,
            "material": asdict(material),
        },
        sort_keys=True,
        default=repr,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def _analysis(d: dict | None) -> FEAnalysis | None:
    if d is None:
        return None
    d = dict(d)
    d["modes"] = tuple(
        Mode(**{**m, **{k: tuple(m[k]) for k in ("ring_rotation", "beam_tilt")}})
        for m in d["modes"]
    )
    mesh = dict(d["mesh"])
    mesh["size_mm"] = tuple(mesh["size_mm"])
    d["mesh"] = MeshStats(**mesh)
    return FEAnalysis(**d)


def from_dict(d: dict) -> FECalibration:
    """Rebuild a calibration from :meth:`FECalibration.to_dict` (as stored)."""
    keep = {f.name for f in fields(FECalibration)}
    d = {k: v for k, v in d.items() if k in keep}
    c = d.get("contact")
    if c is not None:
        c = ContactGeometry(**{**c, "hinge": tuple(c["hinge"]), "contact": tuple(c["contact"])})
    return FECalibration(
        design=d["design"],
        result=_analysis(d["result"]),
        coarser=_analysis(d.get("coarser")),
        convergence=d.get("convergence"),
        contact=c,
        contact_error=d.get("contact_error"),
        seconds=d.get("seconds", 0.0),
    )


def lookup(
    design: Design, folder: str | os.PathLike, level: str = "default", material: Material = RESIN
) -> FECalibration | None:
    """The stored calibration of ``design`` at ``level`` in ``folder``, or None (none there,
    or a torn or older entry, which the next calibration replaces)."""
    path = Path(folder) / f"fe-{cache_key(design, level, material)}.json"
    if not path.is_file():
        return None
    try:
        return from_dict(json.loads(path.read_text()))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def calibrate(design: Design, level: str = "default", **kw) -> FECalibration:
    """The FE run behind a cache miss (:func:`metagen.fe.analysis.calibrate`), imported only
    then: a cache hit never loads gmsh, scikit-fem or the solvers."""
    from .analysis import calibrate as run

    return run(design, level, **kw)


def cached_calibrate(
    design: Design, folder: str | os.PathLike, level: str = "default", progress=None, **kw
) -> tuple[FECalibration, bool]:
    """The calibration from ``folder`` when there, else computed and stored there.

    Returns (calibration, whether it came from the cache). An unreadable or stale entry is
    recomputed and replaced."""
    folder = Path(folder)
    found = lookup(design, folder, level, kw.get("material", RESIN))
    if found is not None:
        return found, True
    cal = calibrate(design, level, progress=progress, **kw)
    store(cal, design, folder, level, kw.get("material", RESIN))
    return cal, False


def store(
    cal: FECalibration,
    design: Design,
    folder: str | os.PathLike,
    level: str,
    material: Material = RESIN,
) -> Path:
    """Write a calibration into the cache folder under its key (atomically: a reader sees
    the old entry or the whole new one)."""
    folder = Path(folder)
    path = folder / f"fe-{cache_key(design, level, material)}.json"
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".fe-", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(cal.to_dict(), f, indent=1, sort_keys=True)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
