"""Mesh bytes: binary STL and 3MF (mm) via trimesh, reproducible byte for byte."""

from __future__ import annotations

import hashlib
import io
import os
import re
import uuid
import warnings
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


def load_mesh(path, *, merge: bool = True, max_triangles: int | None = None):
    """Read an STL (binary or ASCII) or 3MF into one trimesh mesh (vertices merged by position
    when ``merge``, since STL stores every triangle's corners separately).

    Anything that is not such a mesh, holds no triangle or has a coordinate that is not finite
    raises ``ParameterError("FILE", ...)`` with the reason, and nothing is printed (no numpy or
    trimesh warnings). More than ``max_triangles`` (the checker's limit by default), or a file
    that runs out of memory, raises ``MeshTooLargeError``.
    """
    from ..errors import ParameterError
    from ..part.walls import DEFAULT_LIMITS, MeshTooLargeError

    limit = DEFAULT_LIMITS.triangles if max_triangles is None else int(max_triangles)
    name = str(path)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            if name.lower().endswith(".3mf"):
                corners = _3mf_triangles(path, limit)
            else:
                corners = _stl_triangles(path, limit)
            if not len(corners):
                raise ValueError("It holds no triangles")
            if not np.isfinite(corners).all():
                raise ParameterError(
                    "FILE",
                    name,
                    "a mesh with finite vertex coordinates",
                    f"{int((~np.isfinite(corners)).any(axis=(1, 2)).sum())} of its triangles"
                    " have a NaN or infinite coordinate.",
                )
            if np.abs(corners).max() > 1e12:  # a kilometre and more: merging would overflow
                raise ParameterError(
                    "FILE",
                    name,
                    "a mesh with vertex coordinates within 1e12 mm",
                    f"A coordinate reaches {np.abs(corners).max():g} mm.",
                )
            if merge:
                vertices, faces = _merge_corners(corners)
            else:
                vertices, faces = corners.reshape(-1, 3), np.arange(3 * len(corners)).reshape(-1, 3)
            return as_trimesh(vertices, faces)
    except ParameterError:
        raise
    except _TooMany as exc:
        raise MeshTooLargeError.exceeded("triangles", exc.count, limit) from None
    except MemoryError:
        raise MeshTooLargeError(
            f"the mesh is too large to check: loading {name} ({os.path.getsize(path):,} bytes)"
            f" ran out of memory (the limit is {limit:,} triangles)."
        ) from None
    except (OSError, ValueError) as exc:
        raise ParameterError("FILE", name, _MESH_FILE, f"{exc}.") from None
    except Exception as exc:  # whatever else a malformed file provokes is still the file's fault
        reason = " ".join(str(exc).split())[:120]
        raise ParameterError(
            "FILE", name, _MESH_FILE, f"It could not be read ({type(exc).__name__}: {reason})."
        ) from None


# load_mesh's readers: STL parsed here (numpy), 3MF by trimesh
_MESH_FILE = "an STL (binary or ASCII) or 3MF file"
_STL_RECORD = np.dtype([("normal", "<f4", 3), ("corners", "<f4", (3, 3)), ("attr", "<u2")])
# one corner of an ASCII STL facet: the keyword and three numbers (checked when converted)
_ASCII_VERTEX = re.compile(rb"vertex\s+(\S+)\s+(\S+)\s+(\S+)", re.IGNORECASE)


class _TooMany(Exception):
    """More triangles than load_mesh may read (their count)."""

    def __init__(self, count: int):
        self.count = count


