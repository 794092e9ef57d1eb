"""The compact descriptor set: a few dozen interpretable, size-normalised curvature columns.

A study of a few hundred lesions cannot use 800 columns; this group (prefix
``compact_``) holds the ones worth keeping, chosen on the LIDC-IDRI
development patients (0001–0500) for their inter-reader reproducibility and
on the synthetic cohorts for what they separate (``docs/lidc.md``,
``docs/features.md``). Every column is dimensionless: curvatures are × R_eq,
heights ÷ R_eq, the rest are area fractions, counts or ratios.

Three blocks:

- **margin curvature**: area-weighted statistics and classes of the
  triangular method (Nevalainen et al. 2017) on the row's first surface;
  each equals the full group's column of the same statistic
  (``compact_H_norm_sd`` is ``<first surface>_triangular_H_norm_sd``), so the
  compact row is a subset of the full one;
- **spicules**: :func:`~lesioncurv.descriptors.spicules.spicule_descriptors`
  on a surface that keeps thin protrusions (the configuration's
  ``spicule_surface``);
- **thin parts**: :func:`~lesioncurv.descriptors.thin_parts.thin_part_descriptors`
  on the lesion's voxels (what a ball of radius 0.3 R_eq cannot reach: the
  spicules a smoothed surface would flatten, counted without any surface):
  their number and mean length.

:func:`compact_columns` lists them; :func:`compact_descriptors` computes them.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from lesioncurv.descriptors.classes import DEFAULT_FLAT_TOLERANCE
from lesioncurv.descriptors.columns import Column
from lesioncurv.descriptors.options import DescriptorOptions
from lesioncurv.descriptors.per_lesion import curvature_descriptors, describe_curvature_columns
from lesioncurv.descriptors.spicules import SPICULE_COLUMNS, spicule_descriptors
from lesioncurv.descriptors.thin_parts import THIN_PART_COLUMNS, thin_part_descriptors

__all__ = [
    "COMPACT_CURVATURE",
    "COMPACT_PREFIX",
    "COMPACT_SPICULES",
    "COMPACT_THIN_PARTS",
    "LesionVoxels",
    "SpiculeSurface",
    "compact_columns",
    "compact_descriptors",
]

COMPACT_PREFIX = "compact_"

#: Margin-curvature columns: ``compact_<name>`` is the triangular column ``<source>``.
COMPACT_CURVATURE: tuple[tuple[str, str], ...] = (
    ("H_norm_sd", "H_norm_sd"),
    ("H_norm_p95", "H_norm_p95"),
    ("k1_norm_mean", "k1_norm_mean"),
    ("k1_norm_p95", "k1_norm_p95"),
    ("k2_norm_mean", "k2_norm_mean"),
    ("k2_norm_p05", "k2_norm_p05"),
    ("kappa_G_norm_mean", "kappa_G_norm_mean"),
    ("kappa_G_norm_sd", "kappa_G_norm_sd"),
    ("curvedness_norm_p95", "curvedness_norm_p95"),
    ("shape_index_mean", "shape_index_mean"),
    ("shape_index_sd", "shape_index_sd"),
    ("cap_fraction", "class_cap_fraction"),
    ("ridge_fraction", "class_ridge_fraction"),
    ("saddle_fraction", "class_saddle_fraction"),
    ("hyperbolic_fraction", "class_hyperbolic_fraction"),
)
#: Spicule columns (of :data:`~lesioncurv.descriptors.spicules.SPICULE_COLUMNS`; the
#: extreme heights are left out: one vertex decides them, and readers disagree on it).
COMPACT_SPICULES: tuple[str, ...] = (
    "spicule_count",
    "spicule_area_fraction",
    "spicule_height_mean_norm",
    "spicule_tip_H_norm",
    "protrusion_fraction",
    "indentation_fraction",
    "height_rms_norm",
    "roughness",
)
#: Thin-part columns (of :data:`~lesioncurv.descriptors.thin_parts.THIN_PART_COLUMNS`): the
#: pair that separates best on the synthetic cohorts; readers disagree on what a contour
#: includes of a spicule (ICC(1) ≈ 0.4 for both), so the group stays mostly reproducible.
COMPACT_THIN_PARTS: tuple[str, ...] = ("thin_part_count", "thin_part_length_mean_norm")

_METHOD = "triangular"


def _curvature_options(flat_tolerance: float) -> DescriptorOptions:
    # The percentiles the compact block reads; each is computed on its own, so
    # its value equals the full group's (whatever percentiles that one has).
    return DescriptorOptions(
        methods=(_METHOD,),
        percentiles=(5.0, 95.0),
        spectrum={},
        directions=False,
        flat_tolerance=flat_tolerance,
    )


def compact_columns(*, flat_tolerance: float = DEFAULT_FLAT_TOLERANCE) -> list[Column]:
    """Return ``(name, unit, meaning)`` of every compact column, in row order."""
    options = _curvature_options(flat_tolerance)
    full = {column.name: column for column in describe_curvature_columns(options=options)}
    columns = [
        Column(
            f"{COMPACT_PREFIX}{name}",
            full[f"{_METHOD}_{source}"].unit,
            f"{full[f'{_METHOD}_{source}'].meaning}, on the first surface",
        )
        for name, source in COMPACT_CURVATURE
    ]
    spicules = {column.name: column for column in SPICULE_COLUMNS}
    columns += [
        Column(
            f"{COMPACT_PREFIX}{name}",
            spicules[name].unit,
            f"{spicules[name].meaning}, on the spicule surface",
        )
        for name in COMPACT_SPICULES
    ]
    thin = {column.name: column for column in THIN_PART_COLUMNS}
    columns += [
        Column(f"{COMPACT_PREFIX}{name}", thin[name].unit, thin[name].meaning)
        for name in COMPACT_THIN_PARTS
    ]
    return columns


class SpiculeSurface(NamedTuple):
    """The mesh the spicule block is measured on, with its per-vertex mean curvature."""

    vertices: ArrayLike
    faces: ArrayLike
    mean_curvature: ArrayLike | None = None


class LesionVoxels(NamedTuple):
    """The lesion's voxels (a boolean crop) and the voxel size along each axis (mm)."""

    region: ArrayLike
    spacing: ArrayLike


