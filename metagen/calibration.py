"""Where the spring model's constants come from: the tiers, and the choice between them.

- ``paper``: the paper's calibrated constants (k 1331 N/m, k_b 8.4e-4 N m, alpha 0.54 rad,
  r 4.7 mm), exact for its design only;
- ``mapped``: :func:`metagen.model.params_from_design`, the paper's constants scaled by rules
  of thumb (axial compliance, hinge width cubed, throat ratio, r = c);
- ``fe``: the finite-element tier's own constants for this design (:mod:`metagen.fe`): k and
  k_b from the linear compression and torsion of the clamped part, theta_c (alpha) and r from
  the contour's contact geometry;
- ``fe-anchored``: the paper's constants times the FE ratio of this design to the paper's
  (the paper's experiment stays the anchor, FE carries the change of shape);
- ``auto`` (the default): ``fe-anchored`` when calibrations of this design and of the paper's
  are both in the cache, else ``mapped``, with a one-line hint.

The FE results are cached in the user's cache folder (``$METAGEN_CACHE``, else
``$XDG_CACHE_HOME/metagen``, else ``~/.cache/metagen``), keyed by the design and the FE
settings, so a second request costs a file read.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace
from pathlib import Path

from .design import Design
from .errors import MetagenError

SOURCES = ("auto", "paper", "mapped", "fe", "fe-anchored")
LEVELS = ("coarse", "default", "fine")
FE_YOUNGS_PA = 3.63e6  # the FE tier's resin (metagen.fe.elasticity.RESIN, 3.63 MPa)
HINT = "metagen calibrate with the same options gives constants from mechanics (FE)"


class CalibrationUnavailable(MetagenError):
    """The FE tier has no constants for this design (see the message for why)."""

    exit_code = 1


def cache_dir() -> Path:
    """The folder FE calibrations are kept in."""
    if os.environ.get("METAGEN_CACHE"):
        return Path(os.environ["METAGEN_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "metagen"


def _same_shape(design: Design) -> Design:
    """The design as the FE sees it: tolerance and the model's layer count do not change the
    FE's mesh, so they are not part of what is calibrated (the key stays the same)."""
    return replace(design, tolerance=Design().tolerance)


def _index_path() -> Path:
    return cache_dir() / "index.json"


