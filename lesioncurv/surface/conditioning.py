"""Mesh conditioning: keep tiny triangles from blowing up per-area curvature densities.

Two cures, both topology-safe:

- :func:`clear_level` acts before marching cubes: grid values too close to the
  iso-level are pushed away from it, so no vertex lands within a small
  fraction of an edge of a grid node — the source of marching cubes' slivers
  (three vertices huddled round one node). It moves the surface by at most
  the clearance and cannot break manifoldness (it is still marching cubes of a
  generic field).
- :func:`collapse_short_edges` acts on a finished mesh: edges shorter than a
  length are collapsed in clusters (union-find over the short-edge graph),
  degenerate faces dropped; any cluster whose collapse would break the closed
  2-manifold, flip a face or change the Euler characteristic is left alone.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sparse
from numba import njit
from scipy import ndimage
from scipy.sparse.csgraph import connected_components

from lesioncurv.mesh import edge_face_counts, euler_characteristic, face_areas, face_cross
from lesioncurv.surface.topology import fans_per_vertex

__all__ = [
    "SLIVER_AREA_FRACTION",
    "area_spread",
    "clear_level",
    "clear_level_in_place",
    "collapse_short_edges",
    "remove_slivers",
    "sliver_faces",
]


def clear_level(field: np.ndarray, *, level: float, clearance: float) -> np.ndarray:
    """Return ``field`` with values near ``level`` moved to ``level ± clearance``.

    Values at or above the level go up, values below go down, so the sign
    pattern — hence the topology of the iso-surface — is unchanged.
    """
    result = np.array(field, dtype=np.float64, copy=True)
    clear_level_in_place(result, level=level, clearance=clearance)
    return result


@njit(cache=True, error_model="numpy")
def _clear_level_kernel(values: np.ndarray, level: float, clearance: float) -> None:
    """One pass of :func:`clear_level` over a flat float64 array, in place."""
    for index in range(values.shape[0]):
        value = values[index]
        if abs(value - level) < clearance:
            values[index] = level + clearance if value >= level else level - clearance


def clear_level_in_place(field: np.ndarray, *, level: float, clearance: float) -> None:
    """Apply :func:`clear_level` to a C-contiguous float64 array in place (no copy, one pass)."""
    if field.dtype != np.float64 or not field.flags.c_contiguous:
        raise ValueError("clear_level_in_place needs a C-contiguous float64 array")
    _clear_level_kernel(field.reshape(-1), float(level), float(clearance))


def area_spread(vertices: np.ndarray, faces: np.ndarray) -> dict[str, float]:
    """Return statistics of the triangle areas relative to their median (min, percentiles)."""
    areas = face_areas(vertices, faces)
    median = float(np.median(areas))
    relative = areas / median
    return {
        "faces": float(len(faces)),
        "median_area": median,
        "min_relative": float(relative.min()),
        "p01_relative": float(np.percentile(relative, 1)),
        "fraction_below_1e-2": float(np.mean(relative < 1e-2)),
        "fraction_below_1e-4": float(np.mean(relative < 1e-4)),
    }


def _defect_vertices(
    vertices: np.ndarray, faces: np.ndarray, old_normals: np.ndarray
) -> np.ndarray:
    """Return a mask of vertices at a defect of a collapsed mesh (or left without faces)."""
    n = len(vertices)
    edges, counts, directed = edge_face_counts(faces)
    defect = np.zeros(n, dtype=bool)
    defect[edges[(counts != 2) | (directed != 1)].reshape(-1)] = True
    normals = face_cross(vertices, faces)
    defect[faces[np.einsum("ij,ij->i", normals, old_normals) <= 0].reshape(-1)] = True
    # Pinched vertices (two fans), and vertices whose every face vanished (a
    # whole tiny sheet collapsed to a point).
    defect |= fans_per_vertex(faces, n) != 1
    return defect


def _collapse_clusters(
    vertices: np.ndarray,
    faces: np.ndarray,
    chosen: np.ndarray,
    *,
    max_radius: float,
    euler: int,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Return the mesh with the clusters of ``chosen`` edges collapsed, or None if none may be.

    Every cluster of vertices joined by chosen edges becomes one vertex at the
    cluster's mean. Clusters wider than ``max_radius``, and clusters whose
    collapse would leave a non-manifold edge or vertex, a flipped face, a
    vanished sheet or a different Euler characteristic, are left as they were.
    """
    n = len(vertices)
    blocked = np.zeros(n, dtype=bool)
    old_normals = face_cross(vertices, faces)
    for _attempt in range(20):
        keep = chosen[~(blocked[chosen[:, 0]] | blocked[chosen[:, 1]])]
        graph = sparse.coo_matrix((np.ones(len(keep)), (keep[:, 0], keep[:, 1])), shape=(n, n))
        n_clusters, cluster = connected_components(graph, directed=False)
        sizes = np.bincount(cluster, minlength=n_clusters)
        centre = (
            np.stack(
                [
                    np.bincount(cluster, weights=vertices[:, d], minlength=n_clusters)
                    for d in range(3)
                ],
                axis=1,
            )
            / sizes[:, None]
        )
        spread = np.linalg.norm(vertices - centre[cluster], axis=1)
        radius = np.asarray(ndimage.maximum(spread, labels=cluster, index=np.arange(n_clusters)))
        wide = radius[cluster] > max_radius
        if np.any(wide & ~blocked):
            blocked |= wide
            continue
        new_faces = cluster[faces]
        alive = (
            (new_faces[:, 0] != new_faces[:, 1])
            & (new_faces[:, 1] != new_faces[:, 2])
            & (new_faces[:, 2] != new_faces[:, 0])
        )
        new_faces = new_faces[alive]
        problem = _defect_vertices(centre, new_faces, old_normals[alive])
        if not np.any(problem):
            return (centre, new_faces) if euler_characteristic(new_faces) == euler else None
        # Block the clusters at the defects and their face neighbours.
        problem_faces = np.any(problem[new_faces], axis=1)
        near = np.zeros(n_clusters, dtype=bool)
        near[new_faces[problem_faces].reshape(-1)] = True
        near |= problem
        newly = near[cluster] & (sizes[cluster] > 1) & ~blocked
        if not np.any(newly):
            return None
        blocked |= newly
    return None


