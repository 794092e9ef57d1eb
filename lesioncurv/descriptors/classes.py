"""Area fractions of local shape classes.

**By shape index** (Koenderink & van Doorn, "Surface shape and curvature
scales", Image Vision Comput. 10:557–565, 1992), with S in [−1, 1] and the sign
convention of docs/methods.md, "Conventions" (+1 cap on a sphere with outward normals,
−1 cup). The
seven classes and their exact intervals, symmetric about the saddle:

==========  ====================
class       shape index S
==========  ====================
cup         −1 ≤ S < −5/8
trough      −5/8 ≤ S < −3/8
rut         −3/8 ≤ S < −1/8
saddle      −1/8 ≤ S ≤ 1/8
ridge       1/8 < S ≤ 3/8
dome        3/8 < S ≤ 5/8
cap         5/8 < S ≤ 1
==========  ====================

A planar point (k1 = k2 = 0) has S = 0 by :func:`lesioncurv.curvature.derived.shape_index`
and counts as saddle; the curvedness tells planar points apart.

**By the sign of the Gaussian curvature**, with a dimensionless tolerance
``tol`` on ``|kappa_G|·R_eq`` (``kappa_G = sign(G)·sqrt(|G|)``):
elliptic ``kappa_G·R_eq ≥ tol``, hyperbolic ``kappa_G·R_eq ≤ −tol``,
flat ``|kappa_G|·R_eq < tol``. On a sphere ``kappa_G·R_eq = 1``.

Both sets of fractions are over the finite area (vertices with a non-finite
value or weight are excluded) and sum to 1; with no finite area they are NaN.
"""

from __future__ import annotations

import numpy as np

from lesioncurv.descriptors.statistics import finite_mask

__all__ = [
    "DEFAULT_FLAT_TOLERANCE",
    "GAUSSIAN_SIGN_CLASSES",
    "SHAPE_INDEX_BOUNDARIES",
    "SHAPE_INDEX_CLASSES",
    "gaussian_sign_fractions",
    "shape_index_fractions",
]

#: Koenderink's seven classes, from S = −1 to S = +1.
SHAPE_INDEX_CLASSES: tuple[str, ...] = ("cup", "trough", "rut", "saddle", "ridge", "dome", "cap")

#: Inner class boundaries on the shape index.
SHAPE_INDEX_BOUNDARIES: tuple[float, ...] = (-5 / 8, -3 / 8, -1 / 8, 1 / 8, 3 / 8, 5 / 8)

#: Classes by the sign of G.
GAUSSIAN_SIGN_CLASSES: tuple[str, ...] = ("elliptic", "hyperbolic", "flat")

#: Default tolerance on ``|kappa_G|·R_eq`` under which a point is flat.
DEFAULT_FLAT_TOLERANCE = 0.1


def _fractions(index: np.ndarray, weights: np.ndarray, n_classes: int) -> np.ndarray:
    total = float(np.sum(weights))
    if not total > 0.0:
        return np.full(n_classes, np.nan)
    return np.bincount(index, weights=weights, minlength=n_classes) / total


def shape_index_fractions(shape_index: np.ndarray, weights: np.ndarray) -> dict[str, float]:
    """Return the area fraction of each of Koenderink's seven shape classes.

    Parameters
    ----------
    shape_index : ndarray, shape (n,)
        Per-vertex shape index in [−1, 1] (values outside are clipped).
    weights : ndarray, shape (n,)
        Per-vertex area weights.

    Returns
    -------
    dict
        ``{"cup": …, "trough": …, …, "cap": …}`` in :data:`SHAPE_INDEX_CLASSES`
        order, summing to 1 (NaN when no finite area exists).
    """
    s = np.asarray(shape_index, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    keep = finite_mask(s, w)
    s, w = np.clip(s[keep], -1.0, 1.0), w[keep]
    b = np.asarray(SHAPE_INDEX_BOUNDARIES)
    # Negative side: intervals closed on the left; positive side: closed on the right.
    index = np.where(
        s < 0.0,
        np.searchsorted(b, s, side="right"),
        np.searchsorted(b, s, side="left"),
    )
    fractions = _fractions(index, w, len(SHAPE_INDEX_CLASSES))
    return dict(zip(SHAPE_INDEX_CLASSES, fractions.tolist(), strict=True))


def gaussian_sign_fractions(
    kappa_gaussian: np.ndarray,
    weights: np.ndarray,
    *,
    r_eq: float,
    tolerance: float = DEFAULT_FLAT_TOLERANCE,
) -> dict[str, float]:
    """Return the area fractions of elliptic, hyperbolic and flat points.

    Parameters
    ----------
    kappa_gaussian : ndarray, shape (n,)
        Per-vertex ``sign(G)·sqrt(|G|)`` in 1/mm.
    weights : ndarray, shape (n,)
        Per-vertex area weights.
    r_eq : float, keyword-only
        Equivalent-sphere radius in mm; the test is on ``kappa_G·R_eq``.
    tolerance : float, keyword-only
        Points with ``|kappa_G|·R_eq < tolerance`` are flat.

    Returns
    -------
    dict
        ``{"elliptic": …, "hyperbolic": …, "flat": …}`` summing to 1; NaN when
        no finite area exists or ``r_eq`` is not a positive finite number.
    """
    if not tolerance >= 0.0:
        raise ValueError(f"flat tolerance must be non-negative, got {tolerance!r}")
    k = np.asarray(kappa_gaussian, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    keep = finite_mask(k, w)
    if not (np.isfinite(r_eq) and r_eq > 0.0):
        return dict.fromkeys(GAUSSIAN_SIGN_CLASSES, np.nan)
    scaled, w = k[keep] * r_eq, w[keep]
    index = np.where(scaled >= tolerance, 0, np.where(scaled <= -tolerance, 1, 2))
    if tolerance == 0.0:
        index = np.where(scaled > 0.0, 0, np.where(scaled < 0.0, 1, 2))
    fractions = _fractions(index, w, len(GAUSSIAN_SIGN_CLASSES))
    return dict(zip(GAUSSIAN_SIGN_CLASSES, fractions.tolist(), strict=True))
