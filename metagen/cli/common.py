"""What every command shares: the design and model options, the one resolver that turns them
(with a template) into a design, model constants and a printer, and the error guard.

Errors: anything wrong with what the user asked for exits 2 with a one-paragraph message and
no traceback; a failure while working (unwritable folder, kernel error) exits 1; an
unexpected exception prints one line naming what failed and how to see the traceback
(``metagen --debug ...`` or ``METAGEN_DEBUG=1``), and exits 1.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import math
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from ..calibration import SOURCES
from ..errors import MetagenError, ParameterError

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")
DEBUG = {"on": os.environ.get("METAGEN_DEBUG", "") not in ("", "0")}


# ------------------------------------------------------------------- shared design options
def opt(*names, help: str, default: str | None = None, **kw):
    """An option whose real default comes from the design (or a template), shown in --help.

    The parameter's own default is None (so a template can tell "not given" from "given"),
    and typer shows a string ``show_default`` in parentheses, ``[default: (4)]``; the
    default is written into the help instead, in typer's own ``[default: 4]`` form (the
    bracket escaped from rich markup)."""
    if default:
        help = f"{help} \\[default: {default}]"
    return typer.Option(*names, help=help, show_default=False, **kw)


Layers = Annotated[
    int | None, opt(help="Full rows of pores (l); h0 = layers * pitch_z.", default="4")
]
A = Annotated[float | None, opt("--a", help="Contour shape a in s(u).", default="-0.21")]
B = Annotated[float | None, opt("--b", help="Contour shape b in s(u).", default="0.28")]
C = Annotated[float | None, opt("--c", help="Pore size c, mm.", default="4.7")]
MinBeam = Annotated[
    float | None,
    opt(help="Solve c so the vertical mid-beam at the outer surface is this wide, mm."),
]
Pores = Annotated[int | None, opt(help="Pores per ring (n).", default="8")]
ROuter = Annotated[float | None, opt(help="Outer radius, mm.", default="12.5")]
RInner = Annotated[float | None, opt(help="Inner radius, mm.", default="7.5")]
PitchZ = Annotated[float | None, opt(help="Axial pitch, mm (40.1 / 4).", default="10.025")]
ClampHeight = Annotated[float | None, opt(help="O-ring clamp height, mm.", default="3")]
Clamps = Annotated[
    bool | None,
    opt("--clamps/--no-clamps", help="Fuse the O-ring clamps on.", default="clamps", metavar=""),
]
Tolerance = Annotated[
    float | None,
    opt(
        help="Chord tolerance, mm: how far any facet may stray from the exact surface.",
        default="0.05",
    ),
]
Template = Annotated[
    str | None, opt(help="Preset NAME (templates/NAME.toml) or PATH; flags override it.")
]
K = Annotated[
    float | None, opt("--k", help="Stretching stiffness k, N/m (paper 1331).", default="mapped")
]
KB = Annotated[
    float | None,
    opt("--kb", help="Bending stiffness k_b, N m (paper 8.4e-4).", default="mapped"),
]
Alpha = Annotated[float | None, opt(help="Arm spread alpha, rad (paper 0.54).", default="mapped")]
ArmRadius = Annotated[float | None, opt(help="Arm distance r, mm (paper 4.7).", default="mapped")]
Youngs = Annotated[float | None, opt(help="Young's modulus Y, MPa.", default="3.63")]
Constants = Annotated[
    str | None,
    opt(
        "--constants",
        help="Where the model's constants come from: paper, mapped (rules of thumb), fe "
        "(finite elements of this design), fe-anchored (the paper's times FE(design) / "
        "FE(paper's design)), auto (fe-anchored when both are cached, else mapped).",
        default="auto",
    ),
]
Deltas = Annotated[
    str | None,
    opt(
        "--delta",
        help="Pre-compressions: a list 0.05,0.1,0.13 or a range START:STOP:STEP (inclusive).",
        default="0:0.25:0.005",
    ),
]
Method = Annotated[
    str, typer.Option(help="Solver: chain, newton, lbfgs or nelder-mead.", show_default=True)
]
Printer = Annotated[str, typer.Option(help="Printer profile NAME or PATH.")]
Json = Annotated[bool, typer.Option("--json", help="Print one JSON object.", metavar="")]
Out = Annotated[Path, typer.Option(help="Output folder.")]

# the shared option groups a command can take, in --help order: (name, annotation, default)
DESIGN_OPTIONS = (
    ("layers", Layers, None),
    ("a", A, None),
    ("b", B, None),
    ("c", C, None),
    ("min_beam", MinBeam, None),
    ("pores", Pores, None),
    ("r_outer", ROuter, None),
    ("r_inner", RInner, None),
    ("pitch_z", PitchZ, None),
    ("clamp_height", ClampHeight, None),
    ("clamps", Clamps, None),
    ("tolerance", Tolerance, None),
    ("template", Template, None),
)
MODEL_OPTIONS = (
    ("constants", Constants, None),
    ("k", K, None),
    ("kb", KB, None),
    ("alpha", Alpha, None),
    ("arm_radius", ArmRadius, None),
    ("youngs", Youngs, None),
)
SWEEP_OPTIONS = (("delta", Deltas, None), ("method", Method, "chain"))
DESIGN_OPTS = tuple(name for name, _, _ in DESIGN_OPTIONS if name != "template")
MODEL_OPTS = tuple(name for name, _, _ in MODEL_OPTIONS if name != "constants")


def with_options(*groups):
    """Give a command the shared option groups: typer sees them as the command's own
    parameters (first in --help), the command gets every option's value in ``opts``.

    A command is then ``@with_options(DESIGN_OPTIONS, MODEL_OPTIONS) def cmd(own..., opts)``:
    its own options only, however many commands share the design's.
    """

    def deco(fn):
        sig = inspect.signature(fn, eval_str=True)
        own = [p for p in sig.parameters.values() if p.name != "opts"]
        shared = [
            inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=d, annotation=a)
            for group in groups
            for name, a, d in group
        ]
        own = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in own]

        @functools.wraps(fn)
        def command(**values):
            return fn(**{p.name: values[p.name] for p in own}, opts=values)

        params = shared + own
        del command.__wrapped__  # typer reads the signature below, not the function's
        command.__signature__ = sig.replace(parameters=params)
        command.__annotations__ = {p.name: p.annotation for p in params}
        return command

    return deco


# the user's names and units for the model's constants (the model works in SI)
MODEL_FLAGS = {
    "k": ("--k", "k", 1.0, "N/m"),
    "kb": ("--kb", "kb", 1.0, "N m"),
    "alpha": ("--alpha", "alpha", 1.0, "rad"),
    "arm_radius": ("--arm-radius", "r", 1e-3, "mm"),
    "youngs": ("--youngs", "youngs", 1e6, "MPa"),
}
MAX_DELTAS = 10_000


def parse_deltas(text: str | None):
    """'0.05,0.1' or '0:0.25:0.005' (inclusive) into an array; None keeps the default."""
    import numpy as np

    if text is None:
        return None
    shape = "a list like 0.05,0.1,0.13 or a range START:STOP:STEP with STEP > 0"
    try:
        if ":" in text:
            start, stop, step = (float(x) for x in text.split(":"))
            if not (math.isfinite(start) and math.isfinite(stop) and step > 0) or stop < start:
                raise ValueError
            n = int(round((stop - start) / step)) + 1 if math.isfinite(step) else 0
            if not 0 < n <= MAX_DELTAS:
                raise ParameterError(
                    "--delta", text, f"{shape}, at most {MAX_DELTAS} points (this is {n})"
                )
            values = np.round(start + step * np.arange(n), 12)
        else:
            values = np.array([float(x) for x in text.split(",") if x.strip()])
            if not 0 < len(values) <= MAX_DELTAS:
                raise ValueError
    except ValueError:
        raise ParameterError("--delta", text, f"{shape} (at most {MAX_DELTAS} points)") from None
    bad = [float(v) for v in values if not (math.isfinite(v) and 0.0 <= v < 1.0)]
    if bad:
        raise ParameterError(
            "--delta", text, "compression strains in [0, 1)", f"The first bad value is {bad[0]:g}."
        )
    return values


# ------------------------------------------------------------------------------ resolver
@dataclass(frozen=True)
class Resolved:
    """The design, model constants, template metadata and printer a command's options give;
    ``model_error`` says why ``params`` is None, ``tier`` where the constants came from."""

    design: object
    params: object
    meta: dict
    printer: object
    model_error: str | None
    tier: dict


def design_from_options(template, **opts):
    """The Design the flags describe: defaults < template < flags."""
    from ..design import Design
    from ..io.templates import template_design

    given = {k: v for k, v in opts.items() if v is not None}
    if "c" in given and "min_beam" in given:
        raise ParameterError(
            "--c and --min-beam",
            (given["c"], given["min_beam"]),
            "only one of them (min_beam determines c)",
        )
    if template:
        return template_design(template, **given)
    return Design(**given)


def check_model_value(flag: str, value: float, unit: str, scale: float, name: str) -> None:
    """A model constant given by the user, checked in the user's own unit."""
    from ..model import params as model_params

    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(flag, value, f"a finite number, in {unit}")
    lo, hi, _ = model_params.MODEL_LIMITS[name]
    lo, hi = lo / scale, hi / scale
    if not lo <= value <= hi:
        raise ParameterError(flag, value, f"a value in [{lo:.3g}, {hi:.3g}] {unit}")


