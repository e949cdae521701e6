"""The command line: parse, call the API, print. The only importer of typer.

One module per command family (``build``, ``predict`` and ``test``, ``check``, ``bench``,
``calibrate``, ``design``);
the options and the one resolver they share are in :mod:`metagen.cli.common`. A new command
is a new module registered here.
"""

from __future__ import annotations

import sys
from typing import Annotated

import typer

from . import common
from .bench import bench
from .build import build
from .calibrate import calibrate
from .check import check
from .commands import Command, Group
from .design import design
from .map import map_command
from .predict import predict, test_harness

app = typer.Typer(
    cls=Group,
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Design, check and virtually test the Poynting cylinder metamaterial.",
)


def _version(value: bool):
    if value:
        from .. import __version__

        typer.echo(f"metagen {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            callback=_version,
            is_eager=True,
            help="Print the version and exit.",
            metavar="",
        ),
    ] = False,
    debug: Annotated[
        bool,
        typer.Option(
            "--debug",
            help="Show the full traceback of an internal error (also METAGEN_DEBUG=1).",
            metavar="",
        ),
    ] = False,
):
    """Design, check and virtually test the Poynting cylinder metamaterial."""
    if debug:
        common.DEBUG["on"] = True


app.command(cls=Command)(build)
app.command(cls=Command)(predict)
app.command("test", cls=Command)(test_harness)
app.command(cls=Command)(check)
app.command(cls=Command)(bench)
app.command(cls=Command)(calibrate)
app.command(cls=Command)(design)
app.command("map", cls=Command)(map_command)


def main():
    """Console entry point."""
    try:
        app()
    except KeyboardInterrupt:
        typer.echo("metagen: interrupted; no partial file was left in place", err=True)
        sys.exit(130)


__all__ = ["app", "main"]
