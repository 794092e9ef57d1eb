"""Alignment of the principal curvature direction with the slice axis.

On a surface made from anisotropic voxels the terraces between slices bend
the surface sharply along the slice axis, so the direction of largest
curvature lines up with it. A lesion without a preferred direction gives
isotropic directions: a uniformly random tangent direction at a uniformly
random point of a sphere is a uniformly random unit vector, so ``|v·e|`` is
uniform on [0, 1], its mean is 1/2 and the fraction within an angle α of the
axis is ``1 − cos α`` (0.134 for 30°). Values well above these reveal
voxel-anisotropy artefacts.

Directions are axes, not arrows (``v`` and ``−v`` are the same direction), so
only ``|v·e|`` is used. Vertices whose direction is non-finite or of zero
length, or whose weight is non-finite, are excluded and counted.
"""

from __future__ import annotations

import numpy as np

from lesioncurv.errors import MeshError

__all__ = ["DEFAULT_ALIGNMENT_ANGLE_DEGREES", "slice_axis_alignment", "slice_axis_from_affine"]

#: Angle under which a direction counts as aligned with the slice axis.
DEFAULT_ALIGNMENT_ANGLE_DEGREES = 30.0


def slice_axis_from_affine(affine: np.ndarray) -> np.ndarray:
    """Return the unit world direction of the index axis k (the slice axis) of an affine.

    Parameters
    ----------
    affine : ndarray, shape (4, 4)
        Index-to-world map, e.g. :attr:`lesioncurv.surface.Surface.region_affine`.

    Raises
    ------
    MeshError
        If the third column is zero or not finite.
    """
    affine = np.asarray(affine, dtype=np.float64)
    if affine.shape != (4, 4):
        raise MeshError(f"<array>: affine must have shape (4, 4), got {affine.shape}")
    column = affine[:3, 2]
    length = float(np.linalg.norm(column))
    if not (np.isfinite(length) and length > 0.0):
        raise MeshError("<array>: the affine's slice (k) column is zero or not finite")
    return column / length


def slice_axis_alignment(
    directions: np.ndarray,
    vertex_area: np.ndarray,
    *,
    slice_axis: np.ndarray,
    angle_degrees: float = DEFAULT_ALIGNMENT_ANGLE_DEGREES,
) -> dict[str, float]:
    """Return the area-weighted alignment of per-vertex directions with the slice axis.

    Parameters
    ----------
    directions : ndarray, shape (n, 3)
        Per-vertex principal directions in world coordinates (normalised here).
    vertex_area : ndarray, shape (n,)
        Per-vertex area weights.
    slice_axis : ndarray, shape (3,), keyword-only
        World direction of the slice axis (normalised here), see
        :func:`slice_axis_from_affine`.
    angle_degrees : float, keyword-only
        A direction is aligned when its angle to the axis is below this.

    Returns
    -------
    dict
        ``mean_abs_cos``: area-weighted mean of ``|v·e|`` in [0, 1];
        ``aligned_fraction``: area fraction with ``|v·e| > cos(angle)``;
        ``n_invalid``: vertices excluded. Both values are NaN when no valid
        vertex with positive area remains.
    """
    v = np.asarray(directions, dtype=np.float64)
    w = np.asarray(vertex_area, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or w.shape != (v.shape[0],):
        raise MeshError(
            f"<array>: directions must have shape (n, 3) and areas (n,), "
            f"got {v.shape} and {w.shape}"
        )
    axis = np.asarray(slice_axis, dtype=np.float64).reshape(-1)
    axis_length = float(np.linalg.norm(axis)) if axis.size == 3 else 0.0
    if not (np.isfinite(axis_length) and axis_length > 0.0):
        raise MeshError(f"<array>: slice_axis must be a non-zero 3-vector, got {slice_axis!r}")
    if not 0.0 <= angle_degrees <= 90.0:
        raise ValueError(f"alignment angle must lie in [0, 90] degrees, got {angle_degrees!r}")
    axis = axis / axis_length
    length = np.linalg.norm(v, axis=1)
    keep = np.isfinite(length) & (length > 0.0) & np.isfinite(w)
    if np.any(w[keep] < 0.0):
        raise MeshError("<array>: vertex weights (areas) must not be negative")
    cosine = np.abs(np.sum(v[keep] * axis, axis=1)) / length[keep]
    weights = w[keep]
    total = float(np.sum(weights))
    n_invalid = float(v.shape[0] - int(np.count_nonzero(keep)))
    if not total > 0.0:
        return {"mean_abs_cos": np.nan, "aligned_fraction": np.nan, "n_invalid": n_invalid}
    threshold = np.cos(np.deg2rad(angle_degrees))
    return {
        "mean_abs_cos": min(float(np.sum(weights * np.minimum(cosine, 1.0)) / total), 1.0),
        "aligned_fraction": min(float(np.sum(weights[cosine > threshold]) / total), 1.0),
        "n_invalid": n_invalid,
    }
