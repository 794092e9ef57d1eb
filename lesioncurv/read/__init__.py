"""Stage 1 — reading masks from files and in-memory images."""

from lesioncurv.read.mask import Mask

__all__ = ["Mask"]