class ModelUnavailable(MetagenError):
    """The design is valid but the model's constants mapped from it leave the model's range."""

    exit_code = 1


def user_constants(opts: dict, template_model: dict, template_path) -> dict:
    """The model constants the user gave (flags beat the template's [model]), each checked in
    its own unit: {model name: (SI value, where it came from, value as given, unit)}."""
    given = {}
    for key, (flag, name, scale, unit) in MODEL_FLAGS.items():
        if opts.get(key) is not None:
            where, raw = flag, opts[key]
        elif key in template_model:
            where, raw = f"model.{key} in {template_path}", template_model[key]
        else:
            continue
        check_model_value(where, raw, unit, scale, name)
        given[name] = (raw * scale, where, raw, unit)
    return given


def model_constants(design, given: dict, source: str = "auto", progress=None):
    """Model constants: from ``source`` (the tiers of :mod:`metagen.calibration`), then the
    user's (see :func:`user_constants`). A rejection of a user's value names it as the user
    wrote it; a rejection of a mapped or calibrated one is :class:`ModelUnavailable`.
    Returns (ModelParams, the tier's info)."""
    from ..calibration import params_for

    y = given.get("youngs")
    try:
        p, info = params_for(design, source, youngs=None if y is None else y[0], progress=progress)
        over = {n: v[0] for n, v in given.items() if n != "youngs"}
        return (p.with_overrides(**over) if over else p), info
    except ParameterError as exc:
        if exc.name == "layers":  # the user's design: more layers than the model takes
            raise
        if exc.name in given:
            _, where, raw, unit = given[exc.name]
            raise ParameterError(where, raw, f"{exc.expected} (in {unit})") from exc
        how = "the mapping from its geometry" if source in ("auto", "mapped") else source
        raise ModelUnavailable(
            f"the model has no constants for this design: {how} gives {exc}"
        ) from exc


