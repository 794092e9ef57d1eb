"""Marching cubes that always returns a closed, outward-oriented 2-manifold.

scikit-image's Lewiner marching cubes is topologically consistent only where
no trilinear saddle sits exactly at the iso-level. On a binary mask at level
0.5 every ambiguous face (two diagonal voxels in, two out) has its saddle at
exactly 0.5, and the output there is non-manifold (edges in four faces) — the
prostate phantom's chains of edge-touching voxels are full of such faces.
Meshing at ``0.5 ∓ δ`` decides every ambiguity one way (the voxels joined or
separated), and snapping the vertices back to the edge midpoints gives exactly
the level-0.5 geometry with that consistent topology.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sparse
from skimage.measure import marching_cubes

__all__ = ["binary_surface", "level_set_surface"]

# Offset of the iso-level from 0.5 that decides ambiguous faces; any value far
# from float32 rounding and from the binary saddle values (0.25, 0.5) works.
_AMBIGUITY_OFFSET = 1.0 / 64.0


def _run_marching_cubes(field: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    """Return index-space vertices (float64) and outward faces of ``field > level``."""
    vertices, faces, _, _ = marching_cubes(
        field, level=level, method="lewiner", allow_degenerate=True
    )
    # scikit-image winds faces clockwise seen from the larger values in a
    # right-handed index frame; reverse them so that they point to smaller
    # values, i.e. out of the tissue (where the field is above the level).
    return vertices.astype(np.float64), np.ascontiguousarray(faces[:, ::-1], dtype=np.int64)


def _off_edge_vertices(vertices: np.ndarray, tolerance: float) -> np.ndarray:
    """Return a mask of vertices that do not lie on a grid edge (Lewiner's cube-centre points)."""
    off_integer = np.abs(vertices - np.round(vertices)) > tolerance
    return off_integer.sum(axis=1) != 1


def _recentre_interior_vertices(
    vertices: np.ndarray, faces: np.ndarray, interior: np.ndarray
) -> None:
    """Move Lewiner's extra cube-centre vertices to the mean of their neighbours, in place."""
    if not np.any(interior):
        return
    n = len(vertices)
    # Only the faces round the (few) interior vertices hold their neighbours.
    touching = faces[np.any(interior[faces], axis=1)]
    rows = touching[:, [0, 1, 1, 2, 2, 0]].reshape(-1)
    cols = touching[:, [1, 0, 2, 1, 0, 2]].reshape(-1)
    adjacency = sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)).tocsr()
    adjacency.data[:] = 1.0
    selected = adjacency[np.flatnonzero(interior)]
    vertices[interior] = (selected @ vertices) / selected.sum(axis=1).A


def binary_surface(
    region: np.ndarray, *, join_edge_neighbours: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(vertices, faces)`` of the level-0.5 marching-cubes surface of a binary array.

    Parameters
    ----------
    region : ndarray of bool, shape (a, b, c)
        The voxels, padded so that no foreground voxel touches the array border.
    join_edge_neighbours : bool
        How ambiguous faces are decided. True: voxels that share only an edge
        are joined by a tube (the foreground is 18-connected, the background
        6-connected). False: they are separated (foreground 6-connected,
        background 18-connected). Voxels that share only a corner are never
        joined (a closed manifold cannot join them at a point).

    Returns
    -------
    vertices : ndarray of float64, shape (n, 3)
        Index coordinates, every one at the midpoint of a grid edge (or, where
        Lewiner's algorithm adds one, at the mean of its neighbours).
    faces : ndarray of int64, shape (m, 3)
        Outward (towards the background) in a right-handed index frame.
    """
    field = region.astype(np.float32)
    level = 0.5 - _AMBIGUITY_OFFSET if join_edge_neighbours else 0.5 + _AMBIGUITY_OFFSET
    vertices, faces = _run_marching_cubes(field, level)
    interior = _off_edge_vertices(vertices, tolerance=4 * _AMBIGUITY_OFFSET)
    # Edge vertices sit at 0.5 ± δ along their edge: snap to the exact midpoint.
    vertices[~interior] = np.round(vertices[~interior] * 2.0) / 2.0
    _recentre_interior_vertices(vertices, faces, interior)
    return vertices, faces


def level_set_surface(field: np.ndarray, *, level: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(vertices, faces)`` of the iso-surface ``field == level``, outward from the inside.

    The caller keeps grid values away from ``level`` (see
    :func:`lesioncurv.surface.conditioning.clear_level`) so that no vertex falls
    on a grid node; vertex positions are then recomputed in float64 from the
    field (scikit-image works in float32).

    Parameters
    ----------
    field : ndarray of float, shape (a, b, c)
        Larger than ``level`` inside the tissue and below it on the array border.
    level : float
        Iso-value.

    Returns
    -------
    vertices : ndarray of float64, shape (n, 3)
        Index coordinates of ``field``'s grid.
    faces : ndarray of int64, shape (m, 3)
        Outward in a right-handed index frame.
    """
    vertices, faces = _run_marching_cubes(field, float(level))
    interior = _off_edge_vertices(vertices, tolerance=1e-3)
    on_edge = np.flatnonzero(~interior)
    points = vertices[on_edge]
    axis = np.argmax(np.abs(points - np.round(points)), axis=1)
    low = np.round(points).astype(np.int64)
    rows = np.arange(len(points))
    low[rows, axis] = np.floor(points[rows, axis]).astype(np.int64)
    high = low.copy()
    high[rows, axis] += 1
    value_low = field[tuple(low.T)].astype(np.float64)
    value_high = field[tuple(high.T)].astype(np.float64)
    fraction = (float(level) - value_low) / (value_high - value_low)
    exact = low.astype(np.float64)
    exact[rows, axis] += np.clip(fraction, 0.0, 1.0)
    vertices[on_edge] = exact
    _recentre_interior_vertices(vertices, faces, interior)
    return vertices, faces