def compact_descriptors(
    fields: Mapping[str, np.ndarray] | None,
    spicules: SpiculeSurface | None,
    *,
    r_eq: float,
    voxels: LesionVoxels | None = None,
    min_height_mm: float = 0.0,
    flat_tolerance: float = DEFAULT_FLAT_TOLERANCE,
) -> dict[str, float]:
    """Return the compact columns of one lesion (keys: :func:`compact_columns`, in order).

    Parameters
    ----------
    fields : mapping of str to ndarray, or None
        Curvature fields of the row's first surface (``H_triangular``,
        ``G_triangular``, ``k1_triangular``, ``k2_triangular``,
        ``vertex_area``); None (no surface) makes the curvature block NaN.
    spicules : SpiculeSurface or None
        The spicule surface; None makes the spicule block NaN.
    r_eq : float, keyword-only
        Equivalent-sphere radius (mm) of the lesion (the shape features').
    voxels : LesionVoxels or None, keyword-only
        The lesion's voxels for the thin-part block; None makes it NaN.
    min_height_mm : float, keyword-only
        Smallest protrusion height counted (e.g. half the smallest voxel
        spacing, the staircase a grid leaves).
    flat_tolerance : float, keyword-only
        ``|kappa_G|·R_eq`` below which a point is flat (the hyperbolic fraction).
    """
    row = {column.name: float("nan") for column in compact_columns(flat_tolerance=flat_tolerance)}
    if fields is not None:
        full = curvature_descriptors(
            fields,
            fields["vertex_area"],
            r_eq=r_eq,
            euler_characteristic=0,  # only for ∫G dA's companion, not read here
            options=_curvature_options(flat_tolerance),
        )
        for name, source in COMPACT_CURVATURE:
            row[f"{COMPACT_PREFIX}{name}"] = full[f"{_METHOD}_{source}"]
    if spicules is not None:
        found = spicule_descriptors(
            spicules.vertices,
            spicules.faces,
            r_eq=r_eq,
            mean_curvature=spicules.mean_curvature,
            min_height_mm=min_height_mm,
        )
        row.update({f"{COMPACT_PREFIX}{name}": found[name] for name in COMPACT_SPICULES})
    if voxels is not None:
        thin = thin_part_descriptors(
            voxels.region, voxels.spacing, r_eq=r_eq, min_height_mm=min_height_mm
        )
        row.update({f"{COMPACT_PREFIX}{name}": thin[name] for name in COMPACT_THIN_PARTS})
    return row
