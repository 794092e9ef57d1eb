"""Stage 2 — from a mask to outward-oriented lesion surfaces."""

from lesioncurv.surface.types import Surface

__all__ = ["Surface"]
