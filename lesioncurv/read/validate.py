"""Checks that turn an array and an affine into a valid :class:`Mask` (or say why not)."""

from __future__ import annotations

import numpy as np

from lesioncurv.errors import MaskDimensionError, MaskGeometryError, MaskValueError
from lesioncurv.read.mask import Mask

__all__ = [
    "MAX_LABEL",
    "affine_from_spacing",
    "mask_from_array",
    "shape_3d",
    "squeeze_to_3d",
    "validate_affine",
]

#: Largest label value a mask may hold: NIfTI and ITK label images are at most
#: 32-bit, and a label is read, requested (``labels:``) and listed in a cases
#: CSV (``Label``) within the int32 range.
MAX_LABEL = int(np.iinfo(np.int32).max)

# A 3×3 block whose determinant is below this fraction of the product of its
# column norms is treated as singular (its axes are numerically coplanar).
_SINGULAR_RELATIVE_DETERMINANT = 1e-6


def shape_3d(shape: tuple[int, ...], *, source: str, kind: str = "mask") -> tuple[int, int, int]:
    """Return the 3-D shape a mask of ``shape`` is read as, dropping trailing singleton axes.

    A 4-D (or 5-D, as NIfTI stores some 3-D masks) image whose extra axes all
    have length 1 is a 3-D mask in disguise and is accepted; anything else that
    is not 3-D raises :class:`MaskDimensionError`. ``kind`` ("mask" or
    "image") is what the message calls the volume.
    """
    shape = tuple(int(n) for n in shape)
    if len(shape) > 3 and all(n == 1 for n in shape[3:]):
        shape = shape[:3]
    if len(shape) != 3:
        hint = (
            " (a 4-D image is accepted only with trailing axes of length 1)"
            if len(shape) > 3
            else ""
        )
        raise MaskDimensionError(
            f"{source}: {kind} must be three-dimensional, got {len(shape)}-D shape {shape}{hint}"
        )
    if min(shape) < 1:
        raise MaskDimensionError(f"{source}: {kind} has an empty axis, shape {shape}")
    return (shape[0], shape[1], shape[2])


def squeeze_to_3d(array: np.ndarray, *, source: str) -> np.ndarray:
    """Return ``array`` reshaped to 3-D (see :func:`shape_3d` for what is accepted)."""
    return array.reshape(shape_3d(array.shape, source=source))


def affine_from_spacing(spacing: object, *, source: str) -> np.ndarray:
    """Return the diagonal 4×4 affine of an axis-aligned grid with the given voxel spacing."""
    values = _float_array(spacing)
    if values is None:
        raise MaskGeometryError(f"{source}: spacing must be 3 numbers (mm), got {spacing!r}")
    values = values.reshape(-1)
    if values.shape != (3,):
        raise MaskGeometryError(f"{source}: spacing must have 3 values, got {values.size}")
    if not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise MaskGeometryError(
            f"{source}: spacing must be finite and positive, got {values.tolist()}"
        )
    affine = np.eye(4)
    affine[[0, 1, 2], [0, 1, 2]] = values
    return affine


def _float_array(values: object) -> np.ndarray | None:
    """Return ``values`` as a float64 array, or None when they are not numbers.

    A string is refused even when numpy could parse it (``"2"``): spacing
    given as text is a mistake (``"1,1,1"`` from a command line), not a number.
    """
    if isinstance(values, (str, bytes)):
        return None
    try:
        return np.array(values, dtype=np.float64)
    except (TypeError, ValueError):
        return None


def validate_affine(affine: object, *, source: str) -> np.ndarray:
    """Return ``affine`` as a float64 4×4 array after checking it is a usable index→world map.

    Raises :class:`MaskGeometryError` for a wrong shape, non-finite entries, a
    last row other than ``(0, 0, 0, 1)``, zero-length axes (zero spacing) or a
    singular 3×3 block.
    """
    matrix = _float_array(affine)
    if matrix is None:
        raise MaskGeometryError(f"{source}: affine must be a 4x4 array of numbers, got {affine!r}")
    if matrix.shape != (4, 4):
        raise MaskGeometryError(f"{source}: affine must be 4x4, got shape {matrix.shape}")
    if not np.all(np.isfinite(matrix)):
        raise MaskGeometryError(f"{source}: affine has non-finite entries (NaN or inf)")
    if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0]):
        raise MaskGeometryError(f"{source}: affine's last row must be (0, 0, 0, 1)")
    spacing = np.linalg.norm(matrix[:3, :3], axis=0)
    if np.any(spacing <= 0):
        raise MaskGeometryError(f"{source}: affine has a zero-length axis (spacing {spacing})")
    determinant = np.linalg.det(matrix[:3, :3])
    if abs(determinant) <= _SINGULAR_RELATIVE_DETERMINANT * float(np.prod(spacing)):
        raise MaskGeometryError(
            f"{source}: affine is singular (its three axes are coplanar, det = {determinant:g})"
        )
    return matrix


def _check_label_range(values: np.ndarray, *, source: str) -> None:
    """Raise MaskValueError when a label exceeds :data:`MAX_LABEL`."""
    if values.dtype.kind in "iu" and np.iinfo(values.dtype).max <= MAX_LABEL:
        return  # uint8/int16/uint16/int32 cannot: no pass over the mask
    # A Python int: exact for every integer dtype and for the (already integral)
    # floats, and no float16 overflow in the comparison.
    largest = int(values.max()) if values.size else 0
    if largest > MAX_LABEL:
        raise MaskValueError(
            f"{source}: label value {largest} exceeds {MAX_LABEL} (labels are 32-bit "
            "integers); renumber the labels"
        )


def _as_label_array(values: np.ndarray, *, source: str) -> np.ndarray:
    """Return ``values`` as a non-negative integer label array, or raise MaskValueError."""
    if values.dtype == bool:
        return values.astype(np.uint8)
    if np.issubdtype(values.dtype, np.integer):
        if np.issubdtype(values.dtype, np.signedinteger) and values.size and values.min() < 0:
            raise MaskValueError(
                f"{source}: mask has negative values (min {values.min()}); labels must be >= 0"
            )
        _check_label_range(values, source=source)
        return values
    if np.issubdtype(values.dtype, np.floating):
        if not np.all(np.isfinite(values)):
            raise MaskValueError(f"{source}: mask has NaN or infinite values")
        if values.size and values.min() < 0:
            raise MaskValueError(
                f"{source}: mask has negative values (min {values.min():g}); labels must be >= 0"
            )
        # Float masks that hold exact integers (common in NIfTI) are fine.
        if not np.array_equal(values, np.round(values)):
            fraction = values[values != np.round(values)].flat[0]
            raise MaskValueError(
                f"{source}: mask holds non-integer values (e.g. {fraction:g}); "
                "a label mask must hold integers (threshold a probability map first)"
            )
        _check_label_range(values, source=source)
        return values.astype(np.int32)
    raise MaskValueError(f"{source}: mask has unsupported value type {values.dtype}")


def mask_from_array(
    array: np.ndarray,
    affine: np.ndarray,
    *,
    source: str,
    warnings: tuple[str, ...] = (),
) -> Mask:
    """Return a validated :class:`Mask` from labels indexed ``(i, j, k)`` and their LPS affine.

    ``warnings`` are the reader's notes about the file (see :class:`Mask`).
    """
    labels = _as_label_array(squeeze_to_3d(np.asarray(array), source=source), source=source)
    return Mask(
        labels=labels,
        affine=validate_affine(affine, source=source),
        source=source,
        warnings=tuple(warnings),
    )
