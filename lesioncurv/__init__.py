"""lesioncurv — curvature spectra and descriptors of segmented lesions.

Data flow (each stage imports only earlier ones)::

    read_mask -> surface_from_mask -> curvatures -> descriptors
              -> describe_lesions (surfaces, fields and row per lesion) / extract (rows)
              -> batch / command line / report

The public names below are imported on first use, so that ``import lesioncurv``
and the command line's ``--help`` do not pay for scipy, scikit-image and the
compiled curvature kernels until they are needed.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from lesioncurv._version import __version__
from lesioncurv.errors import (
    ConfigError,
    LabelError,
    LesioncurvError,
    MaskDimensionError,
    MaskError,
    MaskFileError,
    MaskGeometryError,
    MaskValueError,
    MeshError,
)
from lesioncurv.kernel_cache import configure_cache as _configure_cache

# Before any kernel module imports numba: a read-only install caches its
# compiled kernels in a per-user folder instead of compiling in every process.
_configure_cache()

if TYPE_CHECKING:
    from lesioncurv.config import load_config
    from lesioncurv.curvature import curvatures, face_curvatures
    from lesioncurv.lesions import LesionResult
    from lesioncurv.read import Mask, check_same_geometry, read_mask
    from lesioncurv.rows import describe_lesions, extract, row_columns
    from lesioncurv.surface import DEFAULT_SURFACE_MODE, SURFACE_MODES, Surface, surface_from_mask

_LAZY_NAMES: dict[str, str] = {
    "load_config": "lesioncurv.config",
    "curvatures": "lesioncurv.curvature",
    "face_curvatures": "lesioncurv.curvature",
    "Mask": "lesioncurv.read",
    "check_same_geometry": "lesioncurv.read",
    "read_mask": "lesioncurv.read",
    "LesionResult": "lesioncurv.lesions",
    "describe_lesions": "lesioncurv.rows",
    "extract": "lesioncurv.rows",
    "row_columns": "lesioncurv.rows",
    "DEFAULT_SURFACE_MODE": "lesioncurv.surface",
    "SURFACE_MODES": "lesioncurv.surface",
    "Surface": "lesioncurv.surface",
    "surface_from_mask": "lesioncurv.surface",
}

__all__ = [
    "DEFAULT_SURFACE_MODE",
    "SURFACE_MODES",
    "ConfigError",
    "LabelError",
    "LesionResult",
    "LesioncurvError",
    "Mask",
    "MaskDimensionError",
    "MaskError",
    "MaskFileError",
    "MaskGeometryError",
    "MaskValueError",
    "MeshError",
    "Surface",
    "__version__",
    "check_same_geometry",
    "curvatures",
    "describe_lesions",
    "extract",
    "face_curvatures",
    "load_config",
    "read_mask",
    "row_columns",
    "surface_from_mask",
]


def __getattr__(name: str) -> Any:
    module = _LAZY_NAMES.get(name)
    if module is None:
        raise AttributeError(f"module 'lesioncurv' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
