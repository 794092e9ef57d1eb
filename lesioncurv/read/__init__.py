"""Stage 1 — reading masks from files and in-memory images."""

from lesioncurv.read.io import check_same_geometry, read_geometry, read_mask
from lesioncurv.read.mask import Mask
from lesioncurv.read.validate import MAX_LABEL

__all__ = ["MAX_LABEL", "Mask", "check_same_geometry", "read_geometry", "read_mask"]
