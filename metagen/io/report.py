"""The build report (JSON) and other text outputs. Keys here are a stable interface."""

from __future__ import annotations

import json
import math

VOLATILE_KEYS = ("timings_s",)  # the only fields that differ between identical builds


def _clean(obj):
    """JSON-safe: tuples to lists, non-finite floats to None (JSON has no NaN)."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if hasattr(obj, "item") and not isinstance(obj, (str, bytes)):  # numpy scalars
        return _clean(obj.item())
    return obj


def build_report(
    result, name: str, files: list[str], timings_s: dict, prediction: dict | None = None
) -> dict:
    """Everything about a build: design, derived quantities, mesh, verdict, timings."""
    from .. import __version__

    d = result.design
    report = {
        "metagen_version": __version__,
        "name": name,
        "design": d.to_dict(),
        "derived": d.derived(),
        "tolerance_mm": d.tolerance,
        "units": "mm",
        "frame": result.frame(),
        "strategy": result.strategy,
        "mesh": result.stats.to_dict(),
        "printability": result.printability.to_dict(),
        "files": files,
        "timings_s": timings_s,
    }
    if prediction is not None:
        report["prediction"] = prediction
    return _clean(report)


def json_text(obj, indent: int | None = None) -> str:
    """Strict JSON of ``obj``: a non-finite float is null (JSON has no NaN or Infinity; the
    record's reasons say why a value is missing), numpy scalars plain numbers."""
    return json.dumps(_clean(obj), indent=indent, allow_nan=False)


def json_bytes(obj) -> bytes:
    """:func:`json_text` indented, as a file's bytes."""
    return (json_text(obj, indent=2) + "\n").encode()


def csv_bytes(rows: list[dict], columns: list[str] | None = None) -> bytes:
    """A CSV table of flat dict rows (floats with 9 significant digits; a non-finite one an
    empty cell, as a value the row does not have)."""
    import csv
    import io

    columns = columns or list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(v) for v in (r.get(c, "") for c in columns)])
    return buf.getvalue().encode()


def _cell(v):
    if isinstance(v, float):
        return f"{v:.9g}" if math.isfinite(v) else ""
    return v
