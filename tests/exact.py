"""Independent references for the tests: the exact volume, from the contour alone."""


def part_volume(design) -> float:
    """The exact solid's volume by quadrature over the contour (never from the mesh)."""
    return design.volume_exact
