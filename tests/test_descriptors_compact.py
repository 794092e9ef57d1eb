"""The compact descriptor group (compact_*) and the descriptor_set: compact preset."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import lesioncurv
from lesioncurv.config import load_config
from lesioncurv.descriptors.compact import (
    COMPACT_CURVATURE,
    COMPACT_PREFIX,
    COMPACT_SPICULES,
    COMPACT_THIN_PARTS,
    compact_columns,
    compact_descriptors,
)
from lesioncurv.errors import ConfigError
from lesioncurv.rows import DIAGNOSTICS_COLUMNS, IDENTITY_COLUMNS, TIMING_COLUMNS

DATA = Path(__file__).resolve().parents[1] / "phantoms" / "data"
SPHERE = DATA / "sphere_r10_aniso.nii.gz"
SPICULATED = DATA / "spiculated_aniso.nii.gz"


@pytest.fixture(scope="module")
def rows() -> dict[str, dict]:
    return {
        "sphere": lesioncurv.extract(SPHERE)[0],
        "spiculated": lesioncurv.extract(SPICULATED)[0],
        "sphere_compact": lesioncurv.extract(SPHERE, config={"descriptor_set": "compact"})[0],
    }


def test_compact_columns_are_a_few_dozen_named_group():
    names = [column.name for column in compact_columns()]
    assert 20 <= len(names) <= 40 and len(set(names)) == len(names)
    assert all(name.startswith(COMPACT_PREFIX) for name in names)
    assert names == [f"{COMPACT_PREFIX}{n}" for n, _ in COMPACT_CURVATURE] + [
        f"{COMPACT_PREFIX}{n}" for n in COMPACT_SPICULES
    ] + [f"{COMPACT_PREFIX}{n}" for n in COMPACT_THIN_PARTS]
    # size-normalised: every column is dimensionless
    assert {column.unit for column in compact_columns()} == {"1"}
    default = lesioncurv.row_columns()
    assert [c for c in default if c.startswith(COMPACT_PREFIX)] == names


def test_compact_preset_row_is_shape_and_compact_only(rows):
    columns = lesioncurv.row_columns({"descriptor_set": "compact"})
    fixed = [*IDENTITY_COLUMNS, *TIMING_COLUMNS, *DIAGNOSTICS_COLUMNS]
    assert columns[: len(fixed)] == fixed
    rest = columns[len(fixed) :]
    assert all(c.startswith(("shape_", COMPACT_PREFIX)) for c in rest)
    assert len(columns) < 120 < len(lesioncurv.row_columns())
    assert list(rows["sphere_compact"]) == columns
    assert rows["sphere_compact"]["status"] == "ok" and rows["sphere_compact"]["warnings"] == ""
    with pytest.raises(ConfigError, match="descriptor_set"):
        load_config({"descriptor_set": "tiny"})


def test_compact_values_equal_the_full_groups_and_the_preset(rows):
    full, compact = rows["sphere"], rows["sphere_compact"]
    for name, source in COMPACT_CURVATURE:
        assert full[f"{COMPACT_PREFIX}{name}"] == full[f"sdf_gauss_detail_triangular_{source}"]
    for column in compact:
        if column.startswith((COMPACT_PREFIX, "shape_")):
            assert compact[column] == full[column] or (
                math.isnan(compact[column]) and math.isnan(full[column])
            ), column


def test_spiculated_phantom_has_spicules_and_the_sphere_none(rows):
    sphere, spiculated = rows["sphere"], rows["spiculated"]
    assert all(np.isfinite(v) for k, v in sphere.items() if k.startswith(COMPACT_PREFIX))
    assert sphere["compact_spicule_count"] == 0 and sphere["compact_protrusion_fraction"] == 0
    assert spiculated["compact_spicule_count"] >= 3
    assert spiculated["compact_spicule_height_mean_norm"] > 0.05
    assert spiculated["compact_roughness"] > sphere["compact_roughness"]
    # the phantom has 10 needles; at 0.48 × 0.48 × 2.75 mm a few merge or fade
    assert sphere["compact_thin_part_count"] == 0
    assert 6 <= spiculated["compact_thin_part_count"] <= 10
    assert spiculated["compact_thin_part_length_mean_norm"] > 0.3
    assert spiculated["compact_H_norm_sd"] > sphere["compact_H_norm_sd"]


def test_spicule_surface_reuses_a_configured_surface_of_its_mode():
    config = {"surfaces": ["sdf"], "spicule_surface": "sdf"}
    result = lesioncurv.describe_lesions(SPHERE, config=config)[0]
    assert result.spicules is not None and result.spicules.mode == "sdf"
    assert result.spicules.surface is result.surfaces[0].surface
    raw = lesioncurv.describe_lesions(SPHERE, config={"spicule_surface": "raw"})[0]
    assert raw.spicules is not None and raw.spicules.surface is raw.raw


def test_missing_surfaces_give_nan_blocks():
    nothing = compact_descriptors(None, None, r_eq=5.0)
    assert list(nothing) == [column.name for column in compact_columns()]
    assert all(math.isnan(value) for value in nothing.values())
