"""lesioncurv — curvature spectra and descriptors of segmented lesions.

Data flow (each stage imports only earlier ones)::

    read_mask -> surface_from_mask -> curvatures -> descriptors -> extract (rows)
              -> batch / command line / report
"""

from lesioncurv._version import __version__
from lesioncurv.config import load_config
from lesioncurv.curvature import curvatures, face_curvatures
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
from lesioncurv.read import Mask, check_same_geometry, read_mask
from lesioncurv.rows import extract, row_columns
from lesioncurv.surface import DEFAULT_SURFACE_MODE, SURFACE_MODES, Surface, surface_from_mask

__all__ = [
    "DEFAULT_SURFACE_MODE",
    "SURFACE_MODES",
    "ConfigError",
    "LabelError",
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
    "extract",
    "face_curvatures",
    "load_config",
    "read_mask",
    "row_columns",
    "surface_from_mask",
]
