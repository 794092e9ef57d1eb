"""Surface integrals of curvature, as area-weighted sums over vertices.

Every integral is ``Σ_p w_p f(p)`` with ``w_p`` the vertex area (``A_p/3``),
over the vertices whose inputs and weight are finite (non-finite vertices are
excluded; the statistics count them). With no finite vertex the sum is 0:
an empty surface integrates to nothing.

On a sphere of radius R: ``∫H dA = 4πR``, ``∫G dA = 4π`` (Gauss–Bonnet:
``2πχ`` with ``χ = 2``), bending energy ``∫(k1² + k2²) dA = 8π``, folding
index 0 and intrinsic curvature index 1.

The folding index and intrinsic curvature index are FreeSurfer's
(``mris_curvature_stats`` / ``mris_anatomical_stats``, after Van Essen &
Drury, J. Neurosci. 17:7079–7102, 1997, and Batchelor et al., Magn. Reson.
Med. 47:1243–1251, 2002):

- ``FI = (1/4π) Σ_p w_p |k_major| (|k_major| − |k_minor|)``, with the two
  principal curvatures ordered by **magnitude** (``|k_major| ≥ |k_minor|``),
  so FI ≥ 0; it is 0 on a sphere and grows with ridges and folds;
- ``ICI = (1/4π) Σ_{p: G_p > 0} w_p G_p``, the positive part of the total
  Gaussian curvature in units of a sphere's.
"""

from __future__ import annotations

import numpy as np

from lesioncurv.descriptors.statistics import finite_mask

__all__ = [
    "bending_energy",
    "folding_index",
    "gaussian_curvature_integral",
    "intrinsic_curvature_index",
    "mean_curvature_integral",
]


def _weighted_sum(values: np.ndarray, weights: np.ndarray) -> float:
    values = np.asarray(values, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    keep = finite_mask(values, weights)
    return float(np.sum(values[keep] * weights[keep]))


def mean_curvature_integral(
    H: np.ndarray, vertex_area: np.ndarray, *, absolute: bool = False
) -> float:
    """Return ``∫H dA`` (or ``∫|H| dA`` with ``absolute=True``) in mm."""
    H = np.asarray(H, dtype=np.float64)
    return _weighted_sum(np.abs(H) if absolute else H, vertex_area)


def gaussian_curvature_integral(G: np.ndarray, vertex_area: np.ndarray) -> float:
    """Return the total Gaussian curvature ``∫G dA`` (dimensionless; 2πχ on a closed surface)."""
    return _weighted_sum(G, vertex_area)


def bending_energy(k1: np.ndarray, k2: np.ndarray, vertex_area: np.ndarray) -> float:
    """Return the bending energy ``∫(k1² + k2²) dA`` (dimensionless; 8π on a sphere)."""
    k1 = np.asarray(k1, dtype=np.float64)
    k2 = np.asarray(k2, dtype=np.float64)
    return _weighted_sum(k1 * k1 + k2 * k2, vertex_area)


def folding_index(k1: np.ndarray, k2: np.ndarray, vertex_area: np.ndarray) -> float:
    """Return FreeSurfer's folding index ``Σ w |k_major|(|k_major| − |k_minor|) / 4π``.

    ``k_major`` is the principal curvature of larger magnitude, so each term
    is non-negative; see the module docstring for the source.
    """
    a1 = np.abs(np.asarray(k1, dtype=np.float64))
    a2 = np.abs(np.asarray(k2, dtype=np.float64))
    major = np.maximum(a1, a2)
    minor = np.minimum(a1, a2)
    return _weighted_sum(major * (major - minor), vertex_area) / (4.0 * np.pi)


def intrinsic_curvature_index(G: np.ndarray, vertex_area: np.ndarray) -> float:
    """Return FreeSurfer's intrinsic curvature index ``Σ_{G>0} w G / 4π`` (1 on a sphere)."""
    G = np.asarray(G, dtype=np.float64)
    return _weighted_sum(np.where(G > 0.0, G, np.where(np.isfinite(G), 0.0, G)), vertex_area) / (
        4.0 * np.pi
    )
