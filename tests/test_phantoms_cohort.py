"""The synthetic lesion cohort: files, determinism, shared bodies, clinical grids, noise."""

from __future__ import annotations

import csv
import json
from dataclasses import replace

import nibabel as nib
import numpy as np
import pytest
from scipy import ndimage

from lesioncurv import read_mask
from phantoms import render_on_grid
from phantoms.cohort import (
    CLASSES,
    CohortConfig,
    _change_end_slices,
    _volume,
    cohort_cases,
    draw_lesion,
    generate_case,
    write_cohort,
    write_sampling_study,
)


@pytest.fixture(scope="module")
def cohort_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cohort")
    write_cohort(folder, n_per_class=2, seed=7)
    return folder


def _rows(folder):
    with (folder / "cases.csv").open() as handle:
        return list(csv.DictReader(handle))


def test_cases_csv_is_pyradiomics_style_with_classes(cohort_dir):
    rows = _rows(cohort_dir)
    assert len(rows) == 2 * len(CLASSES)
    assert list(rows[0])[:6] == ["Image", "Mask", "Label", "class", "class_index", "case_id"]
    assert [r["class"] for r in rows] == [c for c in CLASSES for _ in range(2)]
    assert len({r["case_id"] for r in rows}) == len(rows)
    for row in rows:
        assert row["Label"] == "1"
        assert int(row["class_index"]) == CLASSES.index(row["class"])
        mask = read_mask(cohort_dir / row["Mask"])
        image = nib.load(str(cohort_dir / row["Image"]))
        assert image.shape == mask.shape
        np.testing.assert_allclose(np.diag([-1, -1, 1, 1]) @ image.affine, mask.affine, atol=1e-5)
        assert np.issubdtype(image.get_data_dtype(), np.integer)
        assert int(row["voxels"]) == int((mask.labels == 1).sum()) > 0
        params = json.loads((cohort_dir / "params" / f"{row['case_id']}.json").read_text())
        assert params["n_spicules"] == int(row["n_spicules"])
        assert len(params["spicule_directions"]) == params["n_spicules"]
    config = json.loads((cohort_dir / "cohort.json").read_text())
    assert config["seed"] == 7 and config["classes"] == list(CLASSES)


def test_cohort_is_deterministic_and_seeded(cohort_dir, tmp_path):
    write_cohort(tmp_path / "again", n_per_class=2, classes=("spiculated",), seed=7, images=False)
    again = _rows(tmp_path / "again")
    first = [r for r in _rows(cohort_dir) if r["class"] == "spiculated"]
    for new, old in zip(again, first, strict=True):
        assert {k: v for k, v in new.items() if k not in ("Image", "class_index")} == {
            k: v for k, v in old.items() if k not in ("Image", "class_index")
        }
        a = read_mask(tmp_path / "again" / new["Mask"])
        b = read_mask(cohort_dir / old["Mask"])
        np.testing.assert_array_equal(a.labels, b.labels)
        np.testing.assert_array_equal(a.affine, b.affine)
    other = generate_case("smooth", 0, seed=8)
    same = generate_case("smooth", 0, seed=7)
    assert other.params["radius_mm"] != same.params["radius_mm"]
    saved = json.loads((cohort_dir / "params" / "smooth_000.json").read_text())
    assert {key: saved[key] for key in same.params} == same.params


def test_a_case_does_not_depend_on_the_rest_of_the_cohort(cohort_dir):
    case = generate_case("spiculated", 1, seed=7)
    np.testing.assert_array_equal(
        case.mask.labels, read_mask(cohort_dir / "masks" / "spiculated_001_mask.nii.gz").labels
    )
    only_spiculated = list(cohort_cases(n_per_class=2, classes=("spiculated",), seed=7))
    np.testing.assert_array_equal(only_spiculated[1].mask.labels, case.mask.labels)


def test_grids_are_clinical_and_masks_are_single_cropped_lesions(cohort_dir):
    for row in _rows(cohort_dir):
        mask = read_mask(cohort_dir / row["Mask"])
        spacing = mask.spacing
        assert spacing[0] == pytest.approx(spacing[1])
        assert 0.45 <= spacing[0] <= 0.8
        assert 2.0 <= spacing[2] <= 5.0
        inside = mask.labels > 0
        assert ndimage.label(inside, structure=np.ones((3, 3, 3)))[1] == 1
        assert not inside[[0, -1]].any() and not inside[:, [0, -1]].any()
        assert not inside[:, :, [0, -1]].any()
        # Cropped: the empty border is the margin (3 voxels) plus a few mm of
        # box slack (jitter, fillets, analytic boxes), not tens of mm.
        for axis in range(3):
            occupied = np.flatnonzero(inside.any(axis=tuple(a for a in range(3) if a != axis)))
            limit = 5 + np.ceil(6.0 / spacing[axis])
            assert occupied[0] <= limit
            assert mask.shape[axis] - 1 - occupied[-1] <= limit


def test_bodies_share_one_volume_distribution_and_spicules_add_little():
    for number in range(3):
        for case_class in CLASSES:
            lesion, params, _ = draw_lesion(case_class, np.random.default_rng([3, number]))
            target = 4 / 3 * np.pi * params["radius_mm"] ** 3
            core = lesion.parts[0] if params["n_spicules"] else lesion
            # The non-spicule part is scaled to the drawn volume ...
            assert _volume(core, radius=params["radius_mm"]) == pytest.approx(target, rel=0.03)
            # ... the same draw gives the same body size in every class ...
            assert (
                params["radius_mm"]
                == draw_lesion("smooth", np.random.default_rng([3, number]))[1]["radius_mm"]
            )
            # ... and spicules add only a few per cent.
            if params["n_spicules"]:
                total = _volume(lesion, radius=params["radius_mm"])
                assert 1.0 < total / target < 1.15


