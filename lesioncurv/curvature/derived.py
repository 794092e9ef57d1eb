"""Quantities derived from mean and Gaussian curvature (docs/methods.md, "Conventions")."""

from __future__ import annotations

import numpy as np

__all__ = ["curvedness", "kappa_gaussian", "principal_curvatures", "shape_index"]


def principal_curvatures(H: np.ndarray, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(k1, k2)`` with ``k1 >= k2`` from mean and Gaussian curvature.

    ``k1,2 = H ± sqrt(max(H² − G, 0))`` (paper Eq. 20). Where ``H² < G`` (not
    realisable by a smooth surface, common on noisy meshes) the discriminant
    is clamped to zero and ``k1 = k2 = H``.
    """
    H = np.asarray(H, dtype=np.float64)
    G = np.asarray(G, dtype=np.float64)
    root = np.sqrt(np.maximum(H * H - G, 0.0))
    return H + root, H - root


def kappa_gaussian(G: np.ndarray) -> np.ndarray:
    """Return ``sign(G)·sqrt(|G|)``, Gaussian curvature on a 1/mm scale."""
    G = np.asarray(G, dtype=np.float64)
    return np.sign(G) * np.sqrt(np.abs(G))


def shape_index(k1: np.ndarray, k2: np.ndarray) -> np.ndarray:
    """Return Koenderink's shape index ``(2/π)·atan((k1 + k2)/(k1 − k2))`` in [−1, 1].

    +1 is a cap (sphere, outward normals), −1 a cup, 0 a symmetric saddle.
    Where ``k1 == k2`` the index is undefined; it is taken as ±1 by the sign
    of the mean curvature (0 on a flat umbilic, k1 = k2 = 0).
    """
    k1 = np.asarray(k1, dtype=np.float64)
    k2 = np.asarray(k2, dtype=np.float64)
    # arctan2 handles k1 == k2 without a division: arctan2(s, 0) = ±π/2.
    return (2.0 / np.pi) * np.arctan2(k1 + k2, k1 - k2)


def curvedness(k1: np.ndarray, k2: np.ndarray) -> np.ndarray:
    """Return Koenderink's curvedness ``sqrt((k1² + k2²)/2)`` in 1/mm."""
    k1 = np.asarray(k1, dtype=np.float64)
    k2 = np.asarray(k2, dtype=np.float64)
    return np.sqrt(0.5 * (k1 * k1 + k2 * k2))
