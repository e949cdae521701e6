"""Errors of the finite-element tier: each says what failed and what to try (exit code 1)."""

from __future__ import annotations

from ..errors import MetagenError


class FEError(MetagenError):
    """Base class of the finite-element tier's errors."""

    exit_code = 1


class MeshingError(FEError):
    """gmsh could not build or mesh the design's geometry."""


class FESolveError(FEError):
    """A linear solve or the buckling eigenproblem failed or gave a non-physical answer."""
