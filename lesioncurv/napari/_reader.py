"""napari reader: masks (and the images they segment) as Labels and Image layers in world LPS mm.

A NIfTI, NRRD/NHDR, MHA/MHD file or a DICOM series folder is read with
:func:`lesioncurv.read_mask` and opened as a Labels layer. A file whose voxels
are not labels — fractional, negative (CT in HU), or with more than
:data:`MAX_MASK_LABELS` distinct values (an MR image) — is the image and opens
as an Image layer on its own affine, so opening an image and its mask together
gives two layers that line up. Axes: see :mod:`lesioncurv.napari._layers`.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from lesioncurv.errors import MaskFileError, MaskValueError
from lesioncurv.napari._layers import (
    LayerData,
    display_name,
    image_layer,
    labels_layer,
    mask_labels,
)
from lesioncurv.read import read_geometry, read_mask
from lesioncurv.read.validate import squeeze_to_3d

__all__ = ["MAX_MASK_LABELS", "READ_SUFFIXES", "get_reader", "read_image", "read_layers"]

#: File endings the reader claims (the manifest lists the same patterns).
READ_SUFFIXES: tuple[str, ...] = (".nii", ".nii.gz", ".nrrd", ".nhdr", ".mha", ".mhd")

#: An integer volume with more distinct values than this is an image, not a mask.
MAX_MASK_LABELS = 255

PathOrPaths = str | os.PathLike[str] | list[str] | tuple[str, ...]


def _is_dicom_folder(path: Path) -> bool:
    import SimpleITK as sitk

    try:
        return bool(sitk.ImageSeriesReader.GetGDCMSeriesIDs(str(path)))
    except RuntimeError:
        return False


def _readable(path: Path) -> bool:
    if path.is_dir():
        return _is_dicom_folder(path)
    return path.name.lower().endswith(READ_SUFFIXES)


def _as_paths(path: PathOrPaths) -> list[Path]:
    if isinstance(path, (str, os.PathLike)):
        return [Path(path)]
    return [Path(item) for item in path]


def get_reader(path: PathOrPaths) -> Callable[[PathOrPaths], list[LayerData]] | None:
    """Return :func:`read_layers` when every path is a volume lesioncurv reads, else None.

    napari asks every reader plugin; None lets another plugin open the file.
    """
    paths = _as_paths(path)
    if not paths or not all(_readable(item) for item in paths):
        return None
    return read_layers


def read_image(source: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray, str]:
    """Return ``(values, affine, name)`` of an intensity volume file or DICOM folder.

    ``values`` is indexed ``(i, j, k)`` like a :class:`~lesioncurv.read.Mask`'s
    labels and ``affine`` is its index→world LPS map, the one
    :func:`lesioncurv.read.read_geometry` reads for it.

    Raises
    ------
    MaskFileError, MaskDimensionError, MaskGeometryError
        As :func:`lesioncurv.read_mask` would for the same file.
    """
    path = Path(source)
    shape, affine, name = read_geometry(path)
    try:
        if path.name.lower().endswith((".nii", ".nii.gz")):
            import nibabel as nib

            nifti: Any = nib.load(str(path))
            values = np.asanyarray(nifti.dataobj)
        else:
            values = _read_sitk_values(path)
    except (OSError, RuntimeError) as error:
        raise MaskFileError(f"{name}: cannot read image data ({error})") from error
    values = squeeze_to_3d(np.asarray(values), source=name)
    if values.shape != tuple(shape):
        raise MaskFileError(f"{name}: image data {values.shape} differ from its header {shape}")
    return values, affine, name


def _read_sitk_values(path: Path) -> np.ndarray:
    import SimpleITK as sitk

    if path.is_dir():
        reader = sitk.ImageSeriesReader()
        series = sitk.ImageSeriesReader.GetGDCMSeriesIDs(str(path))
        reader.SetFileNames(sitk.ImageSeriesReader.GetGDCMSeriesFileNames(str(path), series[0]))
        image = reader.Execute()
    else:
        image = sitk.ReadImage(str(path))
    array = sitk.GetArrayFromImage(image)
    # SimpleITK arrays are (z, y, x) (with a leading t for 4-D); index order is (x, y, z).
    return array.transpose(tuple(range(array.ndim))[::-1])


def read_layer(path: str | os.PathLike[str]) -> LayerData:
    """Return the layer of one volume: Labels for a mask, Image for anything else it can read.

    Raises
    ------
    LesioncurvError
        The file cannot be read as a 3-D volume at all.
    """
    try:
        mask = read_mask(path)
    except MaskValueError:
        mask = None  # not labels: the image
    if mask is not None and len(mask_labels(mask)) <= MAX_MASK_LABELS:
        return labels_layer(mask)
    values, affine, name = read_image(path)
    return image_layer(values, affine, name=display_name(name, "image"))


def read_layers(path: PathOrPaths) -> list[LayerData]:
    """Return the layer data of every path (napari's reader function).

    Raises
    ------
    LesioncurvError
        A path cannot be read (napari shows the message, which names the file).
    """
    return [read_layer(item) for item in _as_paths(path)]