def test_segmentation_noise_moves_the_boundary_by_about_a_voxel():
    case = generate_case("smooth", 0, seed=11)
    clean = render_on_grid(case.shape, affine=case.mask.affine, grid_shape=case.mask.shape)
    # The grid puts the lesion centre at the drawn sub-voxel offset.
    centre_index = np.linalg.solve(case.mask.affine[:3, :3], -case.mask.affine[:3, 3])
    offset = [case.params[f"offset_{a}"] for a in "ijk"]
    np.testing.assert_allclose(centre_index - np.round(centre_index - offset), offset, atol=1e-9)
    noisy, ideal = case.mask.labels > 0, clean.labels > 0
    # Ignore the end slices, which the slice noise may change wholesale.
    occupied = np.flatnonzero(ideal.any(axis=(0, 1)))
    middle = slice(occupied[0] + 1, occupied[-1])
    changed = (noisy ^ ideal)[:, :, middle].sum()
    boundary = (ideal ^ ndimage.binary_erosion(ideal))[:, :, middle].sum()
    assert 0.1 * boundary < changed < 2.0 * boundary
    assert case.params["jitter_rms_mm"] == pytest.approx(
        case.params["jitter_rms_mm"] / case.params["spacing_x_mm"] * case.mask.spacing[0]
    )
    assert 0.3 <= case.params["jitter_rms_mm"] / case.params["spacing_x_mm"] <= 0.6


def test_end_slices_are_removed_or_added():
    block = np.zeros((9, 9, 12), dtype=bool)
    block[2:7, 2:7, 3:9] = True
    removed, applied = _change_end_slices(block, (-1, -1))
    assert applied == (-1, -1)
    assert np.flatnonzero(removed.any(axis=(0, 1))).tolist() == [4, 5, 6, 7]
    added, applied = _change_end_slices(block, (1, 0))
    assert applied == (1, 0)
    assert added[:, :, 2].sum() == 9  # the end contour, eroded by one voxel
    np.testing.assert_array_equal(added[:, :, 3:], block[:, :, 3:])


def test_config_controls_the_draws_and_bad_classes_fail():
    config = replace(CohortConfig(), spicules=(2, 2), slice_spacing=(3.0, 3.0))
    case = generate_case("spiculated", 0, seed=1, config=config)
    assert case.params["n_spicules"] == 2
    assert case.mask.spacing[2] == pytest.approx(3.0)
    with pytest.raises(ValueError, match="unknown lesion class"):
        generate_case("round", 0)
    with pytest.raises(ValueError, match="unknown lesion class"):
        next(cohort_cases(n_per_class=1, classes=("smooth", "round")))


def test_sampling_study_renders_one_noise_free_lesion_at_every_sampling(tmp_path):
    spacings = ((0.6, 0.6, 0.6), (0.5, 0.5, 3.0))
    path = write_sampling_study(
        tmp_path,
        n_per_class=1,
        classes=("spiculated",),
        seed=5,
        spacings=spacings,
        n_orientations=2,
        images=False,
    )
    rows = _rows(tmp_path)
    assert path == tmp_path / "cases.csv"
    assert [(r["sampling_index"], r["orientation_index"]) for r in rows] == [
        ("0", "0"),
        ("1", "0"),
        ("0", "1"),
        ("1", "1"),
    ]
    assert {r["lesion_id"] for r in rows} == {"spiculated_000"}
    # The lesion is cohort case 0's (same draws), without segmentation noise.
    cohort_case = generate_case("spiculated", 0, seed=5)
    assert float(rows[0]["radius_mm"]) == cohort_case.params["radius_mm"]
    assert int(rows[0]["n_spicules"]) == cohort_case.params["n_spicules"]
    volumes = []
    for row in rows:
        mask = read_mask(tmp_path / row["Mask"])
        np.testing.assert_allclose(mask.spacing, spacings[int(row["sampling_index"])], atol=1e-6)
        volumes.append((mask.labels > 0).sum() * mask.voxel_volume)
    # Same analytic lesion: sampled volumes agree to a few per cent.
    assert max(volumes) / min(volumes) < 1.12


def test_independent_variant_draws_other_distributions_and_thresholds(tmp_path):
    from phantoms.cohort import COHORT_VARIANTS, NOISE_MODELS

    independent = COHORT_VARIANTS["independent"]
    assert COHORT_VARIANTS["default"] == CohortConfig()
    assert independent.noise_model == "threshold" and independent.noise_model in NOISE_MODELS
    # every margin distribution differs from the default's
    for name in ("spicules", "spicule_length", "spicule_width", "lobules", "lobule_radius_rel"):
        assert getattr(independent, name) != getattr(CohortConfig(), name), name
    case = generate_case("spiculated", 1, seed=3, config=independent)
    assert 2 <= case.params["n_spicules"] <= 7
    assert 0.4 <= case.params["threshold_level"] <= 0.6
    assert "jitter_rms_mm" not in case.params
    inside = case.mask.labels > 0
    assert inside.any() and not inside[0].any() and not inside[:, :, -1].any()
    _, count = ndimage.label(inside, structure=np.ones((3, 3, 3)))
    assert count == 1
    again = generate_case("spiculated", 1, seed=3, config=independent)
    np.testing.assert_array_equal(again.mask.labels, case.mask.labels)
    with pytest.raises(ValueError, match="noise_model"):
        generate_case("smooth", 0, config=replace(independent, noise_model="blur"))
