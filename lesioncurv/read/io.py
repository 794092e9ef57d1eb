"""Reading label masks from files and in-memory images into :class:`Mask`.

World frame: **LPS** millimetres everywhere (the DICOM/ITK convention). NIfTI
files store RAS, converted with ``diag(-1, -1, 1)``. Label arrays are indexed
``(i, j, k)`` in the order of the affine's columns; SimpleITK's ``(z, y, x)``
arrays are transposed on read.
"""

from __future__ import annotations

import errno
import os
import re
from collections.abc import Sequence
from numbers import Real
from pathlib import Path
from typing import Any

import numpy as np

from lesioncurv.errors import MaskDimensionError, MaskFileError, MaskGeometryError
from lesioncurv.read.mask import Mask
from lesioncurv.read.validate import (
    affine_from_spacing,
    mask_from_array,
    shape_3d,
    validate_affine,
)

__all__ = ["MaskSource", "check_same_geometry", "read_geometry", "read_mask"]

MaskSource = Any
"""Anything :func:`read_mask` accepts: a path, a SimpleITK or nibabel image,
a numpy array (with ``spacing=`` or ``affine=``) or a :class:`Mask`."""

RAS_TO_LPS = np.diag([-1.0, -1.0, 1.0, 1.0])
_NIFTI_SUFFIXES = (".nii", ".nii.gz")
_ITK_SUFFIXES = (".nrrd", ".nhdr", ".mha", ".mhd")


def read_mask(
    source: MaskSource,
    *,
    spacing: object = None,
    affine: object = None,
) -> Mask:
    """Return the label mask read from a file, a folder or an in-memory image.

    Parameters
    ----------
    source : str, PathLike, SimpleITK.Image, nibabel image, ndarray or Mask
        - ``.nii`` / ``.nii.gz``: read with nibabel (RAS converted to LPS);
        - ``.nrrd`` / ``.nhdr`` / ``.mha`` / ``.mhd`` (and any other format
          SimpleITK reads): read with SimpleITK;
        - a folder: a DICOM image series read with SimpleITK's
          ``ImageSeriesReader`` (DICOM SEG objects are not supported);
        - a ``SimpleITK.Image`` or a nibabel spatial image;
        - a numpy array indexed ``(i, j, k)`` with ``spacing=`` (mm) and/or
          ``affine=`` (4×4, LPS);
        - a :class:`Mask`, returned unchanged.
    spacing : sequence of 3 floats, optional
        Voxel size in mm for a numpy array (axis-aligned grid at the origin).
    affine : array_like (4, 4), optional
        Index→world map (LPS, mm) for a numpy array. When given with
        ``spacing``, its column norms must equal ``spacing``.

    Returns
    -------
    Mask
        Integer labels (0 = background) and the exact LPS affine.

    Raises
    ------
    MaskFileError
        Missing, unreadable, corrupt file or unknown format.
    MaskDimensionError
        Not a 3-D scalar image. A 4-D image whose trailing axes all have length 1
        is squeezed to 3-D and accepted.
    MaskValueError
        Non-integer, NaN or negative values (float masks holding exact integers
        are accepted and converted to int32).
    MaskGeometryError
        NaN, zero or negative spacing, a singular or malformed affine; a NIfTI
        file whose grid rests on a zero ``pixdim`` (no sform), which nibabel
        alone would read as 1 mm.
    """
    if isinstance(source, Mask):
        if spacing is not None or affine is not None:
            raise MaskGeometryError(f"{source.source}: a Mask already carries its geometry")
        return source
    if isinstance(source, np.ndarray):
        return _mask_from_numpy(source, spacing=spacing, affine=affine)
    if spacing is not None or affine is not None:
        raise MaskGeometryError(
            f"{_describe(source)}: spacing= and affine= are only for numpy arrays; "
            "files and images carry their own geometry"
        )
    if isinstance(source, (str, os.PathLike)):
        return _read_path(Path(source))
    if _is_sitk_image(source):
        return _mask_from_sitk(source, source_name="<SimpleITK.Image>")
    if _is_nibabel_image(source):
        return _mask_from_nibabel(source, source_name=_nibabel_name(source))
    raise MaskFileError(
        f"{_describe(source)}: cannot read a mask from an object of type {type(source).__name__}"
    )


