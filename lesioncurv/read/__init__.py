"""Stage 1 — reading masks from files and in-memory images."""

from lesioncurv.read.io import check_same_geometry, read_geometry, read_mask
from lesioncurv.read.mask import Mask

__all__ = ["Mask", "check_same_geometry", "read_geometry", "read_mask"]
