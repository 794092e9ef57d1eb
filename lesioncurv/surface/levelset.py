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
by a compiled loop. Operators on different axes commute, so the in-place
filtering runs on the coarse grid before the refined axis expands it; the
result is the same field as interpolating first and smoothing the fine grid,
up to floating-point rounding (the sums are associated differently), at a
fraction of the cost.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np
from numba import njit
from scipy import ndimage
from scipy.interpolate import CubicSpline

__all__ = [
    "INTERPOLATION_ORDERS",
    "distance_to_background",
    "fine_factors",
    "signed_distance",
    "smoothed_fine_field",
    "upsample",
]

#: Slice interpolation orders :func:`upsample` implements: 1 linear, 3 not-a-knot cubic spline.
INTERPOLATION_ORDERS = (1, 3)

# scipy.ndimage.gaussian_filter's default kernel half-width, in sigmas.
_GAUSSIAN_TRUNCATE = 4.0


@njit(cache=True, error_model="numpy")
def _lower_envelope(
    values: np.ndarray, n: int, step: float, out: np.ndarray, nodes: np.ndarray, bounds: np.ndarray
) -> None:
    """Write ``min_p (step·(q − p))² + values[p]`` for every q < n (one line, inf = no feature).

    Felzenszwalb & Huttenlocher's lower envelope of parabolas over the first
    ``n`` entries of ``values`` and ``out`` (whole line buffers: a slice in a
    kernel is compiled code of its own); ``nodes`` and ``bounds`` are scratch
    arrays of at least ``n`` and ``n + 1`` entries.
    """
    count = 0
    for q in range(n):
        if np.isinf(values[q]):
            continue
        position = step * q
        height = values[q] + position * position
        if count == 0:
            nodes[0] = q
            bounds[0] = -np.inf
            bounds[1] = np.inf
            count = 1
            continue
        while True:
            p = nodes[count - 1]
            other = step * p
            crossing = (height - (values[p] + other * other)) / (2.0 * (position - other))
            if crossing <= bounds[count - 1]:
                count -= 1  # never below 1: bounds[0] is -inf
            else:
                break
        nodes[count] = q
        bounds[count] = crossing
        bounds[count + 1] = np.inf
        count += 1
    if count == 0:
        for q in range(n):
            out[q] = np.inf
        return
    j = 0
    for q in range(n):
        position = step * q
        while bounds[j + 1] < position:
            j += 1
        p = nodes[j]
        offset = step * (q - p)
        out[q] = offset * offset + values[p]


@njit(cache=True, error_model="numpy")
# C901 allowed (a numba kernel): the separable exact EDT, one pass per axis with its
# lower-envelope branches, kept as one compiled loop nest (no per-line Python call)
def _squared_distance_to_background(  # noqa: C901
    mask: np.ndarray,
    spacing: np.ndarray,
    squared: np.ndarray,
    last: np.ndarray,
    line: np.ndarray,
    out: np.ndarray,
    nodes: np.ndarray,
    bounds: np.ndarray,
) -> None:
    """Write the exact squared Euclidean distance (mm²) of every voxel to the nearest False
    one into ``squared`` (the mask's shape).

    Separable: the distance along axis 0 first (a forward and a backward
    scan), then the lower envelope along axes 1 and 2. The squares are added
    in axis order 0, 1, 2, as scipy's ``distance_transform_edt`` adds them.
    ``last`` (int64, the shape of one slice, filled with -1) and the line
    scratch ``line``, ``out``, ``nodes`` (int64) of ``max(ny, nz)`` entries
    and ``bounds`` of one more are given by the caller, so the kernel
    allocates nothing (each allocation is compiled code of its own).
    """
    nx, ny, nz = mask.shape
    step = spacing[0]
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if not mask[i, j, k]:
                    last[j, k] = i
                    squared[i, j, k] = 0.0
                elif last[j, k] < 0:
                    squared[i, j, k] = np.inf
                else:
                    offset = step * (i - last[j, k])
                    squared[i, j, k] = offset * offset
    for j in range(ny):
        for k in range(nz):
            last[j, k] = -1
    for i in range(nx - 1, -1, -1):
        for j in range(ny):
            for k in range(nz):
                if not mask[i, j, k]:
                    last[j, k] = i
                elif last[j, k] >= 0:
                    offset = step * (last[j, k] - i)
                    squared[i, j, k] = min(squared[i, j, k], offset * offset)
    for i in range(nx):
        for k in range(nz):
            for j in range(ny):
                line[j] = squared[i, j, k]
            _lower_envelope(line, ny, spacing[1], out, nodes, bounds)
            for j in range(ny):
                squared[i, j, k] = out[j]
        for j in range(ny):
            # copied in and out element by element: a slice or slice assignment
            # compiles code of its own (a shape check)
            for k in range(nz):
                line[k] = squared[i, j, k]
            _lower_envelope(line, nz, spacing[2], out, nodes, bounds)
            for k in range(nz):
                squared[i, j, k] = out[k]


