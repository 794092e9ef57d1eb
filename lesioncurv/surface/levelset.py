"""Level-set fields of a binary lesion on a finer grid: signed distance, interpolation, smoothing.

All distances are in mm. A field is positive inside the tissue and negative
outside; its zero set is the surface. The finer grid has node ``n·f`` on
coarse node ``n`` (per axis factor ``f``), so coarse voxel centres stay grid
nodes and the world map of the fine grid is the coarse affine with its
columns divided by ``f``.

Interpolation between slices and Gaussian smoothing are both linear maps that
act on one axis at a time, so they are applied as per-axis operators: an axis
that is not refined is filtered in place (``gaussian_filter1d``, exactly what
``gaussian_filter`` does per axis), and a refined axis gets one dense
``(fine, coarse)`` matrix, *Gaussian of the fine grid ∘ interpolation*, applied
with one matrix product. Operators on different axes commute, so the cheap
in-place filtering runs on the coarse grid before the refined axis expands it;
the result is the same field as interpolating first and smoothing the fine
grid, up to floating-point rounding (the sums are associated differently),
at a fraction of the cost.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np
from scipy import ndimage
from scipy.interpolate import CubicSpline

__all__ = [
    "fine_factors",
    "signed_distance",
    "smoothed_fine_field",
    "upsample",
]

# scipy.ndimage.gaussian_filter's default kernel half-width, in sigmas.
_GAUSSIAN_TRUNCATE = 4.0


def signed_distance(
    region: np.ndarray, spacing: np.ndarray, *, inside: np.ndarray | None = None
) -> np.ndarray:
    """Return the signed distance (mm, float64) between voxel centres of opposite kind.

    Inside voxels hold the distance to the nearest outside voxel centre, outside
    voxels minus the distance to the nearest inside one (anisotropic EDT with
    ``sampling=spacing``). Along an axis, the field goes from +s to -s across
    the voxel face, so linear interpolation puts the zero on the face itself.
    ``inside``, when given, is the already computed EDT of ``region``.
    """
    if inside is None:
        inside = ndimage.distance_transform_edt(region, sampling=spacing)
    outside = ndimage.distance_transform_edt(~region, sampling=spacing)
    return np.asarray(inside, dtype=np.float64) - np.asarray(outside, dtype=np.float64)


def fine_factors(spacing: np.ndarray, target_spacing: float) -> np.ndarray:
    """Return the per-axis integer refinement that brings every spacing to about ``target``."""
    return np.maximum(1, np.round(np.asarray(spacing) / target_spacing)).astype(np.int64)


@lru_cache(maxsize=64)
def _interpolation_matrix(n: int, factor: int, order: int) -> np.ndarray:
    """Return the ``((n - 1)·factor + 1, n)`` matrix of slice interpolation along one axis."""
    fine = np.arange((n - 1) * factor + 1) / factor
    if order == 1 or n < 4:
        lower = np.minimum(np.floor(fine).astype(np.int64), n - 2)
        weight = fine - lower
        matrix = np.zeros((len(fine), n))
        rows = np.arange(len(fine))
        matrix[rows, lower] = 1.0 - weight
        matrix[rows, lower + 1] += weight
    elif order == 3:
        # The not-a-knot spline is linear in the data: splining the identity
        # gives its matrix exactly.
        matrix = CubicSpline(np.arange(n, dtype=np.float64), np.eye(n), axis=0)(fine)
    else:
        raise ValueError(f"interpolation order must be 1 or 3, got {order}")
    matrix.setflags(write=False)
    return matrix


@lru_cache(maxsize=64)
def _gaussian_matrix(n: int, sigma: float, derivative: int) -> np.ndarray:
    """Return the ``(n, n)`` matrix of ``gaussian_filter1d(..., mode="nearest")`` on ``n`` nodes."""
    matrix = ndimage.gaussian_filter1d(
        np.eye(n), sigma, axis=0, order=derivative, mode="nearest", truncate=_GAUSSIAN_TRUNCATE
    )
    matrix.setflags(write=False)
    return matrix


def _apply_along(matrix: np.ndarray, array: np.ndarray, axis: int) -> np.ndarray:
    """Return ``matrix`` applied to every line of the 3-D ``array`` along ``axis`` (C order)."""
    if axis == 0:
        result = (matrix @ array.reshape(array.shape[0], -1)).reshape(
            (matrix.shape[0], *array.shape[1:])
        )
    elif axis == 1:
        result = np.matmul(matrix, array)
    else:
        result = array @ matrix.T
    return np.ascontiguousarray(result)


def upsample(field: np.ndarray, factors: np.ndarray, *, order: int) -> np.ndarray:
    """Return ``field`` interpolated onto the grid refined by ``factors`` (shape-based).

    One axis at a time, so memory is that of the output: ``order`` 1 is linear
    interpolation of the distance between slices (classic shape-based
    interpolation), 3 a not-a-knot cubic spline through the slices.
    """
    result = np.asarray(field, dtype=np.float64)
    for axis, factor in enumerate(int(f) for f in factors):
        if factor == 1 or result.shape[axis] < 2:
            continue
        matrix = _interpolation_matrix(result.shape[axis], factor, int(order))
        result = _apply_along(matrix, result, axis)
    return np.ascontiguousarray(result)


def smoothed_fine_field(
    field: np.ndarray,
    factors: np.ndarray,
    *,
    order: int,
    widths: Sequence[float],
    fine_spacing: np.ndarray,
    laplacian_weight: float,
) -> np.ndarray:
    """Return ``G*f − laplacian_weight·Δ(G*f)`` of the field interpolated onto the fine grid.

    Equal (up to rounding) to ``upsample`` followed by ``gaussian_filter(...,
    widths, mode="nearest")`` and its second derivatives on the fine grid
    (``widths`` in fine nodes per axis, ``fine_spacing`` in mm for the
    Laplacian), but computed without smoothing the fine grid: see the module
    docstring.
    """
    result = np.asarray(field, dtype=np.float64)
    coarse_shape = result.shape
    refined = [axis for axis in range(3) if int(factors[axis]) > 1 and coarse_shape[axis] >= 2]
    sequence = [axis for axis in range(3) if axis not in refined] + refined
    with_laplacian = laplacian_weight != 0.0
    smooth = result
    laplacian: np.ndarray | None = None  # Σ over processed axes of ∂²_a (G*f)

    def smoothing_operator(axis: int, derivative: int, source: np.ndarray) -> np.ndarray:
        if axis in refined:
            n = coarse_shape[axis]
            interpolate = _interpolation_matrix(n, int(factors[axis]), int(order))
            gauss = _gaussian_matrix(interpolate.shape[0], float(widths[axis]), derivative)
            return _apply_along(gauss @ interpolate, source, axis)
        return ndimage.gaussian_filter1d(
            source,
            float(widths[axis]),
            axis=axis,
            order=derivative,
            mode="nearest",
            truncate=_GAUSSIAN_TRUNCATE,
        )

    for position, axis in enumerate(sequence):
        scale = 1.0 / float(fine_spacing[axis]) ** 2
        last = position == len(sequence) - 1
        if not with_laplacian:
            smooth = smoothing_operator(axis, 0, smooth)
            continue
        second = smoothing_operator(axis, 2, smooth) * scale
        if last:
            # G_a(smooth − w·laplacian) − w·∂²_a smooth: one pass less than
            # carrying both arrays through the last axis.
            combined = smooth if laplacian is None else smooth - laplacian_weight * laplacian
            return smoothing_operator(axis, 0, combined) - laplacian_weight * second
        laplacian = second if laplacian is None else smoothing_operator(axis, 0, laplacian) + second
        smooth = smoothing_operator(axis, 0, smooth)
    return np.ascontiguousarray(smooth)
