"""Atomic writes: a file appears complete or not at all, and an old one survives a failure."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ..errors import ExportError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes(path: Path, data: bytes) -> Path:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename it into place."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    except OSError as exc:
        raise ExportError(f"cannot write into {path.parent}: {exc.strerror}") from exc
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise ExportError(f"cannot write {path}: {exc.strerror}") from exc
        raise
    return path


def write_all(files: dict[Path, bytes]) -> list[Path]:
    """Write each file atomically. Callers render every file's bytes before calling, so a
    failure while making any output leaves every existing file untouched."""
    return [write_bytes(path, data) for path, data in files.items()]


def ensure_dir(path: Path) -> Path:
    """Create an output folder (and parents) or say clearly why it cannot be."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"cannot create the output folder {path}: {exc.strerror}") from exc
    if not os.access(path, os.W_OK):
        raise ExportError(f"the output folder {path} is not writable")
    return path


def write_into(folder: Path, files: dict[str, bytes]) -> list[Path]:
    """Write every file (name -> bytes) atomically into ``folder``, creating it (and its
    parents) only now that every file's bytes exist. A failure removes the folders this call
    created, so nothing is left behind: no partial file, no empty folder."""
    folder = Path(folder)
    created = []
    probe = folder
    while not probe.exists():
        created.append(probe)
        if probe.parent == probe:
            break
        probe = probe.parent
    written = []
    try:
        ensure_dir(folder)
        for name, data in files.items():
            written.append(write_bytes(folder / name, data))
    except BaseException:
        if created:  # a folder of ours: nothing in it was there before
            for p in written:
                p.unlink(missing_ok=True)
            for d in created:
                try:
                    d.rmdir()
                except OSError:
                    break
        raise
    return written
