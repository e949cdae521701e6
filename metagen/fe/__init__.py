"""The finite-element tier: the spring model's constants from the design's own geometry.

A pure library (gmsh for the geometry and mesh, scikit-fem for the element, scipy for the
solves); nothing here writes files except :func:`cached_calibrate`, into the folder it is
given. Entry points: :func:`calibrate` (constants with their convergence), :func:`analyze`
(one mesh), :func:`contact_geometry` (theta_c and r from the contour).
"""

from importlib import import_module

# name -> module: importing metagen.fe (or its cache) loads none of the FE machinery until
# a name that needs it is used (PEP 562)
_WHERE = {
    "LEVELS": "results",
    "FEAnalysis": "results",
    "FECalibration": "results",
    "MeshStats": "results",
    "Mode": "results",
    "analyze": "analysis",
    "calibrate": "analysis",
    "cache_key": "cache",
    "cached_calibrate": "cache",
    "ContactGeometry": "contact",
    "contact_geometry": "contact",
    "RESIN": "material",
    "Material": "material",
    "FEError": "errors",
    "FESolveError": "errors",
    "MeshingError": "errors",
    "FULL": "geometry",
    "REDUCED": "geometry",
    "Domain": "geometry",
    "MeshSize": "geometry",
}


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
