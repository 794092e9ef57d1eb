"""Thin parts: what a ball of radius 0.3 R_eq cannot reach inside the lesion's voxels.

A spicule is a part of the lesion too thin for its body: a ball that rolls
around inside the body cannot enter it. The morphological *opening* of the
voxels by a ball of radius ρ (the union of every such ball that fits inside)
is that body; what the opening leaves out is thin — a spicule, a thin wall,
the corners of a staircase. This module measures those parts on the voxels
themselves, independent of any surface (so no smoothing can erase a needle
first, and no heat-flow scale has to flatten it; ``docs/lidc.md`` compares
it with the surface-based :mod:`lesioncurv.descriptors.spicules`):

1. **Body.** :func:`~lesioncurv.surface.morphology.thin_pieces` (the opening
   that the ``sdf_gauss_spicules`` surface mode uses too) erodes the voxels by
   ρ (centres farther than ρ from every background centre, exact anisotropic
   distances in mm) and dilates the result by ρ, within the voxels.
2. **Thin parts.** The voxels outside the body, in 26-connected pieces. Each
   piece's *length* is its largest distance from the body (mm) and its
   *half-width* its largest distance from the background: a needle is long
   and narrow, a staircase corner or a segmentation bump short and as wide as
   it is long.
3. **Protrusions.** A piece is counted when it stands at least ``height`` ×
   R_eq out of the body and is ``slenderness`` times longer than its
   half-width. A piece that does not touch the body (a fragment of a label
   merged into one lesion, ``components: merge``) is measured the same way:
   a broken-off needle near the body counts as one, its length is how far
   its far end lies from the body; a far, separate lesion of the same label
   would count too, which is what ``components: split`` is for (20 of 1,348
   first LIDC-IDRI outlines of the development patients have more than one
   piece; none of the synthetic cohorts' masks).

ρ, the height threshold and every length are fractions of R_eq, so the
columns are invariant under scaling (the same voxels at another spacing, all
axes alike) and under mirroring and relabelling of the mask; a grid without a
ball of radius ρ inside (a very small or very thin lesion) has no body and
gets ``thin_volume_fraction`` 1 and no counted part. Vectorised: distance
transforms, :func:`scipy.ndimage.label` and per-label maxima; no loop over
voxels or pieces.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from lesioncurv.descriptors.columns import Column
from lesioncurv.errors import MaskValueError
from lesioncurv.surface.levelset import distance_to_background
from lesioncurv.surface.morphology import largest_per_label, thin_pieces

__all__ = [
    "DEFAULT_THIN_HEIGHT",
    "DEFAULT_THIN_SCALE",
    "DEFAULT_THIN_SLENDERNESS",
    "THIN_PART_COLUMNS",
    "thin_part_descriptors",
]

#: Radius of the opening ball, as a fraction of R_eq.
DEFAULT_THIN_SCALE = 0.3
#: Smallest length of a counted thin part, as a fraction of R_eq.
DEFAULT_THIN_HEIGHT = 0.1
#: Smallest ratio of a counted part's length to its half-width.
DEFAULT_THIN_SLENDERNESS = 2.0

#: Columns of :func:`thin_part_descriptors`, in order (name, unit, meaning).
THIN_PART_COLUMNS: tuple[Column, ...] = (
    Column(
        "thin_part_count",
        "1",
        "thin parts (voxels a ball of radius 0.3 R_eq inside the lesion cannot reach, in "
        "26-connected pieces) standing ≥ 0.1 R_eq out of the body and ≥ 2 × their half-width long",
    ),
    Column(
        "thin_part_length_mean_norm", "1", "mean length of the counted thin parts ÷ R_eq (0: none)"
    ),
    Column("thin_part_length_max_norm", "1", "length of the longest thin part of any kind ÷ R_eq"),
    Column("thin_part_volume_fraction", "1", "volume fraction of the counted thin parts"),
    Column("thin_volume_fraction", "1", "volume fraction outside the opened body"),
)


def _checked(region: ArrayLike, spacing: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    voxels = np.asarray(region)
    step = np.asarray(spacing, dtype=np.float64).reshape(-1)
    if voxels.ndim != 3 or voxels.dtype != bool:
        raise MaskValueError(
            f"<array>: region must be a 3-D boolean array; got {voxels.dtype} of shape "
            f"{voxels.shape}"
        )
    if step.shape != (3,) or not np.all(np.isfinite(step) & (step > 0.0)):
        raise MaskValueError(f"<array>: spacing must be 3 positive numbers (mm); got {spacing!r}")
    # one background voxel round the crop: the distances are then those of the whole grid
    return np.pad(voxels, 1), step


def thin_part_descriptors(
    region: ArrayLike,
    spacing: ArrayLike,
    *,
    r_eq: float,
    scale: float = DEFAULT_THIN_SCALE,
    height: float = DEFAULT_THIN_HEIGHT,
    slenderness: float = DEFAULT_THIN_SLENDERNESS,
    min_height_mm: float = 0.0,
) -> dict[str, float]:
    """Return the thin-part descriptors of one lesion (keys: :data:`THIN_PART_COLUMNS`).

    Parameters
    ----------
    region : (a, b, c) array_like of bool
        The lesion's voxels (a crop is enough: the outside counts as background).
    spacing : (3,) array_like
        Voxel size along each array axis (mm).
    r_eq : float, keyword-only
        Equivalent-sphere radius (mm); not positive or not finite gives NaN.
    scale : float, keyword-only
        Radius of the opening ball, × R_eq.
    height : float, keyword-only
        Smallest length of a counted part, × R_eq.
    slenderness : float, keyword-only
        Smallest length ÷ half-width of a counted part.
    min_height_mm : float, keyword-only
        Smallest length in mm (e.g. half a voxel: the staircase a grid leaves).

    Returns
    -------
    dict of str to float
        Counts as floats; no voxel (or a bad ``r_eq``) gives NaN everywhere.

    Raises
    ------
    MaskValueError
        ``region`` not a 3-D boolean array, or ``spacing`` not 3 positive numbers.
    """
    voxels, step = _checked(region, spacing)
    names = [column.name for column in THIN_PART_COLUMNS]
    total = int(np.count_nonzero(voxels))
    if not (math.isfinite(r_eq) and r_eq > 0.0) or total == 0:
        return dict.fromkeys(names, float("nan"))
    inside = distance_to_background(voxels, step)
    pieces = thin_pieces(voxels, step, radius_mm=scale * r_eq, inside=inside)
    row = dict.fromkeys(names, 0.0)
    row["thin_volume_fraction"] = float(np.count_nonzero(voxels & ~pieces.body) / total)
    if pieces.n_pieces == 0:
        return row
    length = pieces.reach
    half_width = largest_per_label(pieces.labels, inside, pieces.n_pieces)
    sizes = np.bincount(pieces.labels.reshape(-1), minlength=pieces.n_pieces + 1)[1:]
    counted = (length >= max(height * r_eq, float(min_height_mm))) & (
        length >= slenderness * half_width
    )
    row["thin_part_length_max_norm"] = float(length.max() / r_eq)
    if counted.any():
        row["thin_part_count"] = float(np.count_nonzero(counted))
        row["thin_part_length_mean_norm"] = float(length[counted].mean() / r_eq)
        row["thin_part_volume_fraction"] = float(sizes[counted].sum() / total)
    return row
