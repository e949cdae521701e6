"""The finite-element tier: the spring model's constants from the design's own geometry.

A pure library (gmsh for the geometry and mesh, scikit-fem for the element, scipy for the
solves); nothing here writes files except :func:`cached_calibrate`, into the folder it is
given. Entry points: :func:`calibrate` (constants with their convergence), :func:`analyze`
(one mesh), :func:`contact_geometry` (theta_c and r from the contour).
"""

from .analysis import LEVELS, FEAnalysis, FECalibration, MeshStats, Mode, analyze, calibrate
from .cache import cache_key, cached_calibrate
from .contact import ContactGeometry, contact_geometry
from .elasticity import RESIN, Material
from .errors import FEError, FESolveError, MeshingError
from .geometry import FULL, REDUCED, Domain, MeshSize

__all__ = [
    "FULL",
    "LEVELS",
    "REDUCED",
    "RESIN",
    "ContactGeometry",
    "Domain",
    "FEAnalysis",
    "FECalibration",
    "FEError",
    "FESolveError",
    "Material",
    "MeshSize",
    "MeshStats",
    "MeshingError",
    "Mode",
    "analyze",
    "cache_key",
    "cached_calibrate",
    "calibrate",
    "contact_geometry",
]
