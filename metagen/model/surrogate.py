"""The cheap tier's constants with their uncertainty: Gaussian-process regression on FE data.

The spring model's stiffnesses k and k_b are each the paper's times exp(y), y the
log-ratio of the FE tier's value for the design to its value for the paper's design (the
anchoring of ``--constants fe-anchored``). y is a Gaussian process over the design's
geometric measures (:class:`metagen.part.features.Features`, all smooth in the design):

    y(x) = beta . [1, x]  +  GP(0, s^2 Matern52(x, x'; lengthscales)) + noise

the mean a power law in the measures (least squares, the physics: k follows the beams'
axial compliance, k_b the hinges' w^3), the GP the rest. Its predictive standard deviation
is the surrogate's own uncertainty: small near FE data, growing to the prior's away from
it, so a design far from the data says so by its band, not by a flag alone.

The contact constants theta_c and r are not fitted: the FE tier measures them on the contour
alone (:func:`metagen.fe.contact.contact_geometry`), so the cheap tier computes the same
construction (:func:`metagen.part.features.contact_rows`). A process fitted to them was
off by a factor 760 on a held-out design whose teeth nearly touch (theta_c near 0).

The fitted processes (training inputs, targets, hyperparameters) are package data
(``surrogate.json``, written by :mod:`metagen.search.surrogate_fit` from the FE sweep's CSV,
``docs/fe_domain/``); loading solves each process's Cholesky factor once (a few ms). numpy
only, vectorised: the screen predicts thousands of candidates at once.
"""

from __future__ import annotations

import contextlib
import json
import math
from dataclasses import dataclass, replace
from functools import cached_property, lru_cache
from importlib import resources

import numpy as np

# the inputs x, each relative to the paper's design (zero there); see :func:`inputs`
INPUTS = ("compliance", "bending", "closing", "pitch", "a", "b", "c", "pores", "layers")
CONSTANTS = ("k", "kb")  # theta_c and r are the contour's geometry (params.constant_rows)
# the mean's power law: the measures that control each constant (the fitted mapping's,
# with k_b's stepping notch measure replaced by the smooth w^3 measure and the throat);
# the process takes every input
MEAN_INPUTS = {
    "k": ("compliance", "bending", "closing"),
    "kb": ("bending", "closing", "pitch", "a"),
}
Z90 = 1.6448536269514722  # the two-sided 90 % band of a normal: +- Z90 sigma
SQRT5 = math.sqrt(5.0)


def inputs(f: dict, paper: dict) -> np.ndarray:
    """The GP's inputs (N, len(INPUTS)) from feature arrays ``f`` (:func:`feature_rows` plus
    the design fields) and the paper's design's features ``paper`` (scalars)."""
    cols = [
        np.log(paper["compliance"] / f["compliance"]),
        np.log(f["bending"] / paper["bending"]),
        np.log(f["closing"] / paper["closing"]),
        np.log(f["pitch_z"] / paper["pitch_z"]),
        f["a"] - paper["a"],
        f["b"] - paper["b"],
        np.log(f["c"] / paper["c"]),
        np.log(f["pores"] / paper["pores"]),
        paper["layers"] / f["layers"] - 1.0,  # clamp effects fall off as 1 / layers
    ]
    return np.stack([np.asarray(c, dtype=float) for c in np.broadcast_arrays(*cols)], axis=1)


def matern52(A: np.ndarray, B: np.ndarray, lengthscale: np.ndarray, signal: float) -> np.ndarray:
    """s^2 (1 + sqrt5 r + 5 r^2 / 3) exp(-sqrt5 r), r the scaled distance (twice
    differentiable: the surrogate's constants have no steps and no kinks)."""
    a, b = A / lengthscale, B / lengthscale
    d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
    r = np.sqrt(np.maximum(d2, 0.0))
    return signal * signal * (1.0 + SQRT5 * r + (5.0 / 3.0) * r * r) * np.exp(-SQRT5 * r)


