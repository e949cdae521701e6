"""Mesh bytes: binary STL and 3MF (mm) via trimesh, reproducible byte for byte."""

from __future__ import annotations

import hashlib
import io
import re
import uuid
import zipfile

import numpy as np

FIXED_ZIP_TIME = (1980, 1, 1, 0, 0, 0)  # the earliest zip time: no build timestamp in files


def as_trimesh(vertices: np.ndarray, faces: np.ndarray):
    """A trimesh view of the mesh exactly as exported (no merging, no repair)."""
    import trimesh

    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False, validate=False)


def stl_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """Binary STL in mm (float32, as the format stores it)."""
    from trimesh.exchange.stl import export_stl

    return export_stl(as_trimesh(vertices, faces))


def threemf_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """3MF with unit millimeter, reproducible: trimesh stamps the zip entries with the current
    time and the objects with random UUIDs; we give the entries a fixed time and the objects
    UUIDs derived from the mesh itself, so equal parts give equal bytes."""
    from trimesh.exchange.threemf import export_3MF

    raw = export_3MF(as_trimesh(vertices, faces))
    digest = hashlib.sha256(
        np.ascontiguousarray(vertices).tobytes() + np.ascontiguousarray(faces).tobytes()
    ).hexdigest()
    count = iter(range(1 << 30))

    def stable(match: re.Match) -> bytes:
        value = uuid.uuid5(uuid.NAMESPACE_URL, f"metagen:{digest}:{next(count)}")
        return match.group(1) + f'="{value}"'.encode()

    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(raw)) as src, zipfile.ZipFile(out, "w") as dst:
        for info in sorted(src.infolist(), key=lambda i: i.filename):
            data = src.read(info.filename)
            if info.filename.endswith(".model"):
                data = re.sub(rb'(UUID)="[0-9a-fA-F-]{36}"', stable, data)
            fixed = zipfile.ZipInfo(info.filename, date_time=FIXED_ZIP_TIME)
            fixed.compress_type = zipfile.ZIP_DEFLATED
            fixed.external_attr = 0o644 << 16
            dst.writestr(fixed, data)
    return out.getvalue()


def load_mesh(path, *, merge: bool = True):
    """Read an STL or 3MF into one trimesh mesh (vertices merged by position when ``merge``,
    since STL stores every triangle's corners separately)."""
    import trimesh

    loaded = trimesh.load(str(path), force="mesh", process=False)
    if merge:
        loaded.merge_vertices(digits_vertex=6)
    return loaded