def read_geometry(
    source: MaskSource, *, role: str = "image"
) -> tuple[tuple[int, int, int], np.ndarray, str]:
    """Return ``(shape, affine, source_name)`` of an image without validating its values.

    Reads only the header of a file where the format allows. Used to compare
    an intensity image's grid with a mask's (the image need not hold integers).
    ``role`` ("image" or "mask") is what error messages call the volume.
    """
    if isinstance(source, Mask):
        return source.shape, source.affine, source.source
    if isinstance(source, (str, os.PathLike)):
        return _file_geometry(Path(source), role=role)
    if _is_sitk_image(source):
        return _sitk_geometry(source, "<SimpleITK.Image>", role=role)
    if _is_nibabel_image(source):
        name = _nibabel_name(source)
        shape = tuple(int(n) for n in source.shape)
        return shape_3d(shape, source=name, kind=role), RAS_TO_LPS @ source.affine, name
    mask = read_mask(source)
    return mask.shape, mask.affine, mask.source


def _file_geometry(path: Path, *, role: str) -> tuple[tuple[int, int, int], np.ndarray, str]:
    """Return ``(shape, affine, name)`` read from a file's header (or a DICOM folder)."""
    _check_exists(path)
    name = str(path)
    if _has_suffix(path, _NIFTI_SUFFIXES):
        header_image = _load_nifti(path, what="NIfTI header")
        shape = tuple(int(n) for n in header_image.shape)
        return shape_3d(shape, source=name, kind=role), RAS_TO_LPS @ header_image.affine, name
    if path.is_dir():
        return _sitk_geometry(_read_dicom_series(path), name, role=role)
    import SimpleITK as sitk

    reader = sitk.ImageFileReader()
    reader.SetFileName(name)
    try:
        reader.ReadImageInformation()
    except RuntimeError as error:
        raise MaskFileError(f"{name}: cannot read image header ({_itk_reason(error)})") from error
    dim = reader.GetDimension()
    if dim < 3:
        raise MaskDimensionError(f"{name}: {role} must be three-dimensional, got {dim}-D")
    direction = np.array(reader.GetDirection()).reshape(dim, dim)
    affine = _itk_affine(reader.GetSpacing()[:3], reader.GetOrigin()[:3], direction)
    return shape_3d(tuple(int(n) for n in reader.GetSize()), source=name, kind=role), affine, name


def _corner_separation(
    first: np.ndarray, second: np.ndarray, shape: Sequence[int], *, margin: float
) -> float:
    """Return the largest distance (mm) between where two index→world affines put a grid's
    corners: its corner voxels' centres pushed out by ``margin`` voxels along each axis."""
    axes = [[-margin, n - 1 + margin] for n in shape]
    corners = np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1)
    corners = np.vstack([corners, np.ones((1, 8))])
    return float(np.linalg.norm((first @ corners - second @ corners)[:3], axis=0).max())


def check_same_geometry(
    image: MaskSource,
    mask: MaskSource,
    *,
    tolerance: float = 1e-3,
) -> None:
    """Return None when an image lies on the same voxel grid as a mask; raise otherwise.

    Parameters
    ----------
    image, mask
        Anything :func:`read_mask` accepts (the image's values are not read
        when it is a file; only its header).
    tolerance : float
        Largest allowed distance between the two grids' corner voxel centres,
        as a fraction of the smallest voxel spacing (default 1e-3; the
        ``geometry_tolerance`` configuration key). A relative spacing
        difference ``d`` moves the far corner of an ``n``-voxel axis by about
        ``n·d`` voxels, so a 0.04 % difference on 512 voxels needs a
        tolerance above 0.2.

    Raises
    ------
    MaskGeometryError
        Different grid sizes, or an affine that places the grid elsewhere;
        the message says what differs (size, spacing, origin, direction).
    """
    is_number = isinstance(tolerance, Real) and not isinstance(tolerance, bool)
    if not (is_number and np.isfinite(tolerance) and tolerance >= 0):
        raise MaskGeometryError(
            f"geometry tolerance must be a finite number >= 0, got {tolerance!r}"
        )
    image_shape, image_affine, image_name = read_geometry(image, role="image")
    mask_shape, mask_affine, mask_name = read_geometry(mask, role="mask")
    if tuple(image_shape) != tuple(mask_shape):
        raise MaskGeometryError(
            f"{image_name}: image grid {tuple(image_shape)} differs from mask {mask_name} "
            f"grid {tuple(mask_shape)}"
        )
    distance = _corner_separation(image_affine, mask_affine, mask_shape, margin=0.0)
    spacing = np.linalg.norm(mask_affine[:3, :3], axis=0).min()
    if not distance <= tolerance * spacing:
        differences = "; ".join(_geometry_differences(image_affine, mask_affine))
        raise MaskGeometryError(
            f"{image_name}: image geometry differs from mask {mask_name}: {differences}; "
            f"grid corners are up to {distance:.4g} mm apart (tolerance {tolerance:g} × "
            f"the smallest voxel spacing = {tolerance * spacing:.3g} mm; "
            "raise it with the geometry_tolerance option if the grids are the same)"
        )


