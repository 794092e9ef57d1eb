"""read_mask on inputs that look valid but are not: irregular DICOM slices, a NIfTI whose
qform and sform disagree, a singular MHA direction, a missing ``.mhd`` data file,
float16 masks and non-numeric spacing (docs/surfaces.md, "Reading masks")."""

from __future__ import annotations

import warnings
from pathlib import Path

import nibabel as nib
import numpy as np
import pytest
import SimpleITK as sitk

from lesioncurv import (
    MaskFileError,
    MaskGeometryError,
    MaskValueError,
    check_same_geometry,
    extract,
    read_mask,
)
from lesioncurv.read import MAX_LABEL

SERIES_UID = "1.2.826.0.1.3680043.2.1125.1.654321"


def _write_series(folder: Path, positions, *, orientation=(1, 0, 0, 0, 1, 0)) -> Path:
    """Write one 4 × 5 slice per ImagePositionPatient in ``positions`` (a tiny DICOM series)."""
    folder.mkdir()
    writer = sitk.ImageFileWriter()
    writer.KeepOriginalImageUIDOn()
    for k, position in enumerate(positions):
        image = sitk.GetImageFromArray(np.full((5, 4), k % 2, np.int16))
        tags = {
            "0008|0060": "OT",
            "0020|000d": SERIES_UID + ".0",
            "0020|000e": SERIES_UID,
            "0020|0013": str(k + 1),
            "0020|0032": "\\".join(f"{p:.6f}" for p in position),
            "0020|0037": "\\".join(f"{c:.6f}" for c in orientation),
            "0028|0030": "0.8\\0.8",
            "0008|0018": f"{SERIES_UID}.{k + 1}",
        }
        for key, value in tags.items():
            image.SetMetaData(key, value)
        writer.SetFileName(str(folder / f"slice{k:03d}.dcm"))
        writer.Execute(image)
    return folder


def _axial_positions(z_values) -> list[tuple[float, float, float]]:
    return [(-10.0, 20.0, float(z)) for z in z_values]


def test_dicom_series_with_a_missing_slice_is_refused(tmp_path):
    z = [2.0 * k for k in range(8) if k != 4]
    folder = _write_series(tmp_path / "missing", _axial_positions(z))
    pattern = (
        r"missing: slice positions are not evenly spaced: gap 4 mm between slices 3 and 4 "
        r"\(at 6 and 10 mm along the slice normal\), 2 mm elsewhere \(a missing slice\?\)"
    )
    with pytest.raises(MaskGeometryError, match=pattern):
        read_mask(folder)
    # The grid of an image series is checked the same way (header-only reads use it too).
    with pytest.raises(MaskGeometryError, match="not evenly spaced"):
        check_same_geometry(folder, read_mask(np.zeros((4, 5, 7), np.uint8), spacing=(1, 1, 1)))


def test_dicom_series_with_unequal_gaps_is_refused(tmp_path):
    z = [2.0 * k + (0.7 if k > 3 else 0.0) for k in range(8)]
    folder = _write_series(tmp_path / "gaps", _axial_positions(z))
    with pytest.raises(MaskGeometryError, match=r"gaps: .*gap 2\.7 mm between slices 3 and 4"):
        read_mask(folder)
    z = [0.0, 2.0, 4.0, 6.0, 8.5, 11.0]  # two regular parts: several gaps differ
    folder = _write_series(tmp_path / "two_parts", _axial_positions(z))
    with pytest.raises(
        MaskGeometryError, match=r"2\.5 mm .*2 of 5 gaps differ from the typical 2 mm"
    ):
        read_mask(folder)


def test_dicom_series_with_rounded_oblique_positions_is_read(tmp_path):
    # An oblique series whose positions carry the rounding of 6-decimal strings and of
    # float32 arithmetic (up to 4e-4 mm): normal files, read as a regular 1.25 mm grid.
    angle = np.radians(20.0)
    row = np.array([np.cos(angle), np.sin(angle), 0.0])
    column = np.array([0.0, 0.0, 1.0])
    normal = np.cross(row, column)
    noise = np.array([0.0, 3e-4, -4e-4, 1e-4, 4e-4, -2e-4])
    positions = [
        np.array([100.0, -50.0, 30.0]) + (1.25 * k + e) * normal for k, e in enumerate(noise)
    ]
    folder = _write_series(tmp_path / "oblique", positions, orientation=(*row, *column))
    mask = read_mask(folder)
    np.testing.assert_allclose(mask.spacing[2], 1.25, atol=1e-3)
    assert mask.warnings == ()


def _nifti_with_two_xforms(path: Path, sform: np.ndarray, qform: np.ndarray) -> Path:
    labels = np.zeros((6, 6, 6), np.uint8)
    labels[2:4, 2:4, 2:4] = 1
    image = nib.Nifti1Image(labels, sform)
    image.set_sform(sform, code=2)
    image.set_qform(qform, code=1)
    nib.save(image, str(path))
    return path


def test_nifti_qform_and_sform_disagreeing_warns_in_the_rows(tmp_path):
    sform = np.diag([0.8, 0.8, 2.0, 1.0])
    path = _nifti_with_two_xforms(tmp_path / "qs.nii.gz", sform, np.diag([1.0, 1.0, 3.0, 1.0]))
    mask = read_mask(path)
    # The NIfTI rule (and nibabel's): the sform is used when its code is > 0.
    np.testing.assert_allclose(mask.affine, np.diag([-1.0, -1.0, 1.0, 1.0]) @ sform, atol=1e-6)
    (warning,) = mask.warnings
    assert warning.startswith("qform and sform disagree by up to 5.72 mm;")
    assert "the sform is used (the NIfTI rule)" in warning
    assert "PyRadiomics may read the qform" in warning
    assert read_mask(nib.load(str(path))).warnings == mask.warnings
    row = extract(path)[0]
    assert row["status"] == "ok"
    assert "qform and sform disagree" in row["warnings"]


