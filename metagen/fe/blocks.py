"""Structured second-order tetrahedral meshes of simple solids (a box, a tube) for the
nonlinear tier's closed-form checks: a grid of hexahedra, each cut into six tetrahedra about
its main diagonal, with the mid-edge nodes on a grid twice as fine, then mapped. Mapping the
mid-edge nodes too puts them on the exact curved surfaces (a tube's walls).

A grid cut the same way in every cell is chiral: its diagonals all lean one way, and a
tube meshed so couples torsion to axial force linearly, a discrete Poynting effect of the
mesh's own. Every second cell along y (a tube's circumference) is cut mirrored, which keeps
the faces conforming and makes the mesh mirror-symmetric, so no such coupling exists."""

from __future__ import annotations

import math

import numpy as np

from .geometry import Domain, FEMesh, MeshSize

# the six tetrahedra of the unit cube about its diagonal 0-7 (corner c = x + 2 y + 4 z)
_KUHN = np.array(
    [[0, 1, 3, 7], [0, 3, 2, 7], [0, 2, 6, 7], [0, 6, 4, 7], [0, 4, 5, 7], [0, 5, 1, 7]]
)
_EDGES = ((0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3))  # scikit-fem's P2 edge order


def _grid_tets(nx: int, ny: int, nz: int):
    """Tets as fine-grid index triples (E, 10, 3) of an nx x ny x nz hex grid."""
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    base = np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1)  # (H, 3)
    corner = np.array([[c & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)])
    cut = np.where((base[:, 1] % 2 == 1)[:, None, None], _KUHN ^ 2, _KUHN)  # mirrored in y
    verts = 2 * (base[:, None, None, :] + corner[cut])  # (H, 6, 4, 3)
    verts = verts.reshape(-1, 4, 3)
    mids = np.stack([(verts[:, a] + verts[:, b]) // 2 for a, b in _EDGES], axis=1)
    return np.concatenate([verts, mids], axis=1)


def _number(idx: np.ndarray, shape, periodic_y: bool):
    """Node numbers of fine-grid indices (wrapping y when periodic), and the used indices."""
    ix, iy, iz = idx[..., 0], idx[..., 1], idx[..., 2]
    if periodic_y:
        iy = iy % shape[1]
    flat = (ix * shape[1] + iy) * shape[2] + iz
    used, inv = np.unique(flat.ravel(), return_inverse=True)
    gi = np.stack(np.unravel_index(used, shape), axis=1)
    return inv.reshape(flat.shape), gi


def _orient(nodes: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Swap vertices 1 and 2 (and the matching edges) of tets with negative volume."""
    X = nodes[tets[:, :4]]
    vol = np.einsum("ei,ei->e", np.cross(X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]), X[:, 3] - X[:, 0])
    bad = vol < 0
    t = tets.copy()
    # swapping v1 <-> v2: edges 01<->02 (4<->6), 12 stays (5), 13<->23 (8<->9), 03 stays
    t[bad] = t[bad][:, [0, 2, 1, 3, 6, 5, 4, 7, 9, 8]]
    return t


def _mesh(nodes, tets, groups, z_top) -> FEMesh:
    return FEMesh(nodes, tets, groups, {}, Domain(0, None, False), MeshSize(), z_top, 0.5 * z_top)


def box(lx: float, ly: float, lz: float, n: tuple[int, int, int]) -> FEMesh:
    """The box [0, lx] x [0, ly] x [0, lz] with n hexes a side; groups ``bottom``/``top``
    (z = 0 / lz), ``x0``/``x1``, ``y0``/``y1``."""
    nx, ny, nz = n
    idx = _grid_tets(nx, ny, nz)
    shape = (2 * nx + 1, 2 * ny + 1, 2 * nz + 1)
    tets, gi = _number(idx, shape, False)
    nodes = gi / (np.array(shape) - 1.0) * np.array([lx, ly, lz])
    groups = {
        "bottom": np.flatnonzero(gi[:, 2] == 0),
        "top": np.flatnonzero(gi[:, 2] == shape[2] - 1),
        "x0": np.flatnonzero(gi[:, 0] == 0),
        "x1": np.flatnonzero(gi[:, 0] == shape[0] - 1),
        "y0": np.flatnonzero(gi[:, 1] == 0),
        "y1": np.flatnonzero(gi[:, 1] == shape[1] - 1),
    }
    return _mesh(nodes, _orient(nodes, tets), groups, lz)


def tube(r_inner: float, r_outer: float, height: float, n: tuple[int, int, int]) -> FEMesh:
    """The tube r_inner <= r <= r_outer, 0 <= z <= height, with n = (radial, around, axial)
    hexes; every node on the exact walls. Groups ``bottom``, ``top``, ``inner``, ``outer``."""
    nr, nt, nz = n
    if nt % 2:
        raise ValueError(f"a tube needs an even number of cells around, not {nt}")
    idx = _grid_tets(nr, nt, nz)
    shape = (2 * nr + 1, 2 * nt, 2 * nz + 1)  # around wraps: 2 nt distinct fine indices
    tets, gi = _number(idx, shape, True)
    r = r_inner + (r_outer - r_inner) * gi[:, 0] / (shape[0] - 1)
    t = 2.0 * math.pi * gi[:, 1] / shape[1]
    z = height * gi[:, 2] / (shape[2] - 1)
    nodes = np.column_stack([r * np.cos(t), r * np.sin(t), z])
    groups = {
        "bottom": np.flatnonzero(gi[:, 2] == 0),
        "top": np.flatnonzero(gi[:, 2] == shape[2] - 1),
        "inner": np.flatnonzero(gi[:, 0] == 0),
        "outer": np.flatnonzero(gi[:, 0] == shape[0] - 1),
    }
    return _mesh(nodes, _orient(nodes, tets), groups, height)