def _geometry_differences(image_affine: np.ndarray, mask_affine: np.ndarray) -> list[str]:
    """Return what differs between two grids' affines (spacing, origin, direction), as text."""
    image_spacing = np.linalg.norm(image_affine[:3, :3], axis=0)
    mask_spacing = np.linalg.norm(mask_affine[:3, :3], axis=0)
    found = []
    if not np.allclose(image_spacing, mask_spacing, rtol=1e-9, atol=0.0):
        relative = np.abs(image_spacing - mask_spacing).max() / mask_spacing.min()
        found.append(
            f"spacing {_triple(image_spacing)} vs {_triple(mask_spacing)} mm "
            f"({100 * relative:.3g} % apart)"
        )
    shift = float(np.linalg.norm(image_affine[:3, 3] - mask_affine[:3, 3]))
    if shift > 0:
        found.append(
            f"origin {_triple(image_affine[:3, 3])} vs {_triple(mask_affine[:3, 3])} mm "
            f"({shift:.4g} mm apart)"
        )
    cosines = np.sum(
        (image_affine[:3, :3] / image_spacing) * (mask_affine[:3, :3] / mask_spacing), axis=0
    )
    angle = float(np.degrees(np.arccos(np.clip(cosines.min(), -1.0, 1.0))))
    if angle > 0:
        found.append(f"axis directions up to {angle:.3g}° apart")
    return found or ["their affines differ"]


def _triple(values: np.ndarray) -> str:
    return "(" + ", ".join(f"{float(v):.6g}" for v in values) + ")"


# --- numpy ------------------------------------------------------------------


def _mask_from_numpy(array: np.ndarray, *, spacing: object, affine: object) -> Mask:
    source = "<numpy array>"
    if affine is None and spacing is None:
        raise MaskGeometryError(f"{source}: give spacing= (mm) or affine= for a numpy array")
    if affine is not None:
        matrix = validate_affine(affine, source=source)
        if spacing is not None:
            expected = affine_from_spacing(spacing, source=source).diagonal()[:3]
            if not np.allclose(np.linalg.norm(matrix[:3, :3], axis=0), expected, rtol=1e-6):
                raise MaskGeometryError(
                    f"{source}: spacing {expected.tolist()} disagrees with the affine's "
                    f"column norms {np.linalg.norm(matrix[:3, :3], axis=0).tolist()}"
                )
    else:
        matrix = affine_from_spacing(spacing, source=source)
    return mask_from_array(array, matrix, source=source)


# --- files ------------------------------------------------------------------


def _check_exists(path: Path) -> None:
    try:
        os.stat(path)
    except OSError as error:
        raise MaskFileError(f"{path}: {_missing_reason(path, error)}") from error
    if not os.access(path, os.R_OK):
        raise MaskFileError(f"{path}: permission denied")


def _missing_reason(path: Path, error: OSError) -> str:
    """Return why ``os.stat`` failed on a path, in words (a loop or a broken link is named)."""
    if error.errno == errno.ELOOP:
        return "symbolic link loop (too many levels of symbolic links; it never reaches a file)"
    if path.is_symlink():
        return f"broken symbolic link (it points to {os.readlink(path)}, which does not exist)"
    if error.errno == errno.ENOENT:
        return "no such file or directory"
    if error.errno == errno.EACCES:
        return "permission denied"
    return error.strerror or str(error)


