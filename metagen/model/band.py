"""How far to trust a mapped prediction: the onsets' 90 % band from the surrogate's own
uncertainty (:mod:`metagen.model.surrogate`) for k and k_b and the contour construction's
resolution for theta_c and r.

Each mapped constant's log-ratio has an sd; the band is the 5th to 95th
percentile of delta_b and delta_c over a fixed set of draws of the four constants (log-normal,
independent, the same draws for every design, so bands are deterministic and neighbouring
designs' bands are smooth), each draw through the screen's closed forms
(:func:`metagen.model.predict.closed_forms`). Vectorised: the map draws a band for every cell.
"""

from __future__ import annotations

import math

import numpy as np

from .params import MODEL_LIMITS, ModelParams
from .predict import closed_forms

BAND_DRAWS = 128
PERCENTILES = (5.0, 95.0)


DRAWS_FILE = "band_draws.json"  # package data: the draws below, as made by compute_draws


def compute_draws() -> np.ndarray:
    """(BAND_DRAWS, 4) standard normal draws: a scrambled Sobol set's inverse normal."""
    from scipy.stats import norm, qmc

    u = qmc.Sobol(d=4, scramble=True, seed=7).random(BAND_DRAWS)
    return norm.ppf(np.clip(u, 1e-6, 1 - 1e-6))


def draws_record() -> dict:
    """What :data:`DRAWS_FILE` holds: :func:`compute_draws` and the scipy that made them."""
    import scipy

    return {
        "how": "scipy.stats.qmc.Sobol(d=4, scramble=True, seed=7).random(128), clipped to "
        "[1e-6, 1 - 1e-6], through scipy.stats.norm.ppf (metagen.model.band.compute_draws)",
        "scipy": scipy.__version__,
        "draws": compute_draws().tolist(),
    }


def _draws() -> np.ndarray:
    """The fixed draws, read from the package: importing scipy.stats to make them took 1.3 s
    of `metagen predict`'s 2.2 s for a mapped design, and a table read back is the same set
    under any scipy (a new Sobol scrambling would otherwise move every band)."""
    import json
    from importlib import resources

    text = resources.files("metagen.model").joinpath(DRAWS_FILE).read_text()
    return np.array(json.loads(text)["draws"], dtype=float)


_Z: list[np.ndarray] = []


def band_rows(k, kb, theta_c, r, sd, a0, h0, R, n, J, Y, toothed) -> dict:
    """The onsets' band of N designs (arrays; ``sd``: dict of the four log-ratio sds).
    Returns ``delta_b`` and ``delta_c`` as (N, 2) arrays of the band's ends (NaN where more
    than a tenth of the draws have no such onset: the band is then not a band) and
    ``no_onset_share`` of each, the share of draws without it."""
    if not _Z:
        _Z.append(_draws())
    z = _Z[0]
    col = lambda v: np.asarray(v, dtype=float)[:, None]  # noqa: E731
    kk = col(k) * np.exp(col(sd["k"]) * z[None, :, 0])
    bb = col(kb) * np.exp(col(sd["kb"]) * z[None, :, 1])
    # no teeth: no contact arms, theta_c stays at its floor's right angle
    tt = np.where(
        col(toothed), col(theta_c) * np.exp(col(sd["theta_c"]) * z[None, :, 2]), col(theta_c)
    )
    tt = np.minimum(tt, 0.5 * math.pi - 2.0 * MODEL_LIMITS["alpha"][0])
    rr = col(r) * np.exp(col(sd["r"]) * z[None, :, 3])
    f = closed_forms(kk, bb, kk * rr * rr, col(a0), tt, col(h0), col(R), col(n), col(J), col(Y))
    out = {}
    for key in ("delta_b", "delta_c"):
        v = f[key]
        missing = ~np.isfinite(v)
        share = missing.mean(axis=1)
        # only rows with a band: an all-NaN row would warn (and warnings filters are not
        # thread-safe, so a Dask worker cannot silence it)
        ends = np.full((len(v), 2), np.nan)
        banded = share <= 0.1
        if banded.any():
            ends[banded] = np.nanpercentile(
                np.where(missing, np.nan, v)[banded], PERCENTILES, axis=1
            ).T
        out[key] = ends
        out[f"{key}_no_onset_share"] = share
    return out


def onset_band(p: ModelParams) -> dict:
    """The 90 % band of delta_b and delta_c for one design's mapped constants ``p``: each
    [lo, hi] or None with the reason, and ``why``, how the band was made. Constants not from
    the surrogate (the paper's, FE's, a user's) carry no surrogate uncertainty: no band."""
    sd = p.source.get("uncertainty_sd")
    if not sd:
        return {
            "delta_b": None,
            "delta_c": None,
            "why": "the paper's calibrated constants"
            if p.source.get("k") == "paper"
            else "constants not from the surrogate carry no band of its",
        }
    b = band_rows(
        [p.k],
        [p.kb],
        [p.theta_c],
        [p.r],
        {k: [v] for k, v in sd.items()},
        [p.a0],
        [p.h0],
        [p.mean_radius],
        [p.n],
        [p.J],
        [p.youngs],
        [p.alpha > MODEL_LIMITS["alpha"][0]],
    )
    out = {}
    notes = []
    toothless = p.alpha <= MODEL_LIMITS["alpha"][0]
    for key in ("delta_b", "delta_c"):
        if key == "delta_c" and toothless:
            out[key] = None
            notes.append(
                "no delta_c: the contour has no contact arms (no teeth, or teeth that never meet)"
            )
            continue
        lo, hi = b[key][0]
        share = float(b[f"{key}_no_onset_share"][0])
        out[key] = None if not (math.isfinite(lo) and math.isfinite(hi)) else [float(lo), float(hi)]
        if 0 < share:
            notes.append(f"{share:.0%} of the draws have no {key}")
    out["why"] = (
        f"the 5th to 95th percentile of the screen's onsets over {BAND_DRAWS} draws of k and "
        "k_b from the surrogate's predictive uncertainty (with the FE data's own mesh error) "
        "and of theta_c and r from the contour construction's resolution (a print error in "
        "the hinges moves them further: metagen calibrate --sensitivity)"
    )
    if notes:
        out["note"] = "; ".join(notes) + " (where more than a tenth have none: no band)"
    return out
