"""Area-weighted statistics of a per-vertex quantity.

Every statistic treats the surface as a probability distribution over its
area: vertex ``p`` carries the weight ``w_p`` (its share of the area, normally
``A_p/3`` with ``A_p`` the area of the faces around it).

Non-finite policy
-----------------
A vertex whose value or weight is NaN or ±inf is **excluded**, and the number
of excluded vertices is reported as ``n_nonfinite``. The statistics are those
of the remaining vertices. When no finite weight remains, or the remaining
weights sum to zero, every statistic is NaN and ``n_valid`` is 0 — a NaN is
therefore always explained by the counts beside it. Negative weights are a
caller error and raise :class:`lesioncurv.errors.MeshError`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lesioncurv.errors import MeshError

__all__ = [
    "DEFAULT_PERCENTILES",
    "area_weighted_statistics",
    "finite_mask",
    "percentile_label",
    "statistic_labels",
    "weighted_moments",
    "weighted_percentiles",
]

#: Percentiles reported by default.
DEFAULT_PERCENTILES: tuple[float, ...] = (5.0, 25.0, 50.0, 75.0, 95.0)

#: Relative size under which a standard deviation counts as zero (a point mass).
_DEGENERATE_RELATIVE_SD = 1e-12

#: Relative tolerance for "the cumulative weight equals the requested level".
_TIE_RELATIVE_TOLERANCE = 1e-12


def percentile_label(q: float) -> str:
    """Return the column suffix of percentile ``q``: ``5 -> "p05"``, ``2.5 -> "p02_5"``.

    Parameters
    ----------
    q : float
        Percentile in [0, 100].

    Raises
    ------
    ValueError
        If ``q`` is outside [0, 100] or not finite.
    """
    q = float(q)
    if not np.isfinite(q) or not 0.0 <= q <= 100.0:
        raise ValueError(f"percentile {q!r} is outside [0, 100]")
    if q == int(q):
        return f"p{int(q):02d}"
    whole, fraction = f"{q:.6f}".rstrip("0").split(".")
    return f"p{int(whole):02d}_{fraction}"


def statistic_labels(percentiles: Sequence[float] = DEFAULT_PERCENTILES) -> list[str]:
    """Return the ordered keys of :func:`area_weighted_statistics` (without counts).

    ``["mean", "sd", "skewness", "kurtosis", "p05", ...]``.
    """
    return ["mean", "sd", "skewness", "kurtosis", *(percentile_label(q) for q in percentiles)]


def finite_mask(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Return a boolean mask of the vertices whose value and weight are both finite.

    Parameters
    ----------
    values, weights : ndarray, shape (n,)
        Per-vertex quantity and weight.

    Raises
    ------
    MeshError
        If the shapes differ, or a finite weight is negative.
    """
    values = np.asarray(values, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    if values.ndim != 1 or values.shape != weights.shape:
        raise MeshError(
            f"<array>: values and weights must be 1-D arrays of the same length, "
            f"got shapes {values.shape} and {weights.shape}"
        )
    keep = np.isfinite(values) & np.isfinite(weights)
    if np.any(weights[keep] < 0.0):
        raise MeshError("<array>: vertex weights (areas) must not be negative")
    return keep


def weighted_moments(values: np.ndarray, weights: np.ndarray) -> tuple[float, float, float, float]:
    """Return ``(mean, sd, skewness, excess_kurtosis)`` of a weighted sample.

    With normalised weights ``π_i = w_i / Σw``: ``μ = Σ π_i x_i``,
    ``m_k = Σ π_i (x_i − μ)^k``, ``sd = sqrt(m_2)`` (the population value, no
    bias correction: the weights are areas, not counts),
    ``skewness = m_3 / m_2^{3/2}`` and the **excess** kurtosis
    ``m_4 / m_2² − 3`` (0 for a normal distribution).

    A point mass (``sd ≤ 1e-12·max|x|``, e.g. H on an exact sphere) has no
    defined shape; its skewness and excess kurtosis are reported as 0.

    The inputs must already be finite (see :func:`finite_mask`); with zero
    total weight every result is NaN.
    """
    x = np.asarray(values, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    total = float(np.sum(w))
    if x.size == 0 or not total > 0.0:
        return (np.nan, np.nan, np.nan, np.nan)
    # Elementwise products and sums, not np.dot: BLAS dot products of long vectors
    # can be far slower than numpy's own loops when other processes load the CPUs.
    p = w / total
    mean = float(np.sum(p * x))
    deviation = x - mean
    squared = deviation * deviation
    m2 = float(np.sum(p * squared))
    sd = float(np.sqrt(m2))
    scale = float(np.max(np.abs(x)))
    if sd <= _DEGENERATE_RELATIVE_SD * scale or sd == 0.0:
        return (mean, sd, 0.0, 0.0)
    m3 = float(np.sum(p * squared * deviation))
    m4 = float(np.sum(p * squared * squared))
    return (mean, sd, m3 / m2**1.5, m4 / m2**2 - 3.0)


def weighted_percentiles(
    values: np.ndarray, weights: np.ndarray, percentiles: Sequence[float]
) -> np.ndarray:
    """Return weighted percentiles: the averaged inverse of the weighted CDF.

    Sort the values ``x_(1) ≤ … ≤ x_(n)`` with their weights and let
    ``F_i = Σ_{j≤i} w_(j) / Σ w`` be the weighted cumulative distribution. For
    the level ``u = q/100`` the percentile is ``x_(i)`` with ``i`` the first
    index where ``F_i > u``; where ``F_i = u`` exactly (within a relative
    1e-12) — the inverse CDF is flat there — it is the midpoint
    ``(x_(i) + x_(i+1))/2``. ``u = 0`` gives the minimum and ``u = 1`` the
    maximum.

    This is Hyndman & Fan's definition 2 with weights. It depends only on the
    weighted CDF, so it equals ``np.percentile(x, q,
    method="averaged_inverted_cdf")`` for equal weights and the same on the
    sample in which each value is repeated ``w_i`` times for integer weights.
    It is a step function of the data (no interpolation between vertices),
    which is immaterial on meshes of thousands of vertices.

    Parameters
    ----------
    values, weights : ndarray, shape (n,)
        Finite values and non-negative finite weights (see :func:`finite_mask`).
    percentiles : sequence of float
        Levels in [0, 100].

    Returns
    -------
    ndarray of float64, shape (len(percentiles),)
        NaN everywhere when the total weight is not positive.
    """
    x = np.asarray(values, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    levels = np.asarray([float(q) for q in percentiles], dtype=np.float64) / 100.0
    if np.any(~np.isfinite(levels)) or np.any((levels < 0.0) | (levels > 1.0)):
        raise ValueError(f"percentiles must lie in [0, 100], got {list(percentiles)}")
    total = float(np.sum(w))
    if x.size == 0 or not total > 0.0:
        return np.full(levels.shape, np.nan)
    # Zero-weight vertices carry no mass; dropping them keeps the midpoint rule
    # from averaging with a value the distribution does not contain.
    positive = w > 0.0
    x, w = x[positive], w[positive]
    # numpy's default (SIMD) sort, 5x the stable one here; the order among equal
    # values does not change the result: they share x, and the cumulative weight at
    # the end of their run is their total (to rounding, which the tie tolerance absorbs)
    order = np.argsort(x)
    x, w = x[order], w[order]
    cumulative = np.cumsum(w)
    total_positive = float(cumulative[-1])
    target = levels * total_positive
    tolerance = _TIE_RELATIVE_TOLERANCE * total_positive
    last = x.size - 1
    # First index whose cumulative weight exceeds the target by more than the tie tolerance.
    above = np.minimum(np.searchsorted(cumulative, target + tolerance, side="right"), last)
    # An index whose cumulative weight equals the target (a flat piece of the inverse CDF).
    tie_index = np.minimum(np.searchsorted(cumulative, target - tolerance, side="left"), last)
    is_tie = (np.abs(cumulative[tie_index] - target) <= tolerance) & (tie_index < last)
    is_tie &= levels > 0.0
    result = x[above].copy()
    result[is_tie] = 0.5 * (x[tie_index[is_tie]] + x[tie_index[is_tie] + 1])
    result[levels == 0.0] = x[0]
    result[levels == 1.0] = x[-1]
    return result


def area_weighted_statistics(
    values: np.ndarray,
    weights: np.ndarray,
    *,
    percentiles: Sequence[float] = DEFAULT_PERCENTILES,
) -> dict[str, float]:
    """Return area-weighted mean, sd, skewness, excess kurtosis, percentiles and counts.

    Parameters
    ----------
    values : ndarray, shape (n,)
        Per-vertex quantity; NaN and ±inf are excluded and counted.
    weights : ndarray, shape (n,)
        Per-vertex area weights (``A_p/3``), non-negative.
    percentiles : sequence of float, keyword-only
        Levels in [0, 100], see :func:`weighted_percentiles`.

    Returns
    -------
    dict
        Keys in the order of :func:`statistic_labels` (``mean``, ``sd``,
        ``skewness``, ``kurtosis`` — excess, see :func:`weighted_moments` —
        and ``p05`` …), then ``n_nonfinite`` (vertices excluded) and
        ``n_valid`` (vertices used, as floats). The statistics are NaN exactly
        when no positive finite weight remains.
    """
    values = np.asarray(values, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    keep = finite_mask(values, weights)
    x, w = values[keep], weights[keep]
    mean, sd, skewness, kurtosis = weighted_moments(x, w)
    quantiles = weighted_percentiles(x, w, percentiles)
    result = {"mean": mean, "sd": sd, "skewness": skewness, "kurtosis": kurtosis}
    result.update(zip([percentile_label(q) for q in percentiles], quantiles.tolist(), strict=True))
    valid = int(np.count_nonzero(keep)) if float(np.sum(w)) > 0.0 else 0
    result["n_nonfinite"] = float(values.size - int(np.count_nonzero(keep)))
    result["n_valid"] = float(valid)
    return result