def _read_path(path: Path) -> Mask:
    _check_exists(path)
    if path.is_dir():
        return _mask_from_sitk(_read_dicom_series(path), source_name=str(path))
    if _has_suffix(path, _NIFTI_SUFFIXES):
        return _mask_from_nibabel(_load_nifti(path, what="NIfTI file"), source_name=str(path))
    import SimpleITK as sitk

    try:
        image = sitk.ReadImage(str(path))
    except RuntimeError as error:
        raise _itk_read_error(path, error) from error
    return _mask_from_sitk(image, source_name=str(path))


def _itk_read_error(path: Path, error: RuntimeError) -> Exception:
    """Return the lesioncurv error of a file SimpleITK could not read."""
    text = str(error)
    # ITK refuses a zero spacing or a singular direction while reading: a geometry
    # problem, not a broken file.
    if "spacing" in text.lower():
        return MaskGeometryError(f"{path}: unusable spacing ({_first_line(error)})")
    if "determinant is 0" in text:
        return MaskGeometryError(
            f"{path}: direction matrix is singular (determinant 0: its axes are coplanar)"
        )
    return MaskFileError(f"{path}: {_itk_read_problem(path, error)}")


# Where a detached header names its voxel file: MetaImage (.mhd) and NRRD (.nhdr).
_DATA_FILE_FIELD = re.compile(r"^\s*(?:ElementDataFile\s*=|data ?file:)\s*(.+?)\s*$", re.MULTILINE)


def _missing_data_file(path: Path) -> str | None:
    """Return the data file a detached header names when that file does not exist, else None.

    A file list (``LIST``) or a numbered pattern (``slice%03d.raw 1 10 1``) is
    not checked; ITK's message about those is kept.
    """
    try:
        with open(path, "rb") as handle:
            header = handle.read(65536).decode("latin-1")
    except OSError:
        return None
    found = _DATA_FILE_FIELD.search(header)
    if found is None:
        return None
    name = found.group(1)
    if name.split()[0].upper() in ("LOCAL", "LIST") or "%" in name:
        return None
    return None if (path.parent / name).exists() else name


def _itk_read_problem(path: Path, error: RuntimeError) -> str:
    """Return why SimpleITK could not read a file that exists, in words."""
    kind = "image file" if _has_suffix(path, _ITK_SUFFIXES) else "file (unknown format?)"
    missing = _missing_data_file(path) if _has_suffix(path, _ITK_SUFFIXES) else None
    if missing is not None:
        return f"its data file {missing} does not exist (looked for {path.parent / missing})"
    import SimpleITK as sitk

    reader = sitk.ImageFileReader()
    reader.SetFileName(str(path))
    try:
        reader.ReadImageInformation()
    except RuntimeError:
        return f"cannot read {kind} ({_itk_reason(error)})"
    size = " × ".join(str(n) for n in reader.GetSize())
    # The header reads, the voxels do not: a file cut short (a copy or download
    # interrupted) or damaged; ITK's own reason is often a stale errno text.
    return (
        f"cannot read the voxel data of the {kind}: it is truncated or corrupt "
        f"(its header reads, size {size}; ITK: {_itk_reason(error)})"
    )


def _itk_reason(error: Exception) -> str:
    """Return the informative line of an ITK error, without the stale errno text ITK appends.

    ITK adds ``Reason: <strerror(errno)>`` whatever the failure, so a file that
    exists but is cut short reads "No such file or directory"; that line is
    dropped and the one before it (what ITK was doing) kept.
    """
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    lines = [line for line in lines if not line.startswith("Reason:")] or lines
    if not lines:
        return type(error).__name__
    # "ITK ERROR: MetaImageIO(0x55...): File cannot be read: ..." -> after the object's address.
    return re.sub(r"^.*?\(0x[0-9a-fA-F]+\):\s*", "", lines[-1])


def _load_nifti(path: Path, *, what: str) -> Any:
    """Return the nibabel image of a NIfTI file, refusing a zero voxel size nibabel would hide.

    nibabel replaces a zero ``pixdim`` by 1 mm (with a notice on stderr that
    does not name the file); when no sform places the grid (``sform_code`` 0)
    the affine then rests on that invented 1 mm, so such a file is refused.
    With an sform the affine is the sform's and the file is read as it says.
    """
    import nibabel as nib
    from nibabel.imageglobals import logger

    _check_nifti_pixdim(path)
    # Checked above, so nibabel's notice would only repeat it without the file name.
    # (nibabel's LoggingOutputSuppressor leaves logging's last-resort handler printing.)
    was_disabled, logger.disabled = logger.disabled, True
    try:
        return nib.load(str(path))
    except Exception as error:
        raise MaskFileError(f"{path}: cannot read {what} ({error})") from error
    finally:
        logger.disabled = was_disabled


