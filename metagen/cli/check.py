"""``metagen check FILE``: will any STL or 3MF print?"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from . import common as C


def check(
    file: Annotated[
        Path, typer.Argument(help="An STL or 3MF to check before printing.", metavar="FILE")
    ],
    printer: C.Printer = "form2-elastic",
    json_out: C.Json = False,
):
    """Check any mesh against the printer: exit 0 if it will print, 1 if not (with reasons)."""
    opts = {"file": str(file)}
    with C.guard(f"checking {file}", opts):
        from ..errors import ParameterError
        from ..io.meshfiles import load_mesh
        from ..io.templates import load_printer
        from ..part.printability import check_file

        profile = load_printer(printer)
        if not file.is_file():
            raise ParameterError("FILE", str(file), "an existing STL or 3MF file")
        if file.suffix.lower() not in (".stl", ".3mf"):
            raise ParameterError("FILE", str(file), "a .stl or .3mf file")
        mesh = load_mesh(file)
        with C.progress_bar("thinnest wall") as update:
            verdict = check_file(mesh, profile, progress=lambda k, n: update(k / max(n, 1)))
        if json_out:
            from ..io.report import json_bytes

            C.echo(json_bytes({"file": str(file), **verdict.to_dict()}).decode(), nl=False)
        else:
            c = verdict.checks
            m = c["mesh"]
            wall = c["thinnest_wall_mm"]
            rows = [
                ("file", str(file)),
                (
                    "mesh",
                    f"{m['triangles']} triangles, {m['bodies']} bod"
                    f"{'y' if m['bodies'] == 1 else 'ies'}, "
                    f"{'watertight' if m['watertight'] else 'NOT watertight'}, "
                    f"{'consistently wound' if m['winding_consistent'] else 'winding flips'}, "
                    f"{m['cavities']} enclosed cavities",
                ),
                (
                    "size",
                    " x ".join(f"{e:.2f}" for e in m["extent"]) + " mm, "
                    f"{m['volume_mm3'] / 1000:.2f} mL resin",
                ),
                (
                    "thinnest wall",
                    f"{wall:.3f} mm (measured on the mesh)"
                    if wall is not None and wall < float("inf")
                    else "none under 1 mm (measured on the mesh)",
                ),
                ("verdict", f"{verdict.verdict} on {verdict.printer}"),
            ]
            rows += [("  error", e) for e in verdict.errors]
            rows += [("  warning", w) for w in verdict.warnings]
            C.echo(C.table(rows))
    raise typer.Exit(0 if verdict.printable else 1)