def distance_to_background(mask: np.ndarray, spacing: np.ndarray) -> np.ndarray:
    """Return ``ndimage.distance_transform_edt(mask, sampling=spacing)`` (float64, mm).

    An exact separable transform (no feature indices), several times faster
    than scipy's; the same distances up to rounding. A mask without any
    background voxel is left to scipy (its convention there is its own).
    """
    mask = np.ascontiguousarray(mask, dtype=bool)
    if mask.ndim != 3 or mask.all():
        return np.asarray(ndimage.distance_transform_edt(mask, sampling=spacing), dtype=np.float64)
    _, ny, nz = mask.shape
    size = max(ny, nz)
    squared = np.empty(mask.shape)
    _squared_distance_to_background(
        mask,
        np.asarray(spacing, dtype=np.float64),
        squared,
        np.full((ny, nz), -1, dtype=np.int64),
        np.empty(size),
        np.empty(size),
        np.empty(size, dtype=np.int64),
        np.empty(size + 1),
    )
    return np.sqrt(squared, out=squared)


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
        inside = distance_to_background(region, spacing)
    outside = distance_to_background(~region, spacing)
    return np.asarray(inside, dtype=np.float64) - outside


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
        raise ValueError(f"interpolation order must be one of {INTERPOLATION_ORDERS}, got {order}")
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


@lru_cache(maxsize=64)
def _smoothing_matrix(n: int, factor: int, order: int, sigma: float, derivative: int) -> np.ndarray:
    """Return the dense ``(fine, coarse)`` matrix of *fine-axis Gaussian ∘ interpolation*."""
    interpolate = _interpolation_matrix(n, factor, order)
    matrix = _gaussian_matrix(interpolate.shape[0], sigma, derivative) @ interpolate
    matrix.setflags(write=False)
    return matrix


@njit(cache=True, error_model="numpy")
def _lines_times(lines: np.ndarray, transposed: np.ndarray, out: np.ndarray) -> None:
    """Add ``lines @ transposed`` to ``out`` (2-D, C order), vectorised along the output lines."""
    for line in range(lines.shape[0]):
        for j in range(lines.shape[1]):
            value = lines[line, j]
            for i in range(transposed.shape[1]):
                out[line, i] += value * transposed[j, i]


def _along(matrices: Sequence[np.ndarray], arrays: Sequence[np.ndarray], axis: int) -> np.ndarray:
    """Return ``Σ_k matrices[k]`` applied along ``axis`` to every line of ``arrays[k]`` (3-D).

    A compiled loop rather than BLAS: the products are small, and a
    multi-threaded BLAS on a busy machine spends more time waking its threads
    than multiplying (measured: 5× slower surfaces with two OpenBLAS threads
    at load 5 on 2 cores).
    """
    moved = [
        np.ascontiguousarray(np.moveaxis(np.asarray(a, dtype=np.float64), axis, -1)) for a in arrays
    ]
    shape = moved[0].shape
    out = np.zeros((shape[0] * shape[1], matrices[0].shape[0]))
    for matrix, array in zip(matrices, moved, strict=True):
        _lines_times(array.reshape(-1, shape[2]), np.ascontiguousarray(matrix.T), out)
    result = out.reshape(shape[0], shape[1], matrices[0].shape[0])
    return np.ascontiguousarray(np.moveaxis(result, -1, axis))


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
        result = _along([matrix], [result], axis)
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

    def matrix(axis: int, derivative: int) -> np.ndarray:
        return _smoothing_matrix(
            coarse_shape[axis], int(factors[axis]), int(order), float(widths[axis]), derivative
        )

    def smoothing(axis: int, derivative: int, source: np.ndarray) -> np.ndarray:
        if axis in refined:
            return _along([matrix(axis, derivative)], [source], axis)
        return ndimage.gaussian_filter1d(
            source,
            float(widths[axis]),
            axis=axis,
            order=derivative,
            mode="nearest",
            truncate=_GAUSSIAN_TRUNCATE,
        )

    smooth = result
    if laplacian_weight == 0.0:
        for axis in sequence:
            smooth = smoothing(axis, 0, smooth)
        return np.ascontiguousarray(smooth)
    laplacian: np.ndarray | None = None  # Σ over the processed axes of ∂²_a (G*f)
    for axis in sequence[:-1]:
        second = smoothing(axis, 2, smooth) / float(fine_spacing[axis]) ** 2
        laplacian = second if laplacian is None else smoothing(axis, 0, laplacian) + second
        smooth = smoothing(axis, 0, smooth)
    # Last axis: G_a(smooth − w·laplacian) − w·∂²_a(smooth), one pass fewer than
    # carrying both arrays through it; on a refined axis one compiled pass.
    axis = sequence[-1]
    assert laplacian is not None
    combined = smooth - laplacian_weight * laplacian
    weight = laplacian_weight / float(fine_spacing[axis]) ** 2
    if axis in refined:
        return _along([matrix(axis, 0), -weight * matrix(axis, 2)], [combined, smooth], axis)
    return smoothing(axis, 0, combined) - weight * smoothing(axis, 2, smooth)