def _check_nifti_pixdim(path: Path) -> None:
    """Raise MaskGeometryError when a NIfTI header's grid rests on a zero or non-finite pixdim."""
    header = _raw_nifti_header(path)
    if header is None or int(header["sform_code"]) > 0:
        return
    pixdim = np.asarray(header["pixdim"][1:4], dtype=np.float64)
    if np.all(np.isfinite(pixdim)) and np.all(pixdim != 0):
        return
    source = "qform" if int(header["qform_code"]) > 0 else "pixdim (no qform or sform)"
    raise MaskGeometryError(
        f"{path}: NIfTI voxel size pixdim[1:4] = {pixdim.tolist()} has a zero or non-finite "
        f"entry and the grid is placed by its {source}; nibabel would read it as 1 mm. "
        "Set the true voxel size (pixdim) or an sform in the file"
    )


def _raw_nifti_header(path: Path) -> Any:
    """Return a NIfTI file's header as stored (no fixes applied), or None when unreadable."""
    import io

    import nibabel as nib
    from nibabel.openers import ImageOpener

    try:
        with ImageOpener(str(path)) as handle:
            data = handle.read(540)
        for header_class in (nib.Nifti1Header, nib.Nifti2Header):
            try:
                return header_class.from_fileobj(io.BytesIO(data), check=False)
            except Exception:
                continue
    except Exception:
        return None  # nib.load below says what is wrong with the file
    return None


def _read_dicom_series(folder: Path) -> Any:
    import SimpleITK as sitk

    try:
        series_ids = sitk.ImageSeriesReader.GetGDCMSeriesIDs(str(folder))
    except RuntimeError as error:
        raise MaskFileError(f"{folder}: cannot scan for DICOM series ({error})") from error
    if not series_ids:
        raise MaskFileError(f"{folder}: folder holds no DICOM image series")
    if len(series_ids) > 1:
        raise MaskFileError(
            f"{folder}: folder holds {len(series_ids)} DICOM series; give a folder with one"
        )
    reader = sitk.ImageSeriesReader()
    files = sitk.ImageSeriesReader.GetGDCMSeriesFileNames(str(folder), series_ids[0])
    reader.SetFileNames(files)
    # Each file's tags, to check the slice positions the reader stacks as a regular grid.
    reader.MetaDataDictionaryArrayUpdateOn()
    try:
        image = reader.Execute()
    except RuntimeError as error:
        raise MaskFileError(f"{folder}: cannot read DICOM series ({_first_line(error)})") from error
    positions = _slice_positions(reader, len(files))
    if positions is not None:
        _check_slice_gaps(folder, positions)
    return image


# A DICOM slice gap may differ from the typical one by this fraction of it plus
# this many mm. ImagePositionPatient is a decimal string that writers give with
# at least 3 decimals (<= 5e-4 mm rounding a coordinate, so <= 1e-3 mm on a gap
# along an axis); writers computing positions in float32 round a 500 mm
# coordinate by ~3e-5 mm, and an oblique series sums the roundings of three
# coordinates, which the relative term covers (2e-3 mm on a 2 mm gap). A missing
# slice (a gap 100 % larger) or a 2.0 / 2.7 mm mix is far beyond both.
_SLICE_GAP_RTOL = 1e-3
_SLICE_GAP_ATOL_MM = 1e-3


def _slice_positions(reader: Any, n_files: int) -> np.ndarray | None:
    """Return each slice's position (mm) along the slice normal, in the order read.

    The normal is the cross product of ImageOrientationPatient's row and column
    cosines (the first file's); the position is ImagePositionPatient projected on
    it. None when a file lacks either tag or holds no numbers there (nothing to check).
    """
    try:
        cosines = [float(c) for c in reader.GetMetaData(0, "0020|0037").split("\\")]
        corners = [
            [float(c) for c in reader.GetMetaData(k, "0020|0032").split("\\")]
            for k in range(n_files)
        ]
    except (RuntimeError, ValueError, IndexError):
        return None
    if len(cosines) != 6 or any(len(corner) != 3 for corner in corners):
        return None
    normal = np.cross(cosines[:3], cosines[3:])
    return np.asarray(corners, dtype=np.float64) @ normal


