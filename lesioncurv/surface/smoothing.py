"""Vertex smoothing of a finished mesh (connectivity untouched, so manifoldness is kept)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sparse
from numba import njit

from lesioncurv.mesh import face_cross, sort_corners

__all__ = [
    "face_normals",
    "revert_folds",
    "revert_folds_with_normals",
    "taubin_smooth",
    "umbrella_operator",
]

# Taubin (1995) low-pass pair: a shrinking step then a slightly larger
# inflating one; pass-band frequency 1/λ + 1/μ ≈ 0.1.
_TAUBIN_LAMBDA = 0.5
_TAUBIN_MU = -0.53


@njit(cache=True)
def _neighbour_lists(
    start: np.ndarray,
    ahead: np.ndarray,
    behind: np.ndarray,
    indptr: np.ndarray,
    indices: np.ndarray,
) -> int:
    """Write CSR ``(indptr, indices)`` of each vertex's distinct neighbours, sorted; return
    how many ``indices`` are used.

    From the corners sorted by vertex (:func:`lesioncurv.mesh.sort_corners`):
    each row gathers its corners' two other vertices, then a sort and
    de-duplication of every (short) row: no global sort of all the edges.
    ``indptr`` (n + 1,, zeros on entry) and ``indices`` (twice the slots) come from the
    caller: an allocation in a kernel is compiled code of its own.
    """
    n_vertices = start.shape[0] - 1
    size = 0
    for v in range(n_vertices):
        # the row is gathered where its output goes (everything after ``size`` is free)
        first = size
        for slot in range(start[v], start[v + 1]):
            indices[size] = ahead[slot]
            indices[size + 1] = behind[slot]
            size += 2
        stop = size
        # Insertion sort in place: rows hold a dozen entries.
        for position in range(first + 1, stop):
            value = indices[position]
            other = position - 1
            while other >= first and indices[other] > value:
                indices[other + 1] = indices[other]
                other -= 1
            indices[other + 1] = value
        size = first
        for position in range(first, stop):
            if position == first or indices[position] != indices[position - 1]:
                indices[size] = indices[position]
                size += 1
        indptr[v + 1] = size
    return size


def umbrella_operator(faces: np.ndarray, n_vertices: int) -> sparse.csr_matrix:
    """Return the row-normalised vertex adjacency matrix (mean of the 1-ring neighbours)."""
    start, ahead, behind = sort_corners(faces, n_vertices)
    indptr = np.zeros(n_vertices + 1, dtype=np.int64)
    indices = np.empty(2 * ahead.shape[0], dtype=np.int64)
    indices = indices[: _neighbour_lists(start, ahead, behind, indptr, indices)]
    # Each edge counts once however many faces hold it.
    degree = np.diff(indptr)
    data = np.repeat(1.0 / np.maximum(degree, 1.0), degree)
    return sparse.csr_matrix((data, indices, indptr), shape=(n_vertices, n_vertices))


@njit(cache=True, error_model="numpy")
def _folded_faces(
    normals: np.ndarray, before: np.ndarray, reference: np.ndarray, folded: np.ndarray
) -> None:
    """Write which faces fold to ``folded``, given their cross products now and before (see
    :func:`revert_folds`)."""
    for f in range(normals.shape[0]):
        n0, n1, n2 = normals[f, 0], normals[f, 1], normals[f, 2]
        b0, b1, b2 = before[f, 0], before[f, 1], before[f, 2]
        area_before = np.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
        folded[f] = (
            n0 * b0 + n1 * b1 + n2 * b2 <= 0.0
            or n0 * reference[f, 0] + n1 * reference[f, 1] + n2 * reference[f, 2] <= 0.0
            or np.sqrt(n0 * n0 + n1 * n1 + n2 * n2) < 1e-3 * area_before
        )


#: The (unnormalised) normal ``(b - a) × (c - a)`` of every face: the old name of
#: :func:`lesioncurv.mesh.face_cross`.
face_normals = face_cross


def revert_folds(
    previous: np.ndarray,
    proposed: np.ndarray,
    faces: np.ndarray,
    reference_normals: np.ndarray,
    *,
    attempts: int = 8,
) -> np.ndarray:
    """Return ``proposed`` with vertices moved back to ``previous`` wherever a face would fold.

    A face folds when its normal turns by 90° or more against its normal in
    ``previous`` or against ``reference_normals`` (the unsmoothed mesh), or
    when it collapses to almost no area. Vertices of such faces are reverted;
    reverting can fold a neighbour, so this repeats (at worst everything is
    reverted, which is the unfolded ``previous``).
    """
    positions, _ = revert_folds_with_normals(
        previous,
        proposed,
        faces,
        reference_normals,
        previous_normals=face_cross(previous, faces),
        attempts=attempts,
    )
    return positions


def revert_folds_with_normals(
    previous: np.ndarray,
    proposed: np.ndarray,
    faces: np.ndarray,
    reference_normals: np.ndarray,
    *,
    previous_normals: np.ndarray,
    attempts: int = 8,
) -> tuple[np.ndarray, np.ndarray]:
    """Return :func:`revert_folds`' positions and their face normals.

    Iterative callers pass the normals returned by the previous call as
    ``previous_normals`` instead of recomputing them.
    """
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    reference_normals = np.ascontiguousarray(reference_normals, dtype=np.float64)
    positions = np.array(proposed, dtype=np.float64, copy=True)
    folded = np.empty(faces.shape[0], dtype=np.bool_)
    for _ in range(int(attempts)):
        normals = face_cross(positions, faces)
        _folded_faces(normals, previous_normals, reference_normals, folded)
        if not np.any(folded):
            return positions, normals
        moved_back = np.zeros(len(positions), dtype=bool)
        moved_back[faces[folded].reshape(-1)] = True
        positions[moved_back] = previous[moved_back]
    return np.array(previous, dtype=np.float64, copy=True), previous_normals


def taubin_smooth(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    smoothing_mm: float,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
) -> np.ndarray:
    """Return vertex positions after Taubin λ|μ smoothing over a length of about ``smoothing_mm``.

    The number of λ|μ pairs is ``ceil((smoothing_mm / mean edge length)²)``
    (diffusion length grows with the square root of the step count). After
    each pair the positions are clipped to ``[lower, upper]`` when given (a
    box per vertex that keeps the surface near the voxels it came from).
    Moves that would fold a face are undone (:func:`revert_folds`).
    """
    edge_vectors = vertices[faces[:, [1, 2, 0]]] - vertices[faces]
    mean_edge = float(np.linalg.norm(edge_vectors, axis=2).mean())
    pairs = int(np.ceil((smoothing_mm / mean_edge) ** 2)) if mean_edge > 0 else 0
    umbrella = umbrella_operator(faces, len(vertices))
    positions = np.array(vertices, dtype=np.float64, copy=True)
    reference = face_cross(positions, faces)
    normals = reference
    for _ in range(pairs):
        proposed = positions + _TAUBIN_LAMBDA * (umbrella @ positions - positions)
        proposed = proposed + _TAUBIN_MU * (umbrella @ proposed - proposed)
        if lower is not None and upper is not None:
            proposed = np.clip(proposed, lower, upper)
        positions, normals = revert_folds_with_normals(
            positions, proposed, faces, reference, previous_normals=normals
        )
    return positions