def _light_key(design: Design, level: str) -> str:
    """A key that needs no FE import: which designs (at which level) have been calibrated."""
    import hashlib
    import json

    blob = json.dumps({"design": design.to_dict(), "level": level}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def _index() -> dict:
    import json

    try:
        return json.loads(_index_path().read_text())
    except (OSError, ValueError):
        return {}


def _remember(design: Design, level: str) -> None:
    """Note in the cache's index that this design is calibrated (atomically, and under a
    lock: processes sharing the cache, a sweep's workers say, must not drop each other's)."""
    import contextlib
    import fcntl
    import json
    import tempfile

    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with open(folder / ".index.lock", "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            idx = _index()
            idx[_light_key(design, level)] = True
            fd, tmp = tempfile.mkstemp(dir=folder, prefix=".index-", suffix=".tmp")
            with os.fdopen(fd, "w") as f:
                json.dump(idx, f, sort_keys=True)
            os.replace(tmp, _index_path())
    except OSError:  # an index is only a shortcut: without it lookups import the FE tier
        with contextlib.suppress(NameError, OSError):
            Path(tmp).unlink(missing_ok=True)


def fe_calibration(
    design: Design, level: str = "default", *, cached_only: bool = False, progress=None
):
    """(calibration, came from the cache) for ``design`` at mesh ``level``; None when
    ``cached_only`` and there is none. Raises the FE tier's errors (exit 1) on failure.

    A cached-only lookup of a design never calibrated costs a small JSON read: the FE tier
    (0.35 s of imports) is only loaded for designs the index says are in the cache."""
    d = _same_shape(design)
    if cached_only and not _index().get(_light_key(d, level)):
        return None
    from .fe.cache import cached_calibrate, lookup

    if cached_only:
        found = lookup(d, cache_dir(), level)
        return None if found is None else (found, True)
    out = cached_calibrate(d, cache_dir(), level, progress=progress)
    _remember(d, level)
    return out


def _fe_constants(cal, need_contact: bool = True) -> dict:
    """SI constants from a calibration. A contour without teeth has no contact geometry:
    alpha and r are then None, or an error where ``need_contact`` (the anchor)."""
    c = cal.constants
    missing = c["alpha_rad"] is None or c["arm_radius_mm"] is None
    if missing and need_contact:
        raise CalibrationUnavailable(
            "the FE tier has no contact constants for this design: "
            + (cal.contact_error or "the contour gives no contact geometry")
        )
    return {
        "k": c["k_N_per_m"],
        "kb": c["kb_N_m"],
        "alpha": None if missing else c["alpha_rad"],
        "r": None if missing else c["arm_radius_mm"] * 1e-3,
    }


def _mapped_contact(base, new: dict, how: dict, why: str | None) -> list[str]:
    """A contour without teeth has no contact arms for the FE tier to measure, and none for
    the surrogate either: alpha is the model's floor (no self-contact, delta_c none with
    that reason) and r the surrogate's, and the source says so; k and k_b still come from
    FE. The cheap tier and the FE tier agree on the teeth (one test,
    :func:`metagen.part.features.toothed_rows`), so this is no extrapolation; returns the
    surrogate's own, if any."""
    reason = why or "the contour gives no contact geometry"
    for key in ("alpha", "r"):
        new[key] = getattr(base, key)
        how[key] = (
            f"surrogate: none, the FE tier has no contact geometry for this contour: {reason}"
        )
    return [f"alpha and r: {r}" for r in base.source.get("extrapolation", [])]


def summary(cal, cached: bool) -> dict:
    """What a prediction records of the calibration it used."""
    res = cal.result
    return {
        "level": res.level,
        "mesh": {
            "elements": res.mesh.elements,
            "dofs": res.mesh.dofs,
            "size_mm": list(res.mesh.size_mm),
            "algorithm_3d": res.mesh.algorithm_3d,
            "wall_size_repair": res.mesh.wall_size_repair,
            "wall_surfaces": res.mesh.wall_surfaces,
        },
        "Yeff_over_Y": res.Yeff_over_Y,
        "Gs0_over_Y": res.Gs0_over_Y,
        "delta_b_fe": res.delta_b,
        "mode_family": res.mode_family,
        "convergence": cal.convergence,
        "cached": cached,
    }


def params_for(
    design: Design,
    source: str = "auto",
    *,
    youngs: float | None = None,
    level: str = "default",
    progress=None,
):
    """The model's constants for ``design`` from ``source`` (see the module docstring), as
    (ModelParams, info); ``info`` says which source was used and why, and for FE sources
    what the calibration was. ``youngs`` in Pa scales every stiffness; ``progress(fraction,
    stage)`` follows any calibration that has to run."""
    from .model import params_from_design
    from .model.params import PAPER_ALPHA, PAPER_K, PAPER_KB, PAPER_R_MM, PAPER_Y, SHAPE_FIELDS

    if source not in SOURCES:
        from .errors import ParameterError

        raise ParameterError("--constants", source, "one of " + ", ".join(SOURCES))
    base = params_from_design(design, youngs=youngs)
    y = PAPER_Y if youngs is None else youngs
    info = {"requested": source, "used": source, "hint": None}
    if source == "mapped":
        return base, info
    if source == "paper":
        p = replace(
            base,
            k=PAPER_K * y / PAPER_Y,
            kb=PAPER_KB * y / PAPER_Y,
            alpha=PAPER_ALPHA,
            r=PAPER_R_MM * 1e-3,
            source={
                **{k: "paper" for k in ("k", "kb", "alpha", "r")},
                "youngs": base.source.get("youngs", "paper"),
                # the paper's constants hold at the paper's shape only: every departure
                "extrapolation": [
                    f"{f} = {getattr(design, f):g} (the paper's constants are its, "
                    f"{getattr(Design(), f):g})"
                    for f in SHAPE_FIELDS
                    if getattr(design, f) != getattr(Design(), f)
                ],
            },
        )
        return p, info
    if source == "auto":
        mine = fe_calibration(design, level, cached_only=True)
        ref = None if mine is None else fe_calibration(Design(), level, cached_only=True)
        if mine is None or ref is None:
            info.update(used="mapped", hint=HINT)
            return base, info
        source = info["used"] = "fe-anchored"
        pair = (mine, ref)
    elif source == "fe":
        pair = (fe_calibration(design, level, progress=progress), None)
    else:
        first, second = progress, progress
        if progress is not None:  # two calibrations: each half of the bar
            first = lambda f, s: progress(0.5 * f, s)  # noqa: E731
            second = lambda f, s: progress(0.5 + 0.5 * f, s)  # noqa: E731
        pair = (
            fe_calibration(design, level, progress=first),
            fe_calibration(Design(), level, progress=second),
        )
    (cal, cached), ref = pair[0], pair[1]
    fe = _fe_constants(cal, need_contact=False)
    info["calibration"] = summary(cal, cached)
    if source == "fe":
        scale = y / FE_YOUNGS_PA
        new = {"k": fe["k"] * scale, "kb": fe["kb"] * scale, "alpha": fe["alpha"], "r": fe["r"]}
        how = {
            "k": "fe: linear compression of the clamped part",
            "kb": "fe: linear small torsion of the clamped part",
            "alpha": "fe: contact geometry of the contour",
            "r": "fe: contact geometry of the contour",
        }
    else:
        rcal, _ = ref
        pf = _fe_constants(rcal)
        info["anchor"] = {
            "paper_design": summary(rcal, True),
            "fe_over_paper_at_paper_design": {
                "k": pf["k"] / PAPER_K,
                "kb": pf["kb"] / PAPER_KB,
                "alpha": pf["alpha"] / PAPER_ALPHA,
                "r": pf["r"] / (PAPER_R_MM * 1e-3),
            },
        }
        new = {
            "k": PAPER_K * (y / PAPER_Y) * fe["k"] / pf["k"],
            "kb": PAPER_KB * (y / PAPER_Y) * fe["kb"] / pf["kb"],
        }
        if fe["alpha"] is not None:
            theta_paper = 0.5 * math.pi - 2 * PAPER_ALPHA
            theta = (
                theta_paper * (0.5 * math.pi - 2 * fe["alpha"]) / (0.5 * math.pi - 2 * pf["alpha"])
            )
            new["alpha"] = 0.5 * (0.5 * math.pi - theta)
            new["r"] = PAPER_R_MM * 1e-3 * fe["r"] / pf["r"]
        how = {k: "fe-anchored: the paper's value x FE(design) / FE(paper's design)" for k in new}
    far = []
    if fe["alpha"] is None:
        far = _mapped_contact(base, new, how, cal.contact_error)
        info["hint"] = (
            "alpha and r are the mapping's: the FE tier has no contact geometry for this "
            "contour (" + (cal.contact_error or "none found") + ")"
        )
    src = {**how, "youngs": base.source.get("youngs", "paper"), "extrapolation": far}
    return replace(base, source=src, **new), info  # replace() re-runs the model's checks


NECK_ERROR_MM = 0.05  # the print error a hinge may carry (half the Form 2's resolution)


def sensitivity(
    design: Design,
    level: str = "coarse",
    neck_error_mm: float = NECK_ERROR_MM,
    base_delta_b: float | None = None,
):
    """How far to trust a calibrated onset: the linear FE delta_b of the design with its
    thinnest hinge ``neck_error_mm`` thicker and thinner (c moved by the amount that does it,
    from the analytic ligaments), at the ``level`` mesh. Returns d delta_b / d c, the delta_b
    changes and the c values, or the reason a side has no design (its pores would touch)."""
    from .errors import ParameterError

    h = 1e-4 * design.c
    slope = (
        replace(design, c=design.c + h, min_beam=None).thinnest_ligament
        - replace(design, c=design.c - h, min_beam=None).thinnest_ligament
    ) / (2 * h)  # mm per mm
    dc = neck_error_mm / abs(slope)
    import time

    t0 = time.perf_counter()
    base = (
        base_delta_b
        if base_delta_b is not None
        else fe_calibration(design, level)[0].result.delta_b
    )
    out = {"level": level, "neck_error_mm": neck_error_mm, "dc_mm": dc, "delta_b": base}
    sides, designs = {}, {}
    for name, c in (("thicker_neck", design.c - dc), ("thinner_neck", design.c + dc)):
        try:
            designs[name] = replace(design, c=c, min_beam=None)  # c itself, not min_beam's
        except ParameterError as exc:
            sides[name] = {"c_mm": c, "delta_b": None, "reason": str(exc)}
    from .fe.forked import side_by_side

    onsets = side_by_side(
        {
            name: (lambda d=d: fe_calibration(d, level)[0].result.delta_b)
            for name, d in designs.items()
        }
    )
    for name, d in designs.items():
        db, c = onsets[name], d.c
        sides[name] = {
            "c_mm": c,
            "hinge_mm": d.thinnest_ligament,
            "delta_b": db,
            "relative_change": (db - base) / base,
        }
    out.update({name: sides[name] for name in ("thicker_neck", "thinner_neck")})
    lo, hi = sides["thicker_neck"]["delta_b"], sides["thinner_neck"]["delta_b"]
    if lo is not None and hi is not None:
        out["d_delta_b_d_c_per_mm"] = (hi - lo) / (2 * dc)
        # the local power law delta_b ~ c^p that the study found near -22
        out["exponent_in_c"] = math.log(hi / lo) / math.log((design.c + dc) / (design.c - dc))
    out["seconds"] = time.perf_counter() - t0
    return out
