"""Level-set fields of a binary lesion on a finer grid: signed distance, interpolation, smoothing.

All distances are in mm. A field is positive inside the tissue and negative
outside; its zero set is the surface. The finer grid has node ``n·f`` on
coarse node ``n`` (per axis factor ``f``), so coarse voxel centres stay grid
nodes and the world map of the fine grid is the coarse affine with its
columns divided by ``f``.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.interpolate import CubicSpline

__all__ = [
    "fine_factors",
    "signed_distance",
    "upsample",
]


def signed_distance(region: np.ndarray, spacing: np.ndarray) -> np.ndarray:
    """Return the signed distance (mm, float64) between voxel centres of opposite kind.

    Inside voxels hold the distance to the nearest outside voxel centre, outside
    voxels minus the distance to the nearest inside one (anisotropic EDT with
    ``sampling=spacing``). Along an axis, the field goes from +s to -s across
    the voxel face, so linear interpolation puts the zero on the face itself.
    """
    inside = ndimage.distance_transform_edt(region, sampling=spacing)
    outside = ndimage.distance_transform_edt(~region, sampling=spacing)
    return np.asarray(inside, dtype=np.float64) - np.asarray(outside, dtype=np.float64)


def fine_factors(spacing: np.ndarray, target_spacing: float) -> np.ndarray:
    """Return the per-axis integer refinement that brings every spacing to about ``target``."""
    return np.maximum(1, np.round(np.asarray(spacing) / target_spacing)).astype(np.int64)


def upsample(field: np.ndarray, factors: np.ndarray, *, order: int) -> np.ndarray:
    """Return ``field`` interpolated onto the grid refined by ``factors`` (shape-based).

    One axis at a time, so memory is that of the output: ``order`` 1 is linear
    interpolation of the distance between slices (classic shape-based
    interpolation), 3 a not-a-knot cubic spline through the slices.
    """
    result = field
    for axis, factor in enumerate(int(f) for f in factors):
        if factor == 1 or result.shape[axis] < 2:
            continue
        n = result.shape[axis]
        fine = np.arange((n - 1) * factor + 1) / factor
        if order == 1 or n < 4:
            lower = np.minimum(np.floor(fine).astype(np.int64), n - 2)
            weight = (fine - lower).reshape([-1 if a == axis else 1 for a in range(3)])
            result = (1.0 - weight) * np.take(result, lower, axis=axis) + weight * np.take(
                result, lower + 1, axis=axis
            )
        elif order == 3:
            spline = CubicSpline(np.arange(n, dtype=np.float64), result, axis=axis)
            result = spline(fine)
        else:
            raise ValueError(f"interpolation order must be 1 or 3, got {order}")
    return np.ascontiguousarray(result)
