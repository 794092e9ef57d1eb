"""The in-memory mask: integer labels on a voxel grid with its exact world map."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Mask"]


@dataclass(frozen=True, eq=False)
class Mask:
    """Integer label volume with its index-to-world affine.

    Attributes
    ----------
    labels : ndarray of int, shape (I, J, K)
        Label of every voxel, indexed ``(i, j, k)`` so that the world position
        of voxel centre ``(i, j, k)`` is ``affine @ (i, j, k, 1)``. 0 is
        background.
    affine : ndarray of float64, shape (4, 4)
        Index-to-world map in millimetres, world frame **LPS** (DICOM/ITK:
        +x left, +y posterior, +z superior). NIfTI's RAS is converted on read.
    source : str
        Where the mask came from (a path, or a description such as
        ``"<numpy array>"``); used in every error message.
    warnings : tuple of str
        What a reader should know about how the file was read (e.g. a NIfTI
        whose qform and sform disagree); every row of the mask carries them in
        its ``warnings`` column. Empty for most masks.
    """

    labels: np.ndarray
    affine: np.ndarray
    source: str = "<array>"
    warnings: tuple[str, ...] = ()

    @property
    def spacing(self) -> np.ndarray:
        """Voxel size along each index axis in mm (column norms of the affine)."""
        return np.linalg.norm(self.affine[:3, :3], axis=0)

    @property
    def voxel_volume(self) -> float:
        """Volume of one voxel in mm³ (absolute determinant of the affine)."""
        return float(abs(np.linalg.det(self.affine[:3, :3])))

    @property
    def shape(self) -> tuple[int, int, int]:
        """Grid size ``(I, J, K)``."""
        return tuple(int(n) for n in self.labels.shape)  # type: ignore[return-value]

    def index_to_world(self, indices: np.ndarray) -> np.ndarray:
        """Return world coordinates (mm, LPS) of voxel indices, shape (..., 3)."""
        indices = np.asarray(indices, dtype=np.float64)
        return indices @ self.affine[:3, :3].T + self.affine[:3, 3]