def resolve(opts: dict, *, printer: str | None = None, strict_model: bool = True) -> Resolved:
    """The one resolver every command uses: a design (defaults < template < flags), the
    model's constants (mapped < template [model] < flags), the template's metadata and the
    printer profile. The user's own values are always checked, so no command accepts what
    another rejects; with ``strict_model=False`` a design whose mapped constants the model
    cannot take resolves with ``params = None`` and the reason in ``model_error``."""
    from ..io.templates import load_printer, load_template
    from ..io.templates import resolve as find

    if "method" in opts:
        from ..model import METHODS

        if opts["method"] not in METHODS:
            raise ParameterError("--method", opts["method"], "one of " + ", ".join(METHODS))
    template = opts.get("template")
    design = design_from_options(template, **{k: opts.get(k) for k in DESIGN_OPTS})
    meta, tmodel, path = {}, {}, None
    if template:
        _, meta, tmodel = load_template(template)
        path = find(template)
    given = user_constants(opts, tmodel, path)
    source = opts.get("constants") or tmodel.get("constants") or "auto"
    if source not in SOURCES:
        where = "--constants" if opts.get("constants") else f"model.constants in {path}"
        raise ParameterError(where, source, "one of " + ", ".join(SOURCES))
    prof = load_printer(printer) if printer is not None else None
    info = {"requested": source, "used": source, "hint": None}
    try:
        if source in ("fe", "fe-anchored"):  # a calibration may run: show its progress
            with progress_bar(f"calibrating by finite elements ({source})") as update:
                found = model_constants(design, given, source, lambda f, _: update(f))
        else:
            found = model_constants(design, given, source)
        (params, info), error = found, None
    except MetagenError as exc:  # the mapping's range, the model's layers, the FE tier
        if isinstance(exc, ParameterError) and exc.name != "layers":
            raise
        if strict_model:
            raise
        params, error = None, str(exc)
    return Resolved(design, params, meta, prof, error, info)


