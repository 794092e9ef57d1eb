"""Vertex smoothing of a finished mesh (connectivity untouched, so manifoldness is kept)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sparse

__all__ = ["face_normals", "revert_folds", "taubin_smooth", "umbrella_operator"]

# Taubin (1995) low-pass pair: a shrinking step then a slightly larger
# inflating one; pass-band frequency 1/λ + 1/μ ≈ 0.1.
_TAUBIN_LAMBDA = 0.5
_TAUBIN_MU = -0.53


def umbrella_operator(faces: np.ndarray, n_vertices: int) -> sparse.csr_matrix:
    """Return the row-normalised vertex adjacency matrix (mean of the 1-ring neighbours)."""
    rows = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1)
    cols = faces[:, [1, 0, 2, 1, 0, 2]].reshape(-1)
    adjacency = sparse.coo_matrix(
        (np.ones(len(rows)), (rows, cols)), shape=(n_vertices, n_vertices)
    ).tocsr()
    adjacency.data[:] = 1.0  # each edge appears in two faces: count it once
    degree = np.asarray(adjacency.sum(axis=1)).reshape(-1)
    return sparse.diags(1.0 / np.maximum(degree, 1.0)) @ adjacency


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Return the (unnormalised) normal ``(b - a) × (c - a)`` of every face, shape (m, 3)."""
    a = vertices[faces[:, 0]]
    return np.cross(vertices[faces[:, 1]] - a, vertices[faces[:, 2]] - a)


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
    before = face_normals(previous, faces)
    before_area = np.linalg.norm(before, axis=1)
    positions = proposed.copy()
    for _ in range(int(attempts)):
        after = face_normals(positions, faces)
        folded = (
            (np.einsum("ij,ij->i", after, before) <= 0)
            | (np.einsum("ij,ij->i", after, reference_normals) <= 0)
            | (np.linalg.norm(after, axis=1) < 1e-3 * before_area)
        )
        if not np.any(folded):
            return positions
        moved_back = np.unique(faces[folded].reshape(-1))
        positions[moved_back] = previous[moved_back]
    return previous.copy()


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
    reference = face_normals(positions, faces)
    for _ in range(pairs):
        proposed = positions + _TAUBIN_LAMBDA * (umbrella @ positions - positions)
        proposed = proposed + _TAUBIN_MU * (umbrella @ proposed - proposed)
        if lower is not None and upper is not None:
            proposed = np.clip(proposed, lower, upper)
        positions = revert_folds(positions, proposed, faces, reference)
    return positions
