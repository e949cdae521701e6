"""The click command classes metagen's commands are made with: what typer writes unlike the
rest of metagen's help and errors, made to read like them.

- ``--help`` shows no ``<bool>`` beside it, as no other flag does (typer 0.29 writes the
  type of a flag unless its metavar is blank).
- A value that does not parse as its option's type or range is answered as metagen answers
  every other bad value: the option, the value given and what it had to be, exit 2 (typer
  0.29 writes "Input should be a valid integer" and drops the value).
"""

from __future__ import annotations

import enum

import typer
from typer.core import TyperCommand, TyperGroup


def given(opts: list[str], args: list[str]) -> str | None:
    """The value the command line gave one of ``opts`` last (``--top 0`` or ``--top=0``),
    the one the parser took; None where none was given that way."""
    value = None
    for i, token in enumerate(args):
        if token == "--":
            break
        for opt in opts:
            if token == opt and i + 1 < len(args):
                value = args[i + 1]
            elif token.startswith(opt + "="):
                value = token[len(opt) + 1 :]
    return value


def expected(param) -> str | None:
    """What ``param`` accepts, in words ("an integer in [1, 20]", "one of fe, none"); None
    for a type this does not describe."""
    kind = getattr(getattr(param, "type_descriptor", None), "annotation", None)
    click_type = getattr(param, "type", None)  # typer before 0.29: click's own types
    name = getattr(click_type, "name", "") or ""
    if isinstance(kind, type) and issubclass(kind, enum.Enum):
        return "one of " + ", ".join(str(m.value) for m in kind)
    if name == "choice":
        return "one of " + ", ".join(str(c) for c in click_type.choices)
    if kind is int or name.startswith("integer"):
        words = "an integer"
    elif kind is float or name.startswith("float"):
        words = "a number"
    else:
        return None
    lo = getattr(param, "min", None)
    hi = getattr(param, "max", None)
    if lo is None and hi is None:
        lo, hi = getattr(click_type, "min", None), getattr(click_type, "max", None)
    if lo is not None and hi is not None:
        return f"{words} in [{lo}, {hi}]"
    if lo is not None:
        return f"{words} >= {lo}"
    if hi is not None:
        return f"{words} <= {hi}"
    return words


class _Clear:
    def get_help_option(self, ctx):
        option = super().get_help_option(ctx)
        if option is not None:
            option.metavar = ""
        return option

    def parse_args(self, ctx, args):
        line = list(args)  # the parser consumes ``args`` as it goes
        try:
            return super().parse_args(ctx, args)
        except typer.BadParameter as exc:
            param = exc.param
            opts = list(getattr(param, "opts", None) or [])
            value = given([o for o in opts if o.startswith("-")], line)
            words = expected(param) if param is not None else None
            if value is None or words is None:
                raise
            typer.echo(
                f"metagen: error: invalid {opts[0]} = {value!r}: expected {words}.", err=True
            )
            raise typer.Exit(2) from None


class Command(_Clear, TyperCommand):
    pass


class Group(_Clear, TyperGroup):
    pass
