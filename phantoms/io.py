"""Writing phantom masks and images as NIfTI files."""

from __future__ import annotations

import os
from pathlib import Path

import nibabel as nib
import numpy as np

from lesioncurv.read.mask import Mask

__all__ = ["LPS_TO_RAS", "write_nifti", "write_volume"]

LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0, 1.0])
"""NIfTI stores RAS world coordinates; :class:`Mask` affines are LPS."""

# NIFTI_XFORM_SCANNER_ANAT: the affine maps to scanner world millimetres.
_XFORM_SCANNER = 1


def write_volume(values: np.ndarray, affine: np.ndarray, path: str | os.PathLike[str]) -> Path:
    """Return the path written: a 3-D array on an LPS grid saved as NIfTI (RAS on disk).

    The array's dtype is kept; qform and sform both hold the affine (code 1,
    scanner). ``.nii.gz`` files are gzip-deterministic (nibabel writes mtime 0),
    so the same data give the same bytes.
    """
    path = Path(path)
    ras = LPS_TO_RAS @ np.asarray(affine, dtype=np.float64)
    image = nib.Nifti1Image(np.asarray(values), ras)
    image.header.set_qform(ras, code=_XFORM_SCANNER)
    image.header.set_sform(ras, code=_XFORM_SCANNER)
    image.header.set_xyzt_units(xyz="mm")
    path.parent.mkdir(parents=True, exist_ok=True)
    nib.save(image, str(path))
    return path


def write_nifti(
    mask: Mask, path: str | os.PathLike[str], *, dtype: np.typing.DTypeLike | None = None
) -> Path:
    """Return the path written: ``mask`` saved as a NIfTI label image.

    Parameters
    ----------
    mask : Mask
        Labels indexed (i, j, k) with an LPS affine.
    path : str or PathLike
        Target ``.nii`` or ``.nii.gz`` file; parent folders are created.
    dtype : numpy dtype, optional
        Integer type on disk (default: the labels' own integer type).

    Returns
    -------
    Path
        The file written. ``lesioncurv.read_mask`` reads it back to the same
        labels and affine (RAS→LPS with ``diag(-1, -1, 1)``).
    """
    labels = np.asarray(mask.labels)
    target = np.dtype(dtype) if dtype is not None else labels.dtype
    if not np.issubdtype(target, np.integer):
        raise TypeError(f"{path}: NIfTI label images need an integer dtype, got {target}")
    return write_volume(labels.astype(target, copy=False), mask.affine, path)
