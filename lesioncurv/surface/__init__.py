"""Stage 2 — from a mask to outward-oriented lesion surfaces."""

from lesioncurv.surface.build import COMPONENT_RULES, surface_from_mask
from lesioncurv.surface.modes import DEFAULT_SURFACE_MODE, SURFACE_MODES, SurfaceMode, mode_options
from lesioncurv.surface.types import Surface

__all__ = [
    "COMPONENT_RULES",
    "DEFAULT_SURFACE_MODE",
    "SURFACE_MODES",
    "Surface",
    "SurfaceMode",
    "mode_options",
    "surface_from_mask",
]