def test_nifti_qform_and_sform_that_agree_do_not_warn(tmp_path):
    # An oblique grid written by ITK (qform quaternion and sform rows from one direction
    # matrix, so they differ by float rounding only) and a nibabel file with both set.
    image = sitk.GetImageFromArray(np.ones((4, 5, 6), np.uint8))
    image.SetSpacing((0.7, 0.9, 2.5))
    image.SetOrigin((-120.25, 80.5, 301.75))
    angle = np.radians(17.0)
    rotation = np.array(
        [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    )
    image.SetDirection(rotation.reshape(-1).tolist())
    sitk.WriteImage(image, str(tmp_path / "itk.nii.gz"))
    header = nib.load(str(tmp_path / "itk.nii.gz")).header
    assert int(header["qform_code"]) > 0 and int(header["sform_code"]) > 0
    assert read_mask(tmp_path / "itk.nii.gz").warnings == ()
    affine = np.eye(4)
    affine[:3, :3] = rotation * [0.7, 0.9, 2.5]
    affine[:3, 3] = [-120.25, 80.5, 301.75]
    path = _nifti_with_two_xforms(tmp_path / "same.nii.gz", affine, affine)
    assert read_mask(path).warnings == ()


_MHA_HEADER = (
    "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
    "CompressedData = False\nTransformMatrix = {matrix}\nOffset = 1 2 3\n"
    "ElementSpacing = 0.8 0.8 2\nDimSize = 3 3 3\nElementType = MET_UCHAR\n"
    "ElementDataFile = {data}\n"
)


def test_singular_direction_matrix_is_a_geometry_error(tmp_path):
    path = tmp_path / "singular.mha"
    header = _MHA_HEADER.format(matrix="1 0 0 1 0 0 0 0 1", data="LOCAL")
    path.write_bytes(header.encode() + bytes(27))
    with pytest.raises(MaskGeometryError, match=r"singular\.mha: direction matrix is singular"):
        read_mask(path)


_NHDR_HEADER = (
    "NRRD0004\ntype: uint8\ndimension: 3\nspace: left-posterior-superior\nsizes: 3 3 3\n"
    "space directions: (1,0,0) (0,1,0) (0,0,1)\nkinds: domain domain domain\nencoding: raw\n"
    "space origin: (0,0,0)\ndata file: {data}\n\n"
)


@pytest.mark.parametrize(
    ("name", "header"),
    [
        ("header.mhd", _MHA_HEADER.format(matrix="1 0 0 0 1 0 0 0 1", data="missing.raw")),
        ("header.nhdr", _NHDR_HEADER.format(data="missing.raw")),
    ],
)
def test_detached_header_whose_data_file_is_missing_names_it(tmp_path, name, header):
    path = tmp_path / name
    path.write_text(header)
    with pytest.raises(MaskFileError, match=rf"{name}: its data file missing\.raw does not exist"):
        read_mask(path)
    (tmp_path / "missing.raw").write_bytes(bytes(27))
    assert read_mask(path).shape == (3, 3, 3)


def test_float16_mask_gives_no_numpy_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mask = read_mask(np.ones((3, 3, 3), np.float16), spacing=(1, 1, 1))
    assert mask.labels.dtype == np.int32


@pytest.mark.parametrize("dtype", [np.uint32, np.int64, np.uint64, np.float32, np.float64])
def test_labels_beyond_the_int32_range_are_refused_whatever_the_dtype(dtype):
    labels = np.zeros((3, 3, 3), dtype)
    largest = 2**31 - 128 if dtype == np.float32 else MAX_LABEL  # float32 holds no 2**31 - 1
    labels[1, 1, 1] = largest
    assert read_mask(labels, spacing=(1, 1, 1)).labels.max() == largest
    labels[1, 1, 1] = dtype(2**32) if np.dtype(dtype).itemsize == 8 else dtype(MAX_LABEL + 1)
    with pytest.raises(
        MaskValueError, match=rf"<numpy array>: label value \d+ exceeds {MAX_LABEL}"
    ):
        read_mask(labels, spacing=(1, 1, 1))


@pytest.mark.parametrize("spacing", ["1,1,1", "1", ("a", 1, 1), object(), {"x": 1}])
def test_non_numeric_spacing_is_a_geometry_error(spacing):
    with pytest.raises(MaskGeometryError, match=r"<numpy array>: spacing must be 3 numbers"):
        read_mask(np.ones((2, 2, 2), np.uint8), spacing=spacing)


def test_non_numeric_affine_is_a_geometry_error():
    with pytest.raises(MaskGeometryError, match=r"<numpy array>: affine must be a 4x4"):
        read_mask(np.ones((2, 2, 2), np.uint8), affine="eye")


@pytest.mark.parametrize("tolerance", ["x", None, True, float("nan"), -1.0])
def test_check_same_geometry_refuses_a_tolerance_that_is_no_number(tolerance):
    grid = np.zeros((4, 4, 4), dtype=np.uint8)
    with pytest.raises(MaskGeometryError, match="geometry tolerance must be a finite number"):
        check_same_geometry(grid, grid, tolerance=tolerance)