def _check_slice_gaps(folder: Path, positions: np.ndarray) -> None:
    """Raise MaskGeometryError when a DICOM series' slices are not evenly spaced.

    SimpleITK stacks them as a regular grid with the average gap (and only a
    warning on stderr that names no file), so a missing slice would shrink the
    lesion silently.
    """
    if positions.size < 3:
        return
    gaps = np.diff(positions)
    typical = float(np.median(gaps))
    deviation = np.abs(gaps - typical)
    irregular = deviation > _SLICE_GAP_RTOL * abs(typical) + _SLICE_GAP_ATOL_MM
    if not irregular.any():
        return
    worst = int(np.argmax(deviation))
    gap = abs(float(gaps[worst]))
    if irregular.sum() == 1:
        typical_text = f"{abs(typical):.4g} mm elsewhere"
    else:
        typical_text = (
            f"{irregular.sum()} of {gaps.size} gaps differ from the typical {abs(typical):.4g} mm"
        )
    raise MaskGeometryError(
        f"{folder}: slice positions are not evenly spaced: gap {gap:.4g} mm between slices "
        f"{worst} and {worst + 1} (at {positions[worst]:.6g} and {positions[worst + 1]:.6g} mm "
        f"along the slice normal), {typical_text}{_gap_hint(gap, abs(typical))}"
    )


def _gap_hint(gap: float, typical: float) -> str:
    """Return what an odd slice gap most likely means, in words."""
    if typical > 0 and gap > 1.5 * typical:
        missing = round(gap / typical) - 1
        if abs(gap - (missing + 1) * typical) <= 0.05 * typical:
            return " (a missing slice?)" if missing == 1 else f" ({missing} missing slices?)"
    if gap <= _SLICE_GAP_ATOL_MM:
        return " (a repeated slice?)"
    return "; resample the series to a regular grid first"


def _has_suffix(path: Path, suffixes: tuple[str, ...]) -> bool:
    name = path.name.lower()
    return any(name.endswith(suffix) for suffix in suffixes)


def _first_line(error: Exception) -> str:
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    # ITK messages start with a file/line location; the last line says what went wrong.
    return lines[-1] if lines else type(error).__name__


# --- SimpleITK --------------------------------------------------------------


def _is_sitk_image(obj: object) -> bool:
    return type(obj).__module__.startswith("SimpleITK") and type(obj).__name__ == "Image"


def _itk_affine(spacing: Any, origin: Any, direction: np.ndarray) -> np.ndarray:
    affine = np.eye(4)
    affine[:3, :3] = np.asarray(direction, dtype=np.float64)[:3, :3] * np.asarray(
        spacing, dtype=np.float64
    )
    affine[:3, 3] = origin
    return affine


def _sitk_geometry(
    image: Any, name: str, *, role: str
) -> tuple[tuple[int, int, int], np.ndarray, str]:
    dim = image.GetDimension()
    if dim < 3:
        raise MaskDimensionError(f"{name}: {role} must be three-dimensional, got {dim}-D")
    size = tuple(int(n) for n in image.GetSize())
    direction = np.array(image.GetDirection()).reshape(dim, dim)
    affine = _itk_affine(image.GetSpacing()[:3], image.GetOrigin()[:3], direction)
    return shape_3d(size, source=name, kind=role), affine, name


