"""Analytic phantoms rendered to masks, with ground-truth curvature.

- :mod:`phantoms.shapes` — implicit shapes in world mm with a pose (sphere,
  ellipsoid, torus, smooth unions: lobulated and spiculated lesions, jitter);
- :mod:`phantoms.truth` — exact H, G, k1, k2 at the nearest surface point;
- :mod:`phantoms.render` — masks on any grid (spacing, oblique/reflected, offset);
- :mod:`phantoms.io` — NIfTI output (LPS in memory, RAS on disk);
- :mod:`phantoms.bundled` — the committed files in ``phantoms/data/``;
- :mod:`phantoms.cohort` — a smooth/lobulated/spiculated lesion cohort with a
  PyRadiomics-style ``cases.csv``, and a multi-sampling reproducibility set.
"""

from phantoms.bundled import bundled_names, bundled_path, bundled_shape, render_bundled
from phantoms.cohort import CLASSES, CohortConfig, generate_case, write_cohort, write_sampling_study
from phantoms.io import write_nifti, write_volume
from phantoms.render import grid_affine, render_mask, render_on_grid
from phantoms.shapes import (
    Ellipsoid,
    Jittered,
    Shape,
    SmoothUnion,
    Sphere,
    Torus,
    lobulated,
    random_rotation,
    rotation_about,
    spiculated,
)
from phantoms.truth import closest_points, ground_truth, level_set_curvature

__all__ = [
    "CLASSES",
    "CohortConfig",
    "Ellipsoid",
    "Jittered",
    "Shape",
    "SmoothUnion",
    "Sphere",
    "Torus",
    "bundled_names",
    "bundled_path",
    "bundled_shape",
    "closest_points",
    "generate_case",
    "grid_affine",
    "ground_truth",
    "level_set_curvature",
    "lobulated",
    "random_rotation",
    "render_bundled",
    "render_mask",
    "render_on_grid",
    "rotation_about",
    "spiculated",
    "write_cohort",
    "write_nifti",
    "write_sampling_study",
    "write_volume",
]