def collapse_short_edges(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    min_length: float,
    rounds: int = 3,
) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(vertices, faces)`` with edges shorter than ``min_length`` (mm) collapsed.

    Every cluster of vertices joined by short edges becomes one vertex at the
    cluster's mean. Clusters wider than ``min_length``, and clusters whose
    collapse would leave a non-manifold edge or vertex, a flipped face, a
    vanished sheet or a different Euler characteristic, are kept as they were.
    The input must be a closed oriented 2-manifold; so is the output.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    # χ of the used vertices: an unused one would be a defect, so no collapse is accepted then
    euler = euler_characteristic(faces)
    for _ in range(int(rounds)):
        edges, _, _ = edge_face_counts(faces)
        lengths = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
        short = edges[lengths < min_length]
        if len(short) == 0:
            break
        accepted = _collapse_clusters(vertices, faces, short, max_radius=min_length, euler=euler)
        if accepted is None:
            break
        vertices, faces = accepted
    return vertices, faces


#: A triangle smaller than this fraction of the median squared edge length is
#: a sliver: its curvature density (per-area quantities) is noise.
SLIVER_AREA_FRACTION = 1e-3


def sliver_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Return a mask of the faces whose area is below ``SLIVER_AREA_FRACTION`` × median edge²."""
    corners = vertices[faces]
    edges = corners - np.roll(corners, 1, axis=1)
    squared = np.einsum("fcd,fcd->fc", edges, edges)
    areas = 0.5 * np.linalg.norm(face_cross(vertices, faces), axis=1)
    return areas < SLIVER_AREA_FRACTION * float(np.median(squared))


def remove_slivers(
    vertices: np.ndarray, faces: np.ndarray, *, rounds: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """Return the mesh with the shortest edge of every sliver triangle collapsed.

    A sliver is a needle (one edge much shorter than the others: collapsing it
    moves the surface by half its length) or a cap (a corner close to the
    opposite edge: collapsing its shortest edge moves a vertex along the nearly
    flat surface). Collapses that would break the closed manifold, flip a face
    or change the Euler characteristic are not made (see
    :func:`collapse_short_edges`).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    euler = euler_characteristic(faces)
    for _ in range(int(rounds)):
        thin = faces[sliver_faces(vertices, faces)]
        if len(thin) == 0:
            break
        pairs = np.stack([thin, np.roll(thin, -1, axis=1)], axis=2)  # (f, 3, 2) edges
        lengths = np.linalg.norm(vertices[pairs[:, :, 0]] - vertices[pairs[:, :, 1]], axis=2)
        shortest = pairs[np.arange(len(thin)), np.argmin(lengths, axis=1)]
        accepted = _collapse_clusters(
            vertices, faces, shortest, max_radius=float(lengths.min(axis=1).max()), euler=euler
        )
        if accepted is None:
            break
        vertices, faces = accepted
    return vertices, faces
