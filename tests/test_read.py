"""read_mask: every supported input, the LPS frame and (i, j, k) indexing, and every bad input."""

from __future__ import annotations

import gzip
import struct
from pathlib import Path

import nibabel as nib
import numpy as np
import pytest
import SimpleITK as sitk

from lesioncurv import (
    LabelError,
    MaskDimensionError,
    MaskFileError,
    MaskGeometryError,
    MaskValueError,
    check_same_geometry,
    read_mask,
    surface_from_mask,
)

DATA = Path(__file__).parent / "data"
PROSTATE = DATA / "pyradiomics" / "prostate_phantom_subvolume-label.nrrd"
IBSI = DATA / "ibsi" / "mask.nii.gz"

# An asymmetric test volume: one marked voxel at a known index.
SHAPE = (5, 6, 7)
MARK = (1, 2, 3)
LPS_AFFINE = np.array(
    [
        [0.0, 0.5, 0.0, -10.0],
        [-0.7, 0.0, 0.0, 20.0],
        [0.0, 0.0, 3.0, 5.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


def _labels() -> np.ndarray:
    labels = np.zeros(SHAPE, dtype=np.int16)
    labels[MARK] = 4
    labels[3, 3, 3] = 2
    return labels


def _expected_mark_world() -> np.ndarray:
    return LPS_AFFINE[:3, :3] @ np.array(MARK, dtype=float) + LPS_AFFINE[:3, 3]


def _assert_marked(mask) -> None:
    assert mask.shape == SHAPE
    assert mask.labels[MARK] == 4
    world = mask.index_to_world(np.argwhere(mask.labels == 4))[0]
    np.testing.assert_allclose(world, _expected_mark_world(), atol=1e-6)


def _sitk_image(labels: np.ndarray, affine: np.ndarray) -> sitk.Image:
    image = sitk.GetImageFromArray(labels.transpose(2, 1, 0).copy())
    spacing = np.linalg.norm(affine[:3, :3], axis=0)
    image.SetSpacing(spacing.tolist())
    image.SetDirection((affine[:3, :3] / spacing).reshape(-1).tolist())
    image.SetOrigin(affine[:3, 3].tolist())
    return image


@pytest.mark.parametrize("suffix", [".nrrd", ".nhdr", ".mha", ".mhd"])
def test_itk_formats_give_lps_and_ijk(tmp_path, suffix):
    path = tmp_path / f"mask{suffix}"
    sitk.WriteImage(_sitk_image(_labels(), LPS_AFFINE), str(path))
    mask = read_mask(path)
    _assert_marked(mask)
    np.testing.assert_allclose(mask.affine, LPS_AFFINE, atol=1e-6)
    assert mask.source == str(path)


@pytest.mark.parametrize("suffix", [".nii", ".nii.gz"])
def test_nifti_is_converted_from_ras_to_lps(tmp_path, suffix):
    ras_affine = np.diag([-1.0, -1.0, 1.0, 1.0]) @ LPS_AFFINE
    path = tmp_path / f"mask{suffix}"
    nib.save(nib.Nifti1Image(_labels(), ras_affine), str(path))
    mask = read_mask(path)
    _assert_marked(mask)
    np.testing.assert_allclose(mask.affine, LPS_AFFINE, atol=1e-6)
    assert np.issubdtype(mask.labels.dtype, np.integer)


def test_nifti_and_nrrd_of_one_mask_agree(tmp_path):
    nib.save(
        nib.Nifti1Image(_labels(), np.diag([-1.0, -1.0, 1, 1]) @ LPS_AFFINE), tmp_path / "a.nii"
    )
    sitk.WriteImage(_sitk_image(_labels(), LPS_AFFINE), str(tmp_path / "a.nrrd"))
    a, b = read_mask(tmp_path / "a.nii"), read_mask(tmp_path / "a.nrrd")
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_allclose(a.affine, b.affine, atol=1e-6)


def test_in_memory_images_and_arrays():
    _assert_marked(read_mask(_sitk_image(_labels(), LPS_AFFINE)))
    ras = np.diag([-1.0, -1.0, 1.0, 1.0]) @ LPS_AFFINE
    _assert_marked(read_mask(nib.Nifti1Image(_labels(), ras)))
    _assert_marked(read_mask(_labels(), affine=LPS_AFFINE))
    mask = read_mask(_labels(), spacing=(0.5, 0.7, 3.0))
    np.testing.assert_allclose(mask.affine, np.diag([0.5, 0.7, 3.0, 1.0]))
    assert mask.source == "<numpy array>"
    assert read_mask(mask) is mask


def test_float_mask_with_integer_values_and_bool_mask_are_accepted():
    mask = read_mask(_labels().astype(np.float32), spacing=(1, 1, 1))
    assert np.issubdtype(mask.labels.dtype, np.integer)
    assert mask.labels[MARK] == 4
    assert read_mask(_labels() > 0, spacing=(1, 1, 1)).labels.max() == 1


def test_trailing_singleton_fourth_axis_is_squeezed(tmp_path):
    path = tmp_path / "m4.nii.gz"
    nib.save(nib.Nifti1Image(_labels()[..., None], np.eye(4)), str(path))
    assert read_mask(path).shape == SHAPE
    assert read_mask(_labels()[..., None], spacing=(1, 1, 1)).shape == SHAPE


def _write_dicom_series(folder: Path, labels: np.ndarray, spacing, origin) -> None:
    folder.mkdir()
    writer = sitk.ImageFileWriter()
    writer.KeepOriginalImageUIDOn()
    series = "1.2.826.0.1.3680043.2.1125.1.123456"
    for k in range(labels.shape[2]):
        image = sitk.GetImageFromArray(labels[:, :, k].T.astype(np.int16).copy())
        position = np.asarray(origin, dtype=float) + np.array([0.0, 0.0, k * spacing[2]])
        tags = {
            "0008|0060": "OT",
            "0020|000d": "1.2.826.0.1.3680043.2.1125.1.1",
            "0020|000e": series,
            "0020|0013": str(k + 1),
            "0020|0032": "\\".join(f"{p:.6f}" for p in position),
            "0020|0037": "1\\0\\0\\0\\1\\0",
            "0028|0030": f"{spacing[1]}\\{spacing[0]}",
            "0018|0050": str(spacing[2]),
            "0008|0018": f"{series}.{k + 1}",
        }
        for key, value in tags.items():
            image.SetMetaData(key, value)
        image.SetSpacing((spacing[0], spacing[1]))
        writer.SetFileName(str(folder / f"slice{k:03d}.dcm"))
        writer.Execute(image)


def test_dicom_series_folder(tmp_path):
    labels = _labels()
    _write_dicom_series(tmp_path / "series", labels, (0.5, 0.7, 3.0), (-10.0, 20.0, 5.0))
    mask = read_mask(tmp_path / "series")
    np.testing.assert_array_equal(mask.labels, labels)
    np.testing.assert_allclose(mask.spacing, [0.5, 0.7, 3.0], atol=1e-5)
    np.testing.assert_allclose(mask.affine[:3, 3], [-10.0, 20.0, 5.0], atol=1e-5)


def test_reference_files_read_with_documented_geometry():
    prostate = read_mask(PROSTATE)
    assert prostate.shape == (82, 67, 13)
    np.testing.assert_allclose(np.diag(prostate.affine)[:3], [-0.5, -0.5, 3.0], atol=1e-6)
    assert sorted(np.unique(prostate.labels).tolist()) == [0, 1, 7, 8, 9]
    assert int(np.count_nonzero(prostate.labels == 8)) == 2997
    ibsi = read_mask(IBSI)
    # NIfTI diag(-2, -2, 2) in RAS is diag(2, 2, 2) in LPS.
    np.testing.assert_allclose(ibsi.affine[:3, :3], np.diag([2.0, 2.0, 2.0]))
    assert int(np.count_nonzero(ibsi.labels)) == 74


# --- bad input ---------------------------------------------------------------


def test_missing_file(tmp_path):
    path = tmp_path / "nope.nii.gz"
    with pytest.raises(MaskFileError, match=r"nope\.nii\.gz.*no such file"):
        read_mask(path)


def test_unreadable_file(tmp_path, monkeypatch):
    path = tmp_path / "locked.nrrd"
    sitk.WriteImage(_sitk_image(_labels(), LPS_AFFINE), str(path))
    # chmod does not stop root (CI containers): make the access check fail instead.
    monkeypatch.setattr("lesioncurv.read.io.os.access", lambda *args, **kwargs: False)
    with pytest.raises(MaskFileError, match=r"locked\.nrrd.*permission denied"):
        read_mask(path)


def test_corrupt_nifti(tmp_path):
    path = tmp_path / "bad.nii.gz"
    path.write_bytes(gzip.compress(b"this is not a nifti header" * 3))
    with pytest.raises(MaskFileError, match=r"bad\.nii\.gz"):
        read_mask(path)


def test_truncated_nifti_data(tmp_path):
    good = tmp_path / "good.nii"
    nib.save(nib.Nifti1Image(np.ones((20, 20, 20), np.int16), np.eye(4)), str(good))
    path = tmp_path / "truncated.nii"
    path.write_bytes(good.read_bytes()[:1000])
    with pytest.raises(MaskFileError, match=r"truncated\.nii"):
        read_mask(path)


def test_corrupt_nrrd(tmp_path):
    path = tmp_path / "bad.nrrd"
    path.write_bytes(b"NRRD0004\ntype: what\n\ngarbage")
    with pytest.raises(MaskFileError, match=r"bad\.nrrd"):
        read_mask(path)


def test_unknown_format(tmp_path):
    path = tmp_path / "mask.txt"
    path.write_text("1 2 3")
    with pytest.raises(MaskFileError, match=r"mask\.txt"):
        read_mask(path)


def test_folder_without_dicom(tmp_path):
    with pytest.raises(MaskFileError, match="no DICOM"):
        read_mask(tmp_path)


def test_unsupported_object():
    with pytest.raises(MaskFileError, match="list"):
        read_mask([1, 2, 3])


def test_two_dimensional_image(tmp_path):
    path = tmp_path / "flat.nrrd"
    sitk.WriteImage(sitk.GetImageFromArray(np.ones((4, 5), np.uint8)), str(path))
    with pytest.raises(MaskDimensionError, match=r"flat\.nrrd.*2-D"):
        read_mask(path)
    with pytest.raises(MaskDimensionError, match="2-D"):
        read_mask(np.ones((4, 5)), spacing=(1, 1, 1))


def test_four_dimensional_image(tmp_path):
    path = tmp_path / "series.nii.gz"
    nib.save(nib.Nifti1Image(np.ones((3, 3, 3, 2), np.int16), np.eye(4)), str(path))
    with pytest.raises(MaskDimensionError, match=r"series\.nii\.gz.*4-D"):
        read_mask(path)


def test_vector_image_is_not_a_mask():
    image = sitk.Image([3, 3, 3], sitk.sitkVectorUInt8, 3)
    with pytest.raises(MaskDimensionError, match="vector"):
        read_mask(image)


@pytest.mark.parametrize(
    ("values", "pattern"),
    [(0.5, "non-integer"), (np.nan, "NaN"), (-1.0, "negative")],
)
def test_non_integer_mask_values(tmp_path, values, pattern):
    labels = np.zeros((3, 3, 3), np.float32)
    labels[1, 1, 1] = values
    path = tmp_path / "prob.nii.gz"
    nib.save(nib.Nifti1Image(labels, np.eye(4)), str(path))
    with pytest.raises(MaskValueError, match=rf"prob\.nii\.gz.*{pattern}"):
        read_mask(path)


@pytest.mark.parametrize(
    ("spacing", "pattern"),
    [((1.0, np.nan, 1.0), "finite"), ((1.0, 0.0, 1.0), "positive"), ((1, 1, -2), "positive")],
)
def test_bad_spacing(spacing, pattern):
    with pytest.raises(MaskGeometryError, match=pattern):
        read_mask(np.ones((2, 2, 2), np.uint8), spacing=spacing)


def test_bad_spacing_in_files(tmp_path):
    path = tmp_path / "zero.nii.gz"
    image = nib.Nifti1Image(np.ones((2, 2, 2), np.uint8), None)
    image.header.set_sform(np.diag([1.0, 0.0, 1.0, 1.0]), code=1)
    image.header.set_qform(None, code=0)
    nib.save(image, str(path))
    with pytest.raises(MaskGeometryError, match=r"zero\.nii\.gz.*zero"):
        read_mask(path)
    header = (
        b"NRRD0004\ntype: uint8\ndimension: 3\nspace: left-posterior-superior\nsizes: 2 2 2\n"
        b"space directions: (1,0,0) (0,0,0) (0,0,1)\nkinds: domain domain domain\n"
        b"encoding: raw\nspace origin: (0,0,0)\n\n"
    )
    path = tmp_path / "zero.nrrd"
    path.write_bytes(header + bytes(8))
    with pytest.raises(MaskGeometryError, match=r"zero\.nrrd.*spacing"):
        read_mask(path)


def test_singular_and_malformed_affine():
    singular = np.eye(4)
    singular[:3, 2] = [1.0, 1.0, 0.0]
    singular[:3, 1] = [1.0, 1.0, 0.0]
    with pytest.raises(MaskGeometryError, match="singular"):
        read_mask(np.ones((2, 2, 2), np.uint8), affine=singular)
    with pytest.raises(MaskGeometryError, match="non-finite"):
        read_mask(np.ones((2, 2, 2), np.uint8), affine=np.full((4, 4), np.nan))
    with pytest.raises(MaskGeometryError, match="4x4"):
        read_mask(np.ones((2, 2, 2), np.uint8), affine=np.eye(3))
    with pytest.raises(MaskGeometryError, match="numpy array"):
        read_mask(np.ones((2, 2, 2), np.uint8))
    with pytest.raises(MaskGeometryError, match="disagrees"):
        read_mask(np.ones((2, 2, 2), np.uint8), affine=np.eye(4), spacing=(2, 2, 2))


def test_absent_or_empty_label_raises_label_error():
    labels = np.zeros((4, 4, 4), np.uint8)
    with pytest.raises(LabelError, match="empty"):
        surface_from_mask(read_mask(labels, spacing=(1, 1, 1)))
    labels[1, 1, 1] = 3
    with pytest.raises(LabelError, match=r"label 5 is absent.*labels present: 3"):
        surface_from_mask(read_mask(labels, spacing=(1, 1, 1)), label=5)
    with pytest.raises(LabelError, match=r"prostate.*label 2 is absent"):
        surface_from_mask(PROSTATE, label=2)


# --- image/mask geometry --------------------------------------------------------


def test_check_same_geometry(tmp_path):
    image = tmp_path / "image.nrrd"
    intensity = sitk.Cast(_sitk_image(_labels(), LPS_AFFINE), sitk.sitkFloat32) * 0.37
    sitk.WriteImage(intensity, str(image))
    mask_path = tmp_path / "mask.nrrd"
    sitk.WriteImage(_sitk_image(_labels(), LPS_AFFINE), str(mask_path))
    check_same_geometry(image, mask_path)  # a float image is fine: only its header is read
    check_same_geometry(
        DATA / "pyradiomics" / "breast1_image.nrrd", DATA / "pyradiomics" / "breast1_label.nrrd"
    )
    shifted = LPS_AFFINE.copy()
    shifted[0, 3] += 0.5
    with pytest.raises(MaskGeometryError, match=r"image\.nrrd.*differs.*apart"):
        check_same_geometry(image, read_mask(_labels(), affine=shifted))
    with pytest.raises(MaskGeometryError, match="grid"):
        check_same_geometry(DATA / "pyradiomics" / "breast1_image.nrrd", PROSTATE)


def _nifti_with_zero_pixdim(path: Path, *, sform_code: int) -> None:
    """Write a NIfTI whose stored pixdim[1] is 0 (nibabel refuses to save one, so patch bytes)."""
    affine = np.diag([2.0, 2.0, 3.0, 1.0])
    image = nib.Nifti1Image(_labels(), affine)
    image.set_qform(affine, code=1)
    image.set_sform(affine, code=sform_code)
    nib.save(image, str(path))
    data = bytearray(path.read_bytes())
    data[80:84] = struct.pack("<f", 0.0)  # pixdim[1]: the header's float32 array starts at byte 76
    path.write_bytes(bytes(data))


def test_nifti_zero_pixdim_without_sform_is_refused(tmp_path, capfd):
    path = tmp_path / "pixdim0.nii"
    _nifti_with_zero_pixdim(path, sform_code=0)
    with pytest.raises(MaskGeometryError, match=r"pixdim0\.nii: NIfTI voxel size pixdim.*0\.0"):
        read_mask(path)
    with pytest.raises(MaskGeometryError, match=r"pixdim0\.nii.*pixdim"):
        check_same_geometry(path, read_mask(_labels(), spacing=(1, 1, 1)))
    assert "pixdim" not in capfd.readouterr().err  # the error says it, with the file name


def test_nifti_zero_pixdim_with_sform_reads_the_sform(tmp_path, capfd):
    path = tmp_path / "pixdim0_sform.nii"
    _nifti_with_zero_pixdim(path, sform_code=2)
    mask = read_mask(path)
    np.testing.assert_allclose(mask.spacing, [2.0, 2.0, 3.0])
    assert capfd.readouterr().err == ""  # nibabel's nameless notice is not printed


@pytest.mark.parametrize("suffix", [".mha", ".nrrd"])
def test_truncated_itk_file_says_truncated(tmp_path, suffix):
    good = tmp_path / f"good{suffix}"
    image = sitk.GetImageFromArray(np.ones((20, 20, 20), np.uint8))
    sitk.WriteImage(image, str(good), False)
    path = tmp_path / f"cut{suffix}"
    path.write_bytes(good.read_bytes()[:-3000])
    with pytest.raises(MaskFileError, match=rf"cut\{suffix}.*truncated or corrupt") as caught:
        read_mask(path)
    assert "No such file" not in str(caught.value)


def test_symbolic_link_loop_and_broken_link(tmp_path):
    (tmp_path / "a.nii.gz").symlink_to(tmp_path / "b.nii.gz")
    (tmp_path / "b.nii.gz").symlink_to(tmp_path / "a.nii.gz")
    with pytest.raises(MaskFileError, match=r"a\.nii\.gz: symbolic link loop"):
        read_mask(tmp_path / "a.nii.gz")
    (tmp_path / "dangling.nrrd").symlink_to(tmp_path / "gone.nrrd")
    with pytest.raises(MaskFileError, match=r"dangling\.nrrd: broken symbolic link.*gone\.nrrd"):
        read_mask(tmp_path / "dangling.nrrd")


@pytest.mark.parametrize("suffix", [".nrrd", ".nii.gz"])
def test_two_dimensional_image_is_called_an_image(tmp_path, suffix):
    path = tmp_path / f"slice{suffix}"
    if suffix == ".nrrd":
        sitk.WriteImage(sitk.GetImageFromArray(np.ones((4, 5), np.float32)), str(path))
    else:
        nib.save(nib.Nifti1Image(np.ones((4, 5), np.float32), np.eye(4)), str(path))
    mask = read_mask(_labels(), spacing=(1, 1, 1))
    with pytest.raises(MaskDimensionError, match=r"slice.*: image must be three-dimensional"):
        check_same_geometry(path, mask)
    with pytest.raises(MaskDimensionError, match=r"slice.*: mask must be three-dimensional"):
        read_mask(path)


def test_geometry_error_says_what_differs_and_tolerance_is_configurable(tmp_path):
    def grid(spacing):
        return read_mask(np.zeros((512, 4, 4), np.uint8), spacing=spacing)

    with pytest.raises(MaskGeometryError, match=r"spacing \(3, 3, 3\) vs \(2\.1, 2\.1, 2\.1\) mm"):
        check_same_geometry(grid((3.0, 3.0, 3.0)), grid((2.1, 2.1, 2.1)))
    slightly = grid((3.0012, 3.0, 3.0))  # 0.04 %: the far corner moves 0.2 voxels
    with pytest.raises(MaskGeometryError, match=r"0\.04 % apart.*geometry_tolerance"):
        check_same_geometry(slightly, grid((3.0, 3.0, 3.0)))
    check_same_geometry(slightly, grid((3.0, 3.0, 3.0)), tolerance=0.25)
    shifted = read_mask(
        _labels(),
        affine=LPS_AFFINE @ np.array([[1, 0, 0, 2.0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
    )
    with pytest.raises(MaskGeometryError, match=r"origin .* mm apart"):
        check_same_geometry(shifted, read_mask(_labels(), affine=LPS_AFFINE))
    with pytest.raises(MaskGeometryError, match="tolerance must be"):
        check_same_geometry(slightly, slightly, tolerance=-1.0)