def attach_tier(pr: dict, info: dict) -> dict:
    """Say in a prediction which tier gave its constants (``model.source.constants``), what
    the calibration was, and the hint when there was none."""
    m = pr.setdefault("model", {})
    m.setdefault("source", {})["constants"] = info.get("used")
    m["constants_requested"] = info.get("requested")
    if info.get("calibration") is not None:
        m["calibration"] = info["calibration"]
    if info.get("anchor") is not None:
        m["anchor"] = info["anchor"]
    if info.get("hint"):
        m["hint"] = info["hint"]
    return pr


def announce(text: str) -> None:
    """A line for a terminal's stderr about work that will take a while; nothing otherwise."""
    if sys.stderr.isatty():
        typer.echo(f"metagen: {text}", err=True)


def check_name(name: str) -> None:
    if not NAME_RE.match(name) or ".." in name:
        raise ParameterError(
            "--name",
            name,
            "a plain file name: letters, digits, '.', '_' "
            "or '-', not starting with '.', no path separators or '..'",
        )


# ------------------------------------------------------------------------ errors, output
def fail(exc: BaseException) -> None:
    message = " ".join(str(exc).split())  # one paragraph, whatever the message held
    typer.echo(f"metagen: error: {message}", err=True)
    raise typer.Exit(getattr(exc, "exit_code", 1))


def describe(opts: dict) -> str:
    """The design a command was asked for, in one short phrase (for internal errors)."""
    keys = ("template", *DESIGN_OPTS, *MODEL_OPTS, "delta", "method")
    given = [f"{k}={opts[k]}" for k in keys if opts.get(k) is not None]
    return ", ".join(given) if given else "the default design"


@contextlib.contextmanager
def guard(what: str, opts: dict | None = None):
    """Run a command's body: metagen's errors exit with their code and one paragraph; a
    closed pipe ends quietly (exit 0, as Unix tools do); anything else is an internal error:
    one line, exit 1, the traceback only with --debug or METAGEN_DEBUG=1."""
    try:
        yield
        sys.stdout.flush()
    except MetagenError as exc:
        fail(exc)
    except BrokenPipeError:
        _quiet_pipe()
        raise typer.Exit(0) from None
    except (typer.Exit, typer.Abort, KeyboardInterrupt):
        raise
    except Exception as exc:
        if DEBUG["on"]:
            raise
        design = describe(opts or {})
        typer.echo(
            f"metagen: internal error while {what} ({design}): {type(exc).__name__}: "
            f"{' '.join(str(exc).split())[:300]}. No partial file was left. Run again with "
            "`metagen --debug ...` or METAGEN_DEBUG=1 to see the traceback, and please report it.",
            err=True,
        )
        raise typer.Exit(1) from None


def _quiet_pipe() -> None:
    """Point stdout at /dev/null so the interpreter's final flush does not fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def table(rows) -> str:
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k.ljust(width)}  {v}" for k, v in rows)


def echo(text: str = "", nl: bool = True) -> None:
    typer.echo(text, nl=nl)


@contextlib.contextmanager
def progress_bar(label: str, total: int = 100):
    """A progress bar on a terminal's stderr; nothing at all when stderr is not a terminal.
    Yields ``update(fraction)``."""
    if not sys.stderr.isatty():
        yield lambda fraction: None
        return
    with typer.progressbar(length=total, label=label, file=sys.stderr) as bar:
        done = [0]

        def update(fraction: float) -> None:
            now = int(total * min(max(fraction, 0.0), 1.0))
            if now > done[0]:
                bar.update(now - done[0])
                done[0] = now

        yield update


def fmt(value, spec: str = ".5f", none: str = "none") -> str:
    """A number for the console; never a bare 'nan'."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return none
    return format(value, spec)
