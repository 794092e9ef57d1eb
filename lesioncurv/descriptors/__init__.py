"""Stage 4 — shape features (IBSI) and curvature descriptors of one lesion.

Pure functions over arrays. The entry points the row builder calls per lesion:

- :func:`surface_shape_features` (or :func:`shape_features` on arrays): the
  IBSI morphological features, including ``r_eq`` and ``euler_characteristic``;
- :func:`curvature_descriptors`: every curvature statistic, integral, class
  fraction, spectrum and the slice-axis alignment as one flat dict;
- :func:`compact_descriptors`: the compact set (``compact_*``), margin
  curvature, :func:`spicule_descriptors` and :func:`thin_part_descriptors`;
- :func:`shape_feature_names` and :func:`curvature_descriptor_names`: the
  ordered column names for a configuration, without computing anything
  (:func:`describe_curvature_columns` adds units and meanings).

``python -m lesioncurv.document`` writes ``docs/features.md`` (the whole CSV row).
"""

from lesioncurv.descriptors.classes import (
    DEFAULT_FLAT_TOLERANCE,
    GAUSSIAN_SIGN_CLASSES,
    SHAPE_INDEX_BOUNDARIES,
    SHAPE_INDEX_CLASSES,
    gaussian_sign_fractions,
    shape_index_fractions,
)
from lesioncurv.descriptors.compact import compact_columns, compact_descriptors
from lesioncurv.descriptors.directions import (
    DEFAULT_ALIGNMENT_ANGLE_DEGREES,
    slice_axis_alignment,
    slice_axis_from_affine,
)
from lesioncurv.descriptors.integrals import (
    bending_energy,
    folding_index,
    gaussian_curvature_integral,
    intrinsic_curvature_index,
    mean_curvature_integral,
)
from lesioncurv.descriptors.options import DescriptorKeywords, DescriptorOptions, engine_methods
from lesioncurv.descriptors.per_lesion import (
    DEFAULT_METHODS,
    DEFAULT_SPECTRUM_BINS,
    METHODS,
    QUANTITIES,
    Column,
    CurvatureMethod,
    Quantity,
    curvature_descriptor_names,
    curvature_descriptors,
    describe_curvature_columns,
)
from lesioncurv.descriptors.shape import (
    SHAPE_FEATURES,
    ShapeFeature,
    axis_lengths,
    convex_hull_measures,
    euler_characteristic,
    maximum_diameter,
    mesh_surface_area,
    mesh_volume,
    shape_feature_names,
    shape_features,
    surface_shape_features,
)
from lesioncurv.descriptors.spectrum import SpectrumBins, area_histogram, bin_labels
from lesioncurv.descriptors.spicules import spicule_descriptors
from lesioncurv.descriptors.statistics import (
    DEFAULT_PERCENTILES,
    area_weighted_statistics,
    weighted_moments,
    weighted_percentiles,
)
from lesioncurv.descriptors.thin_parts import thin_part_descriptors

__all__ = [
    "DEFAULT_ALIGNMENT_ANGLE_DEGREES",
    "DEFAULT_FLAT_TOLERANCE",
    "DEFAULT_METHODS",
    "DEFAULT_PERCENTILES",
    "DEFAULT_SPECTRUM_BINS",
    "GAUSSIAN_SIGN_CLASSES",
    "METHODS",
    "QUANTITIES",
    "SHAPE_FEATURES",
    "SHAPE_INDEX_BOUNDARIES",
    "SHAPE_INDEX_CLASSES",
    "Column",
    "CurvatureMethod",
    "DescriptorKeywords",
    "DescriptorOptions",
    "Quantity",
    "ShapeFeature",
    "SpectrumBins",
    "area_histogram",
    "area_weighted_statistics",
    "axis_lengths",
    "bending_energy",
    "bin_labels",
    "compact_columns",
    "compact_descriptors",
    "convex_hull_measures",
    "curvature_descriptor_names",
    "curvature_descriptors",
    "describe_curvature_columns",
    "engine_methods",
    "euler_characteristic",
    "folding_index",
    "gaussian_curvature_integral",
    "gaussian_sign_fractions",
    "intrinsic_curvature_index",
    "maximum_diameter",
    "mean_curvature_integral",
    "mesh_surface_area",
    "mesh_volume",
    "shape_feature_names",
    "shape_features",
    "shape_index_fractions",
    "slice_axis_alignment",
    "slice_axis_from_affine",
    "spicule_descriptors",
    "surface_shape_features",
    "thin_part_descriptors",
    "weighted_moments",
    "weighted_percentiles",
]
