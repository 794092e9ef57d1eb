"""Stage 2 — from a mask to outward-oriented lesion surfaces."""

from lesioncurv.surface.build import surface_from_mask
from lesioncurv.surface.modes import DEFAULT_SURFACE_MODE, SURFACE_MODES
from lesioncurv.surface.types import Surface

__all__ = ["DEFAULT_SURFACE_MODE", "SURFACE_MODES", "Surface", "surface_from_mask"]
