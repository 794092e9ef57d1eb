"""Vertex smoothing of a finished mesh (connectivity untouched, so manifoldness is kept)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sparse

__all__ = ["taubin_smooth", "umbrella_operator"]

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
    """
    edge_vectors = vertices[faces[:, [1, 2, 0]]] - vertices[faces]
    mean_edge = float(np.linalg.norm(edge_vectors, axis=2).mean())
    pairs = int(np.ceil((smoothing_mm / mean_edge) ** 2)) if mean_edge > 0 else 0
    umbrella = umbrella_operator(faces, len(vertices))
    positions = np.array(vertices, dtype=np.float64, copy=True)
    for _ in range(pairs):
        positions = positions + _TAUBIN_LAMBDA * (umbrella @ positions - positions)
        positions = positions + _TAUBIN_MU * (umbrella @ positions - positions)
        if lower is not None and upper is not None:
            positions = np.clip(positions, lower, upper)
    return positions
