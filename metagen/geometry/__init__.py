"""Geometry room: pore contour, carving and clamps as pure functions returning Manifolds."""

from .carve import (
    build_part,
    build_part_batch,
    build_part_naive,
    cylinder_segments,
    pore_polygon,
)

STRATEGIES = {"symmetric": build_part, "batch": build_part_batch, "naive": build_part_naive}

__all__ = [
    "STRATEGIES",
    "build_part",
    "build_part_batch",
    "build_part_naive",
    "cylinder_segments",
    "pore_polygon",
]
