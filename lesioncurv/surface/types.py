"""The surface of one lesion: an outward-oriented closed triangle mesh in world mm."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Surface"]


@dataclass(frozen=True, eq=False)
class Surface:
    """Triangle mesh of one lesion with the voxels it was made from.

    Attributes
    ----------
    vertices : ndarray of float64, shape (n, 3)
        World coordinates in mm, LPS (the frame of :class:`lesioncurv.read.Mask`).
    faces : ndarray of int64, shape (m, 3)
        Counter-clockwise seen from outside: normals point out of the tissue
        (into a cavity for a cavity's wall).
    label : int
        The mask label this lesion belongs to.
    component : int
        0 when the whole label is one lesion; otherwise the 1-based number of
        the connected component (ordered by decreasing voxel count).
    mode : str
        Surface mode that made the mesh (``"raw"``, ...).
    source : str
        The mask's source (path or description).
    region : ndarray of bool, shape (a, b, c)
        The lesion's voxels, cropped to their bounding box (no margin).
    region_affine : ndarray of float64, shape (4, 4)
        Index-to-world affine of ``region`` (LPS, mm).
    touches_border : bool
        True when the lesion touches the edge of the image grid (it may be
        truncated by the field of view).
    """

    vertices: np.ndarray
    faces: np.ndarray
    label: int
    component: int
    mode: str
    source: str
    region: np.ndarray
    region_affine: np.ndarray
    touches_border: bool = False
    info: dict[str, object] = field(default_factory=dict)

    @property
    def voxel_count(self) -> int:
        """Number of voxels in the lesion."""
        return int(np.count_nonzero(self.region))

    @property
    def voxel_volume(self) -> float:
        """Volume of one voxel in mm³."""
        return float(abs(np.linalg.det(self.region_affine[:3, :3])))

    @property
    def spacing(self) -> np.ndarray:
        """Voxel size along each index axis in mm."""
        return np.linalg.norm(self.region_affine[:3, :3], axis=0)

    def voxel_centres(self) -> np.ndarray:
        """Return world coordinates (mm) of the lesion's voxel centres, shape (k, 3)."""
        idx = np.argwhere(self.region).astype(np.float64)
        return idx @ self.region_affine[:3, :3].T + self.region_affine[:3, 3]
