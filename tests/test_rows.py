"""extract(): rows per lesion, stable columns, IBSI and PyRadiomics agreement, bad input.

describe_lesions(): the surfaces and fields behind each row, each computed once.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from lesioncurv.curvature import curvatures
from lesioncurv.errors import LabelError, MaskFileError, MaskGeometryError
from lesioncurv.read import Mask, read_mask
from lesioncurv.rows import (
    IDENTITY_COLUMNS,
    TIMING_COLUMNS,
    describe_lesions,
    extract,
    row_columns,
)

DATA = Path(__file__).parent / "data"
IBSI_MASK = DATA / "ibsi" / "mask.nii.gz"
PYRADIOMICS = DATA / "pyradiomics"
FAST = {"methods": ["triangular", "vertex"]}


def test_rows_follow_row_columns_exactly():
    rows = extract(IBSI_MASK)
    assert len(rows) == 1
    assert list(rows[0]) == row_columns()
    assert list(row_columns())[: len(IDENTITY_COLUMNS)] == list(IDENTITY_COLUMNS)
    assert rows[0]["status"] == "ok" and rows[0]["error"] == ""


def test_default_header_is_stable():
    """The header is a contract with users' analysis scripts: changing it is deliberate.

    Regenerate with ``python -m lesioncurv.document --write-expected-columns``.
    """
    expected = (DATA / "expected_row_columns.txt").read_text().split()
    assert row_columns() == expected
    assert len(set(expected)) == len(expected)


def test_features_doc_is_up_to_date_and_lists_every_column():
    """Regenerate with: python -m lesioncurv.document."""
    from lesioncurv.document import features_markdown

    committed = (DATA.parent.parent / "docs" / "features.md").read_text(encoding="utf-8")
    assert committed == features_markdown()
    for name in row_columns():
        assert f"`{name}`" in committed, name


def test_ibsi_phantom_reference_values():
    row = extract(IBSI_MASK)[0]
    # IBSI reference manual values and tolerances (tests/data/ibsi/REFERENCE.md).
    reference = {
        "shape_mesh_volume": (556, 4),
        "shape_voxel_volume": (592, 4),
        "shape_surface_area": (388, 3),
        "shape_surface_to_volume_ratio": (0.698, 0.004),
        "shape_compactness_1": (0.0411, 0.0003),
        "shape_compactness_2": (0.599, 0.004),
        "shape_spherical_disproportion": (1.19, 0.01),
        "shape_sphericity": (0.843, 0.005),
        "shape_asphericity": (0.186, 0.001),
        "shape_maximum_3d_diameter": (13.1, 0.1),
        "shape_major_axis_length": (11.4, 0.1),
        "shape_minor_axis_length": (9.31, 0.1),
        "shape_least_axis_length": (8.54, 0.1),
        "shape_elongation": (0.816, 0.01),
        "shape_flatness": (0.749, 0.01),
    }
    for column, (value, tolerance) in reference.items():
        assert abs(row[column] - value) <= tolerance, (column, row[column], value)
    # The phantom has an internal hole: two closed sheets, χ = 2 + 2.
    assert row["shape_euler_characteristic"] == 4


def _pyradiomics_reference() -> dict[tuple[str, int], dict[str, str]]:
    with (PYRADIOMICS / "pyradiomics-3.1.0-shape.csv").open() as handle:
        return {(r["case"], int(r["label"])): r for r in csv.DictReader(handle)}


@pytest.mark.parametrize(
    ("case", "filename", "label"),
    [
        ("brain1", "brain1_label.nrrd", 1),
        ("breast1", "breast1_label.nrrd", 1),
        ("lung1", "lung1_label.nrrd", 1),
        ("prostate_phantom", "prostate_phantom_subvolume-label.nrrd", 9),
    ],
)
def test_volume_and_area_within_one_percent_of_pyradiomics(case, filename, label):
    """Where PyRadiomics' mesh is closed, volume and area agree to 1 %.

    Prostate labels 1, 7 and 8 are chains of voxels joined at edges and corners:
    PyRadiomics' mesh has holes there (volume −52.8 mm³ for label 1), ours is
    closed, so those are compared in test_prostate_chains_differ_from_pyradiomics.
    """
    reference = _pyradiomics_reference()[(case, label)]
    row = extract(PYRADIOMICS / filename, label=label, config=FAST)[0]
    assert row["shape_mesh_volume"] == pytest.approx(float(reference["MeshVolume"]), rel=0.01)
    assert row["shape_surface_area"] == pytest.approx(float(reference["SurfaceArea"]), rel=0.01)
    assert row["shape_voxel_volume"] == pytest.approx(float(reference["VoxelVolume"]), rel=1e-4)
    assert row["shape_maximum_3d_diameter"] == pytest.approx(
        float(reference["Maximum3DDiameter"]), rel=1e-4
    )


def test_prostate_chains_differ_from_pyradiomics_but_are_positive():
    reference = _pyradiomics_reference()
    rows = extract(PYRADIOMICS / "prostate_phantom_subvolume-label.nrrd", config=FAST)
    assert [r["label"] for r in rows] == [1, 7, 8, 9]
    for row in rows:
        assert row["shape_mesh_volume"] > 0
        # A closed mesh of the voxels: its volume is within half a voxel layer of the count.
        assert 0.3 < row["shape_mesh_volume"] / row["shape_voxel_volume"] <= 1.0
    assert float(reference[("prostate_phantom", 1)]["MeshVolume"]) < 0  # PyRadiomics' own value


def test_relabelling_changes_nothing_but_the_label():
    mask = read_mask(IBSI_MASK)
    relabelled = Mask(np.where(mask.labels > 0, 7, 0), mask.affine, source="relabelled")
    a = extract(mask, config=FAST)[0]
    b = extract(relabelled, config=FAST)[0]
    assert b["label"] == 7
    varying = {"label", "source", "case_id", "diagnostics_mask_sha256", *TIMING_COLUMNS}
    for column in a:
        if column not in varying:
            same = a[column] == b[column]
            assert same or (math.isnan(a[column]) and math.isnan(b[column])), column


def test_label_selection_and_absent_label():
    path = PYRADIOMICS / "prostate_phantom_subvolume-label.nrrd"
    assert [r["label"] for r in extract(path, label=8, config=FAST)] == [8]
    assert [r["label"] for r in extract(path, label=[7, 9], config=FAST)] == [7, 9]
    with pytest.raises(LabelError, match="prostate_phantom_subvolume-label.nrrd"):
        extract(path, label=3, config=FAST)


def _two_blobs() -> Mask:
    labels = np.zeros((12, 12, 12), dtype=np.int16)
    labels[1:4, 1:4, 1:4] = 1
    labels[6:11, 6:11, 6:11] = 1
    return Mask(labels, np.diag([1.0, 1.0, 2.0, 1.0]), source="two-blobs")


def test_split_components_give_one_row_each():
    mask = _two_blobs()
    rows = extract(mask, config={**FAST, "components": "split"})
    assert [r["component"] for r in rows] == [1, 2]
    assert rows[0]["shape_voxel_count"] == 125 and rows[1]["shape_voxel_count"] == 27
    merged = extract(mask, config=FAST)
    assert len(merged) == 1 and merged[0]["shape_voxel_count"] == 152


def test_image_geometry_is_checked():
    mask = PYRADIOMICS / "breast1_label.nrrd"
    rows = extract(mask, image=PYRADIOMICS / "breast1_image.nrrd", config=FAST)
    assert rows[0]["image"].endswith("breast1_image.nrrd")
    with pytest.raises(MaskGeometryError, match="prostate_phantom_subvolume.nrrd"):
        extract(mask, image=PYRADIOMICS / "prostate_phantom_subvolume.nrrd", config=FAST)


def test_missing_file_names_the_file(tmp_path):
    with pytest.raises(MaskFileError, match="nothing.nii.gz"):
        extract(tmp_path / "nothing.nii.gz")


@pytest.mark.parametrize("function", [extract, describe_lesions])
def test_an_unknown_keyword_is_refused_before_any_work(function, tmp_path):
    """extract and describe_lesions share one keyword set (LesionKeywords); a typo is no option."""
    with pytest.raises(
        TypeError, match=f"{function.__name__}\\(\\) got an unexpected keyword argument 'lable'"
    ):
        function(tmp_path / "nothing.nii.gz", lable=1)


def test_multi_surface_rows_carry_each_surface(tmp_path):
    from lesioncurv.surface import SURFACE_MODES

    other = next((mode for mode in SURFACE_MODES if mode != "raw"), "raw")
    config = {
        **FAST,
        "surfaces": [{"name": "fine", "mode": "raw"}, {"name": "smooth", "mode": other}],
    }
    columns = row_columns(config)
    assert "fine_triangular_H_mean" in columns and "smooth_triangular_H_mean" in columns
    row = extract(IBSI_MASK, config=config)[0]
    assert list(row) == columns
    assert row["surfaces"] == f"fine:raw+smooth:{other}"
    assert row["fine_n_faces"] > 0 and row["smooth_n_faces"] > 0


def count_pipeline_calls(monkeypatch: pytest.MonkeyPatch) -> Counter[str]:
    """Return a counter of the meshes made and curvature fields computed from now on."""
    import lesioncurv.lesions as lesions

    calls: Counter[str] = Counter()

    def counted(name):
        original = getattr(lesions, name)

        def wrapper(*args, **kwargs):
            calls[name] += 1
            return original(*args, **kwargs)

        monkeypatch.setattr(lesions, name, wrapper)

    counted("surface_from_mask")
    counted("curvatures")
    return calls


TWO_SURFACES = {
    **FAST,
    "components": "split",
    "normals": "angle",
    "weighting": "paper",
    "surfaces": [{"name": "fine", "mode": "raw"}, {"name": "smooth", "mode": "taubin"}],
}


def _without_timing(row):
    return {column: value for column, value in row.items() if column not in TIMING_COLUMNS}


def test_describe_lesions_holds_the_surfaces_and_fields_of_extracts_rows():
    mask = _two_blobs()
    lesions = describe_lesions(mask, config=TWO_SURFACES)
    rows = extract(mask, config=TWO_SURFACES)
    assert [_without_timing(lesion.row) for lesion in lesions] == list(map(_without_timing, rows))
    assert [(lesion.label, lesion.component) for lesion in lesions] == [(1, 1), (1, 2)]
    for lesion in lesions:
        assert list(lesion.row) == row_columns(TWO_SURFACES)
        assert lesion.surface("fine").surface is lesion.raw  # raw without options: one mesh
        smooth = lesion.surface("smooth")
        assert smooth is lesion.surfaces[1] and smooth.surface.mode == "taubin"
        assert lesion.row["smooth_n_faces"] == len(smooth.surface.faces)
        expected = curvatures(
            smooth.surface.vertices,
            smooth.surface.faces,
            normals="angle",
            weighting="paper",
            normal_iterations=1,
            methods=["triangular", "vertex", "direction"],  # FAST, and directions: true
        )
        assert smooth.fields.keys() == expected.keys()
        for key, values in expected.items():
            assert np.array_equal(smooth.fields[key], values, equal_nan=True), key
    with pytest.raises(KeyError, match="coarse"):
        lesions[0].surface("coarse")
    with pytest.raises(dataclasses.FrozenInstanceError):
        lesions[0].row = {}


def test_each_mesh_and_field_is_computed_once(monkeypatch):
    calls = count_pipeline_calls(monkeypatch)
    lesions = describe_lesions(_two_blobs(), config=TWO_SURFACES)
    # one mask-wide meshing per mode (fine reuses raw; the compact group's spicule
    # surface, sdf, is a third), one field set per lesion and surface
    assert calls == {"surface_from_mask": 3, "curvatures": 2 * 3}
    assert len(lesions) == 2
    extract(_two_blobs(), config=TWO_SURFACES)
    assert calls == {"surface_from_mask": 6, "curvatures": 12}
    # a spicule surface of a configured surface's mode is that surface
    calls.clear()
    describe_lesions(_two_blobs(), config={**TWO_SURFACES, "spicule_surface": "raw"})
    assert calls == {"surface_from_mask": 2, "curvatures": 2 * 2}


def test_a_surface_mode_that_loses_a_lesion_gives_none_and_nan_columns(monkeypatch):
    import lesioncurv.lesions as lesions_module

    original = lesions_module.surface_from_mask

    def loses_the_small_blob(mask, **options):
        found = original(mask, **options)
        return found if options["mode"] == "raw" else [s for s in found if s.component == 1]

    monkeypatch.setattr(lesions_module, "surface_from_mask", loses_the_small_blob)
    small = describe_lesions(_two_blobs(), config=TWO_SURFACES)[1]
    lost = small.surface("smooth")
    assert lost.surface is None and lost.fields == {}
    assert math.isnan(small.row["smooth_n_faces"]) and small.row["fine_n_faces"] > 0
    assert "smooth: the surface mode gave no surface" in small.row["warnings"]


# --- provenance, min_voxels, geometry tolerance (issue #15) ------------------------------


def test_every_row_carries_its_provenance(tmp_path):
    import hashlib
    import json
    from importlib import metadata

    from lesioncurv.config import load_config
    from lesioncurv.diagnostics import DIAGNOSTIC_COLUMNS, config_sha256

    row = extract(IBSI_MASK, config=FAST)[0]
    assert {c.name for c in DIAGNOSTIC_COLUMNS} <= set(row)
    assert row["diagnostics_versions_numpy"] == np.__version__
    assert row["diagnostics_versions_scikit_image"] == metadata.version("scikit-image")
    assert row["diagnostics_mask_sha256"] == hashlib.sha256(IBSI_MASK.read_bytes()).hexdigest()
    assert row["diagnostics_config_sha256"] == config_sha256(load_config(FAST))
    assert row["diagnostics_config_sha256"] != config_sha256(load_config(None))
    surfaces = json.loads(row["diagnostics_surface_options"])
    assert surfaces[0]["mode"] == "sdf_gauss_detail" and "sigma_mm" in surfaces[0]["options"]
    mask = read_mask(IBSI_MASK)
    assert [row[f"diagnostics_mask_size_{a}"] for a in "ijk"] == list(mask.shape)
    assert row["diagnostics_lesion_voxels"] == int(np.count_nonzero(mask.labels))
    index = np.argwhere(mask.labels > 0)
    low, high = index.min(axis=0), index.max(axis=0)
    assert [row[f"diagnostics_bbox_index_min_{a}"] for a in "ijk"] == low.tolist()
    assert [row[f"diagnostics_bbox_index_max_{a}"] for a in "ijk"] == high.tolist()
    world = mask.index_to_world(index)
    np.testing.assert_allclose(
        [row[f"diagnostics_bbox_world_min_{a}"] for a in "xyz"], world.min(axis=0), atol=1e-9
    )
    np.testing.assert_allclose(
        [row[f"diagnostics_bbox_world_max_{a}"] for a in "xyz"], world.max(axis=0), atol=1e-9
    )
    stamp = row["diagnostics_datetime_utc"]
    assert stamp.endswith("Z") and len(stamp) == len("2026-01-01T00:00:00Z")
    # in memory: the digest is of the labels and affine, and follows them
    in_memory = extract(mask, config=FAST)[0]["diagnostics_mask_sha256"]
    shifted = Mask(mask.labels, mask.affine + _shift(1.0))
    assert extract(shifted, config=FAST)[0]["diagnostics_mask_sha256"] != in_memory


def _shift(mm: float) -> np.ndarray:
    offset = np.zeros((4, 4))
    offset[0, 3] = mm
    return offset


def test_bounding_box_of_an_oblique_mirrored_grid():
    labels = np.zeros((12, 10, 8), np.uint8)
    labels[3:7, 2:5, 4:6] = 1
    affine = np.array([[0, -0.8, 0, 5.0], [1.2, 0, 0, -3.0], [0, 0, -2.5, 40.0], [0, 0, 0, 1]])
    row = extract(read_mask(labels, affine=affine), config=FAST)[0]
    assert [row[f"diagnostics_bbox_index_min_{a}"] for a in "ijk"] == [3, 2, 4]
    assert [row[f"diagnostics_bbox_index_max_{a}"] for a in "ijk"] == [6, 4, 5]
    assert row["diagnostics_lesion_voxels"] == 4 * 3 * 2


def test_lesions_under_min_voxels_give_skipped_rows_saying_why():
    labels = np.zeros((20, 20, 20), np.uint8)
    labels[2:12, 2:12, 2:12] = 1
    labels[16:18, 16:18, 16] = 2  # a 4-voxel speck
    mask = read_mask(labels, spacing=(1, 1, 1))
    rows = {row["label"]: row for row in extract(mask, config={**FAST, "min_voxels": 10})}
    assert rows[1]["status"] == "ok"
    speck = rows[2]
    assert speck["status"] == "skipped"
    assert speck["error"] == "LesionTooSmall: 4 voxel(s), fewer than min_voxels = 10"
    assert speck["diagnostics_lesion_voxels"] == 4 and speck["label"] == 2
    assert math.isnan(speck["shape_mesh_volume"]) and math.isnan(speck["shape_sphericity"])
    assert list(speck) == list(rows[1])
    default = {row["label"]: row["status"] for row in extract(mask, config=FAST)}
    assert default == {1: "ok", 2: "ok"}  # min_voxels defaults to 1: nothing is skipped


def test_geometry_tolerance_is_a_configuration_key(tmp_path):
    import SimpleITK as sitk

    mask = read_mask(IBSI_MASK)
    image = sitk.GetImageFromArray(np.zeros(mask.shape[::-1], np.float32))
    spacing = mask.spacing * np.array([1.0004, 1.0, 1.0])
    image.SetSpacing(spacing.tolist())
    image.SetOrigin(mask.affine[:3, 3].tolist())
    image.SetDirection((mask.affine[:3, :3] / mask.spacing).ravel().tolist())
    path = tmp_path / "image.nrrd"
    sitk.WriteImage(image, str(path))
    with pytest.raises(MaskGeometryError, match="spacing .* apart.*geometry_tolerance"):
        extract(mask, image=path, config=FAST)
    assert extract(mask, image=path, config={**FAST, "geometry_tolerance": 0.5})[0]["image"]
