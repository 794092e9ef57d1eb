"""Stage 3: curvature of triangle meshes, pure functions of ``(vertices, faces)``.

- :func:`curvatures` — per-vertex values of the six methods of docs/methods.md.
- :func:`face_curvatures` — the paper's per-triangle H_t, G_t, k1, k2, v_t.
- :func:`mesh_geometry` — the shared per-face geometry (:class:`MeshGeometry`).
- :class:`CurvatureOptions` — the configuration's normal and weighting options.
- :mod:`lesioncurv.curvature.derived` — kappa_G, shape index, curvedness.
"""

from lesioncurv.curvature.derived import (
    curvedness,
    kappa_gaussian,
    principal_curvatures,
    shape_index,
)
from lesioncurv.curvature.geometry import MeshGeometry, mesh_geometry, validate_mesh
from lesioncurv.curvature.methods import (
    FACE_CURVATURE_ALIASES,
    METHODS,
    WEIGHTINGS,
    FaceCurvatures,
    curvatures,
    face_curvatures,
)
from lesioncurv.curvature.options import CurvatureOptions

__all__ = [
    "FACE_CURVATURE_ALIASES",
    "METHODS",
    "WEIGHTINGS",
    "CurvatureOptions",
    "FaceCurvatures",
    "MeshGeometry",
    "curvatures",
    "curvedness",
    "face_curvatures",
    "kappa_gaussian",
    "mesh_geometry",
    "principal_curvatures",
    "shape_index",
    "validate_mesh",
]