def _mask_from_sitk(image: Any, *, source_name: str) -> Mask:
    import SimpleITK as sitk

    if image.GetNumberOfComponentsPerPixel() != 1:
        raise MaskDimensionError(
            f"{source_name}: image has {image.GetNumberOfComponentsPerPixel()} components "
            "per voxel (a vector image); a mask must be scalar"
        )
    dim = image.GetDimension()
    if dim == 2:
        raise MaskDimensionError(f"{source_name}: mask must be three-dimensional, got 2-D")
    if dim == 4:
        if image.GetSize()[3] != 1:
            raise MaskDimensionError(
                f"{source_name}: mask must be three-dimensional, got 4-D size {image.GetSize()}"
                " (a 4-D image is accepted only with a trailing axis of length 1)"
            )
        direction4 = np.array(image.GetDirection()).reshape(4, 4)
        spacing4, origin4 = image.GetSpacing(), image.GetOrigin()
        array = sitk.GetArrayViewFromImage(image)[0]
        affine = _itk_affine(spacing4[:3], origin4[:3], direction4)
    elif dim == 3:
        array = sitk.GetArrayViewFromImage(image)
        affine = _itk_affine(
            image.GetSpacing(), image.GetOrigin(), np.array(image.GetDirection()).reshape(3, 3)
        )
    else:
        raise MaskDimensionError(f"{source_name}: mask must be three-dimensional, got {dim}-D")
    # SimpleITK arrays are (z, y, x); the affine's columns are (x, y, z).
    labels = np.array(array).transpose(2, 1, 0)
    return mask_from_array(labels, affine, source=source_name)


# --- nibabel ----------------------------------------------------------------


def _is_nibabel_image(obj: object) -> bool:
    return type(obj).__module__.startswith("nibabel") and hasattr(obj, "dataobj")


def _nibabel_name(image: Any) -> str:
    filename = image.get_filename() if hasattr(image, "get_filename") else None
    return str(filename) if filename else f"<{type(image).__name__}>"


def _mask_from_nibabel(image: Any, *, source_name: str) -> Mask:
    shape = tuple(int(n) for n in image.shape)
    if len(shape) != 3:
        # Check the dimension before loading the data so a 4-D series is not read whole.
        shape_3d(shape, source=source_name)
    try:
        # dataobj keeps the stored integer type unless the header scales values.
        array = np.asanyarray(image.dataobj)
    except Exception as error:
        raise MaskFileError(f"{source_name}: cannot read image data ({error})") from error
    affine = image.affine
    if affine is None:
        raise MaskGeometryError(f"{source_name}: NIfTI image has no affine")
    return mask_from_array(
        array,
        RAS_TO_LPS @ np.asarray(affine, dtype=np.float64),
        source=source_name,
        warnings=_xform_disagreement(image.header, shape[:3]),
    )


# How far apart a NIfTI file's qform and sform may place the grid before the
# user is told. A file's two xforms legitimately differ by rounding: the qform is
# a float32 quaternion, offset and pixdim, the sform float32 rows, which moves
# the corners of a 500 mm grid by ~1e-4 mm; writers that derive the quaternion
# from a slightly non-orthogonal matrix (DICOM direction cosines given to 6
# decimals) add up to ~1e-6 of the extent. 1e-3 mm plus 1e-4 of the grid's
# extent is far above both and far below a disagreement that changes a feature.
_XFORM_ATOL_MM = 1e-3
_XFORM_RTOL = 1e-4


def _xform_disagreement(header: Any, shape: tuple[int, ...]) -> tuple[str, ...]:
    """Return a warning when a NIfTI header's qform and sform (both set) place the grid apart.

    The sform is used (the NIfTI rule when its code is > 0, and nibabel's), but
    ITK, and with it PyRadiomics and 3D Slicer, may read the qform, so the
    lesion measured there would differ from the one measured here.
    """
    try:
        if int(header["qform_code"]) <= 0 or int(header["sform_code"]) <= 0:
            return ()
        qform, sform = header.get_qform(), header.get_sform()
    except (KeyError, ValueError, TypeError, AttributeError):
        return ()  # not a NIfTI header (Analyze, MINC...): one xform only
    # The outer corners of the grid's corner voxels, where the two maps differ most.
    distance = _corner_separation(qform, sform, shape, margin=0.5)
    extent = float(np.linalg.norm(sform[:3, :3] @ np.asarray(shape, dtype=np.float64)))
    if distance <= _XFORM_ATOL_MM + _XFORM_RTOL * extent:
        return ()
    return (
        f"qform and sform disagree by up to {distance:.3g} mm; the sform is used (the NIfTI "
        "rule); ITK-based tools such as PyRadiomics may read the qform",
    )


def _describe(obj: object) -> str:
    if isinstance(obj, (str, os.PathLike)):
        return str(obj)
    return f"<{type(obj).__name__}>"