@dataclass(frozen=True)
class Process:
    """One constant's fitted process. ``X``, ``y``: the training data (inputs, log-ratios);
    ``beta``: the mean's coefficients on [1, x]; ``lengthscale``, ``signal``, ``noise``: the
    hyperparameters (noise the FE data's own scatter, as a standard deviation in y)."""

    name: str
    X: np.ndarray
    y: np.ndarray
    beta: np.ndarray
    lengthscale: np.ndarray
    signal: float
    noise: float

    def mean_fn(self, X: np.ndarray) -> np.ndarray:
        return self.beta[0] + X @ self.beta[1:]

    @cached_property
    def _solved(self):
        """(Cholesky factor of K + noise, K^-1 (y - mean)), once per process."""
        K = matern52(self.X, self.X, self.lengthscale, self.signal)
        L = np.linalg.cholesky(K + (self.noise**2 + 1e-10) * np.eye(len(self.y)))
        alpha = np.linalg.solve(L.T, np.linalg.solve(L, self.y - self.mean_fn(self.X)))
        return L, alpha

    def predict(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mean, standard deviation) of y at inputs X (N, D): the latent function's, the
        FE data's scatter added (what a new FE calibration would give)."""
        L, alpha = self._solved
        Ks = matern52(X, self.X, self.lengthscale, self.signal)
        mean = self.mean_fn(X) + Ks @ alpha
        v = np.linalg.solve(L, Ks.T) if len(X) else np.zeros((len(self.y), 0))
        var = self.signal**2 - (v * v).sum(0) + self.noise**2
        return mean, np.sqrt(np.maximum(var, self.noise**2))

    def prior_sd(self) -> float:
        """The standard deviation far from every FE point (the prior's, noise added)."""
        return math.sqrt(self.signal**2 + self.noise**2)

    def loo(self) -> tuple[np.ndarray, np.ndarray]:
        """Leave-one-out (predicted - FE, predicted sd) at each training point, closed form
        (the hyperparameters and mean kept)."""
        L, alpha = self._solved
        Kinv = np.linalg.inv(L).T @ np.linalg.inv(L)
        d = np.diag(Kinv)
        return -alpha / d, np.sqrt(1.0 / d)

    def to_dict(self) -> dict:
        return {
            "X": self.X.tolist(),
            "y": self.y.tolist(),
            "beta": self.beta.tolist(),
            "lengthscale": self.lengthscale.tolist(),
            "signal": self.signal,
            "noise": self.noise,
        }

    @classmethod
    def from_dict(cls, name: str, d: dict) -> Process:
        return cls(
            name=name,
            X=np.asarray(d["X"], dtype=float),
            y=np.asarray(d["y"], dtype=float),
            beta=np.asarray(d["beta"], dtype=float),
            lengthscale=np.asarray(d["lengthscale"], dtype=float),
            signal=float(d["signal"]),
            noise=float(d["noise"]),
        )


@dataclass(frozen=True)
class Surrogate:
    """The fitted processes and what they were fitted on (see the module docstring)."""

    processes: dict
    info: dict

    def predict(self, X: np.ndarray) -> dict:
        """{constant: (mean, sd)} of the log-ratios at inputs X."""
        return {n: p.predict(X) for n, p in self.processes.items()}

    def domain_sd(self, X: np.ndarray) -> np.ndarray:
        """k_b's predictive sd over its prior's, in (0, 1]: near 0 among the FE data, 1 far
        from all of it. Above :data:`OUTSIDE_SD` a design is outside the FE data."""
        p = self.processes["kb"]
        return p.predict(X)[1] / p.prior_sd()


OUTSIDE_SD = 0.5  # a design whose k_b is known to no better than half the prior's sd


def from_dict(d: dict) -> Surrogate:
    return Surrogate(
        {n: Process.from_dict(n, d["processes"][n]) for n in d["processes"]}, d.get("info", {})
    )


@lru_cache(maxsize=1)
def _text() -> str:
    return resources.files("metagen.model").joinpath("surrogate.json").read_text()


@lru_cache(maxsize=1)
def shipped() -> Surrogate:
    """The shipped surrogate (package data, ``metagen/model/surrogate.json``)."""
    return from_dict(json.loads(_text()))


_ACTIVE: list[Surrogate] = []


def load() -> Surrogate:
    """The surrogate in use: the shipped one, or one conditioned on new FE points inside
    :func:`conditioned`."""
    return _ACTIVE[-1] if _ACTIVE else shipped()


@contextlib.contextmanager
def conditioned(points):
    """Within the block, the surrogate also knows ``points``: (inputs x, {constant: the FE
    log-ratio}) pairs, e.g. the calibrations FE-in-the-loop just made. The hyperparameters
    stay the fit's; each process only gains data (its mean there becomes the FE value, up
    to the noise, and its neighbours move by the fitted lengths)."""
    base = load()
    procs = {}
    for name, p in base.processes.items():
        xs = [np.asarray(x, dtype=float) for x, y in points if name in y]
        ys = [float(y[name]) for _, y in points if name in y]
        procs[name] = replace(p, X=np.vstack([p.X, *xs]), y=np.concatenate([p.y, ys])) if xs else p
    _ACTIVE.append(Surrogate(procs, {**base.info, "conditioned_on": len(points)}))
    try:
        yield
    finally:
        _ACTIVE.pop()


def digest() -> str:
    """A digest of the shipped surrogate: what a cache of its predictions is keyed by."""
    import hashlib

    return hashlib.sha256(_text().encode()).hexdigest()[:16]
