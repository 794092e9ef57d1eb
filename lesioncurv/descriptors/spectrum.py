"""Curvature spectra: area-normalised histograms on fixed bin edges.

The bin edges come from the configuration, never from the data, so every
lesion gets the same columns. With edges ``e_0 < e_1 < … < e_n`` there are
``n + 2`` bins, in this order:

- ``under``: ``x < e_0``;
- bin ``i`` (``i = 0 … n−1``, labelled ``"000"``, ``"001"``, …):
  ``e_i ≤ x < e_{i+1}``, the last one closed, ``e_{n−1} ≤ x ≤ e_n``;
- ``over``: ``x > e_n``.

Each bin holds the fraction of the (finite) area whose value falls in it, so
no area is lost and the fractions sum to 1 (to rounding). Vertices with a
non-finite value or weight are excluded (the statistics report how many);
with no finite area left every fraction is NaN.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lesioncurv.descriptors.statistics import finite_mask

__all__ = [
    "SpectrumBins",
    "area_histogram",
    "bin_intervals",
    "bin_labels",
    "validate_edges",
]


@dataclass(frozen=True)
class SpectrumBins:
    """Bin edges of one quantity's spectra.

    Attributes
    ----------
    absolute : tuple of float
        Edges on the quantity's own axis (1/mm for H, kappa_G, k1, k2,
        curvedness; 1/mm² for G; none for the shape index). Empty: no
        absolute spectrum.
    normalised : tuple of float
        Edges on the size-normalised axis ``kappa·R_eq`` (``G·R_eq²``),
        dimensionless. Empty: no normalised spectrum. Must be empty for a
        dimensionless quantity (shape index), whose one axis is ``absolute``.
    """

    absolute: tuple[float, ...] = ()
    normalised: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "absolute", validate_edges(self.absolute))
        object.__setattr__(self, "normalised", validate_edges(self.normalised))


def validate_edges(edges: Sequence[float]) -> tuple[float, ...]:
    """Return ``edges`` as a tuple of floats after checking them.

    Raises
    ------
    ValueError
        If there is exactly one edge, an edge is not finite, or the edges are
        not strictly increasing. An empty sequence is allowed (no spectrum).
    """
    result = tuple(float(e) for e in edges)
    if not result:
        return result
    array = np.asarray(result)
    if array.size < 2:
        raise ValueError(f"spectrum bin edges need at least two values, got {list(result)}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"spectrum bin edges must be finite, got {list(result)}")
    if not np.all(np.diff(array) > 0.0):
        raise ValueError(f"spectrum bin edges must increase strictly, got {list(result)}")
    return result


def bin_labels(edges: Sequence[float]) -> list[str]:
    """Return the column suffixes of a spectrum: ``["under", "000", …, "over"]``."""
    n = len(edges) - 1
    if n < 1:
        return []
    return ["under", *(f"{i:03d}" for i in range(n)), "over"]


def bin_intervals(edges: Sequence[float]) -> list[str]:
    """Return a readable interval per bin, e.g. ``"x < -1"``, ``"[-1, -0.9)"``, ``"x > 1"``."""
    e = [float(v) for v in edges]
    if len(e) < 2:
        return []
    inner = [f"[{e[i]:g}, {e[i + 1]:g})" for i in range(len(e) - 2)]
    inner.append(f"[{e[-2]:g}, {e[-1]:g}]")
    return [f"x < {e[0]:g}", *inner, f"x > {e[-1]:g}"]


def area_histogram(
    values: np.ndarray, weights: np.ndarray, *, edges: Sequence[float]
) -> np.ndarray:
    """Return the area fraction in each bin, under- and overflow included.

    Parameters
    ----------
    values : ndarray, shape (n,)
        Per-vertex quantity.
    weights : ndarray, shape (n,)
        Per-vertex area weights, non-negative.
    edges : sequence of float, keyword-only
        Strictly increasing bin edges (at least two).

    Returns
    -------
    ndarray of float64, shape (len(edges) + 1,)
        ``[under, bin 0, …, bin n−1, over]``, summing to 1 when any finite
        area exists; all NaN otherwise.
    """
    e = np.asarray(validate_edges(edges), dtype=np.float64)
    if e.size < 2:
        raise ValueError("area_histogram needs at least two bin edges")
    values = np.asarray(values, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    keep = finite_mask(values, weights)
    x, w = values[keep], weights[keep]
    total = float(np.sum(w))
    if not total > 0.0:
        return np.full(e.size + 1, np.nan)
    # side="right": x == e_i goes to the bin starting at e_i; index 0 is the underflow.
    index = np.searchsorted(e, x, side="right")
    # The last inner bin is closed: x == e_n belongs to it, not to the overflow.
    index[x == e[-1]] = e.size - 1
    mass = np.bincount(index, weights=w, minlength=e.size + 1)
    return mass / total