def _stl_triangles(path, max_triangles: int) -> np.ndarray:
    """(n, 3, 3) float64 corners of a binary or ASCII STL; ValueError saying why not."""
    size = os.path.getsize(path)
    if not size:
        raise ValueError("The file is empty")
    with open(path, "rb") as fh:
        head = fh.read(84)
        count = int.from_bytes(head[80:84], "little") if len(head) == 84 else -1
        if count >= 0 and size == 84 + 50 * count:  # the binary layout, to the byte
            if count > max_triangles:
                raise _TooMany(count)
            rec = np.fromfile(fh, dtype=_STL_RECORD, count=count)
            return rec["corners"].astype(np.float64)
        if not head.lstrip().lower().startswith(b"solid"):
            raise ValueError(
                "It is neither a binary STL (its size does not match the triangle count in its"
                " header) nor an ASCII STL (it does not begin with 'solid')"
            )
        # ASCII, read in pieces that end at a line break (a corner is on one line)
        fh.seek(0)
        parts, corners, tail = [], 0, b""
        while True:
            block = fh.read(1 << 24)
            text = tail + block
            cut = text.rfind(b"\n") + 1 if block else len(text)
            text, tail = text[:cut], text[cut:]
            found = _ASCII_VERTEX.findall(text)
            if found:
                try:
                    parts.append(np.array(found, dtype="S").astype(np.float64))
                except ValueError:
                    raise ValueError("An ASCII STL vertex is not three numbers") from None
                corners += len(found)
                if corners > 3 * max_triangles:
                    raise _TooMany(corners // 3)
            if not block:
                break
        if corners % 3:
            raise ValueError(f"Its {corners} ASCII STL vertices are not whole triangles")
        if not corners:
            return np.zeros((0, 3, 3))
        return np.concatenate(parts).reshape(-1, 3, 3)


def _3mf_triangles(path, max_triangles: int) -> np.ndarray:
    """(n, 3, 3) float64 corners of a 3MF, via trimesh; ValueError saying why not."""
    import trimesh

    if not zipfile.is_zipfile(path):
        raise ValueError("It is not a 3MF (a zip archive)")
    try:
        loaded = trimesh.load(str(path), file_type="3mf", force="mesh", process=False)
    except MemoryError:
        raise
    except Exception as exc:  # trimesh's reasons vary (XML, zip, missing parts): keep one line
        raise ValueError(f"Its 3MF content could not be read ({type(exc).__name__})") from None
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(faces) > max_triangles:
        raise _TooMany(len(faces))
    if not len(faces):
        return np.zeros((0, 3, 3))
    return np.asarray(loaded.vertices, dtype=np.float64)[faces]


def _row_hash(q: np.ndarray) -> np.ndarray:
    """A 64-bit hash of each row of three int64. Each coordinate goes through a full mix
    (splitmix64's finaliser) before the next is added: a linear combination would map
    mirrored points, (x, y, z) and (-x, y, -z), together."""
    u = q.view(np.uint64)
    h = np.zeros(len(q), dtype=np.uint64)
    for k in range(3):
        h += u[:, k]
        h ^= h >> np.uint64(30)
        h *= np.uint64(0xBF58476D1CE4E5B9)
        h ^= h >> np.uint64(27)
        h *= np.uint64(0x94D049BB133111EB)
        h ^= h >> np.uint64(31)
    return h


def _merge_corners(corners: np.ndarray):
    """Vertices and faces from triangle corners, corners equal to 1e-6 mm merged (as trimesh's
    ``merge_vertices(digits_vertex=6)`` and a slicer do); the first corner of each group gives
    its position, vertices in order of first use."""
    flat = corners.reshape(-1, 3)
    q = np.rint(flat * 1e6).astype(np.int64)  # |q| < 1e18: load_mesh refuses beyond 1e12 mm
    h = _row_hash(q)  # sort one hash (faster than sorting rows), then check it
    order = np.argsort(h)
    same = h[order]
    new = np.ones(len(order), dtype=bool)
    new[1:] = same[1:] != same[:-1]
    del h, same
    group = np.cumsum(new) - 1
    first = np.minimum.reduceat(order, np.flatnonzero(new))  # each group's first corner
    if not all((c[order] == c[first][group]).all() for c in q.T):  # a hash collision
        order = np.lexsort(q.T[::-1])
        rows = q[order]
        new = np.ones(len(order), dtype=bool)
        new[1:] = (rows[1:] != rows[:-1]).any(axis=1)
        del rows
        group = np.cumsum(new) - 1
        first = np.minimum.reduceat(order, np.flatnonzero(new))
    # number the groups in order of first use, without another sort
    is_first = np.zeros(len(flat), dtype=bool)
    is_first[first] = True
    rank = np.cumsum(is_first) - 1
    index = np.empty(len(order), dtype=np.int64)
    index[order] = rank[first][group]
    return flat[is_first], index.reshape(-1, 3)
