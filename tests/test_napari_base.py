"""The napari plugin's Qt-free half, the base install's freedom from Qt, the committed screenshot.

These run without napari: lesioncurv.napari._layers is numpy only. The tests
with a real viewer are in test_napari.py.
"""

from __future__ import annotations

import csv
import importlib.util
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import matplotlib.image
import numpy as np
import pytest

import lesioncurv
from lesioncurv.batch.csvio import format_cell
from lesioncurv.curvature.derived import curvedness, principal_curvatures, shape_index
from lesioncurv.errors import ConfigError, LabelError
from lesioncurv.napari import _layers
from lesioncurv.rows import TIMING_COLUMNS

ROOT = Path(__file__).resolve().parents[1]
PHANTOMS = ROOT / "phantoms" / "data"
SCREENSHOT = ROOT / "docs" / "figures" / "napari_spiculated.png"
QT_MODULES = {"napari", "qtpy", "PyQt5", "PyQt6", "PySide2", "PySide6", "magicgui", "vispy"}


def test_importing_lesioncurv_and_its_napari_helpers_imports_no_qt() -> None:
    code = (
        "import sys, lesioncurv, lesioncurv.rows, lesioncurv.napari, lesioncurv.napari._layers\n"
        "lesioncurv.extract\n"
        f"bad = sorted({{m.split('.')[0] for m in sys.modules}} & {QT_MODULES!r})\n"
        "print(bad)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def test_base_dependencies_hold_no_qt_and_the_manifest_is_registered() -> None:
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    base = " ".join(project["project"]["dependencies"]).lower()
    assert not any(name.lower() in base for name in QT_MODULES | {"npe2", "pyqt"})
    assert project["project"]["entry-points"]["napari.manifest"] == {
        "lesioncurv": "lesioncurv.napari:napari.yaml"
    }
    package_data = project["tool"]["setuptools"]["package-data"]["lesioncurv.napari"]
    assert package_data == ["napari.yaml"]
    assert (ROOT / "lesioncurv" / "napari" / "napari.yaml").is_file()


def screenshot_script() -> Any:
    """Return examples/napari_screenshot.py as a module (it imports napari only when run)."""
    spec = importlib.util.spec_from_file_location(
        "napari_screenshot", ROOT / "examples" / "napari_screenshot.py"
    )
    assert spec is not None and spec.loader is not None
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    return script


def test_committed_screenshot_is_a_real_picture_of_the_right_size() -> None:
    script = screenshot_script()
    image = matplotlib.image.imread(SCREENSHOT)
    width, height = script.WINDOW_SIZE
    assert image.shape[:2] == (height, width) and image.shape[2] in (3, 4)
    rgb = np.rint(image[..., :3] * 255).astype(np.int64)
    packed = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
    assert np.unique(packed).size > 1000  # a shaded, coloured surface, not a blank canvas
    # Red (convex spicule tips) and blue-white (flatter body) both appear in the canvas.
    reddish = (rgb[..., 0] > 150) & (rgb[..., 1] < 80) & (rgb[..., 2] < 80)
    assert reddish.sum() > 200


def same_cells(row: dict, other: dict) -> bool:
    """Return whether two rows hold the same cells (NaN equals NaN; timing columns ignored)."""

    def same(a: object, b: object) -> bool:
        both_nan = isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)
        return both_nan or a == b

    keys = [key for key in row if key not in TIMING_COLUMNS]
    return list(row) == list(other) and all(same(row[key], other[key]) for key in keys)


def _permuted_mask() -> lesioncurv.Mask:
    labels = np.zeros((6, 7, 8), dtype=np.uint8)
    labels[1:4, 2:5, 3:7] = 1
    labels[4, 5, 6] = 3
    affine = np.zeros((4, 4))
    affine[0, 2], affine[1, 0], affine[2, 1], affine[3, 3] = -0.5, 0.8, 2.5, 1.0  # i->P, j->S
    affine[:3, 3] = [10.0, -4.0, 30.0]
    return lesioncurv.read_mask(labels, affine=affine)


def test_layer_orientation_puts_each_world_axis_on_its_nearest_index_axis() -> None:
    mask = _permuted_mask()
    order, layer_affine = _layers.layer_orientation(mask.affine)
    assert order == (2, 0, 1)
    np.testing.assert_array_equal(layer_affine[:3, :3], np.diag([-0.5, 0.8, 2.5]))
    data, _, layer_type = _layers.labels_layer(mask)
    assert layer_type == "labels" and data.shape == (8, 6, 7)
    # The layer's voxel (a, b, c) lies where the mask's voxel of the same label does.
    a, b, c = np.argwhere(data == 3)[0]
    world = layer_affine @ [a, b, c, 1.0]
    np.testing.assert_allclose(world[:3], mask.index_to_world(np.argwhere(mask.labels == 3)[0]))
    assert _layers.WORLD_AXES == ("L", "P", "S")


def test_mask_from_layer_gives_back_the_mask_or_reads_a_plain_layer() -> None:
    mask = _permuted_mask()
    data, kwargs, _ = _layers.labels_layer(mask)
    again = _layers.mask_from_layer(
        data, kwargs["metadata"], world_affine=kwargs["affine"], name="m"
    )
    np.testing.assert_array_equal(again.labels, mask.labels)
    np.testing.assert_array_equal(again.affine, mask.affine)
    assert again.source == mask.source
    plain = _layers.mask_from_layer(data, {}, world_affine=kwargs["affine"], name="painted")
    assert plain.source == "<napari layer painted>" and plain.labels.shape == (8, 6, 7)
    rows = lesioncurv.extract(plain, config={"surfaces": ["raw"]})
    original = lesioncurv.extract(mask, config={"surfaces": ["raw"]})
    assert [row["shape_voxel_volume"] for row in rows] == [
        row["shape_voxel_volume"] for row in original
    ]


def test_present_labels_on_small_and_wide_types() -> None:
    labels = np.array([[[0, 3], [7, 3]]], dtype=np.uint8)
    assert _layers.present_labels(labels) == [3, 7]
    assert _layers.present_labels(labels.astype(np.int32) * 1000) == [3000, 7000]  # counted
    assert _layers.present_labels(labels.astype(np.int64) << 40) == [3 << 40, 7 << 40]  # sorted
    assert _layers.present_labels(np.zeros((0, 2, 2), np.int32)) == []


def test_quantities_per_method_and_their_values() -> None:
    assert _layers.method_quantities("triangular") == [
        "H",
        "G",
        "k1",
        "k2",
        "shape_index",
        "curvedness",
        "H_norm",
    ]
    assert _layers.method_quantities("laplace_beltrami") == [
        "H",
        "k1",
        "k2",
        "shape_index",
        "curvedness",
        "H_norm",
    ]
    assert _layers.method_quantities("vertex") == ["G"]
    with pytest.raises(ConfigError, match="unknown curvature method"):
        _layers.method_quantities("gauss")
    rng = np.random.default_rng(3)
    fields = {
        "H_laplace_beltrami": rng.normal(size=9),
        "G_vertex": rng.normal(size=9),
    }
    k1, k2 = principal_curvatures(fields["H_laplace_beltrami"], fields["G_vertex"])
    values = {
        q: _layers.vertex_values(fields, "laplace_beltrami", q, r_eq=2.0)
        for q in _layers.method_quantities("laplace_beltrami")
    }
    np.testing.assert_array_equal(values["H_norm"], fields["H_laplace_beltrami"] * 2.0)
    np.testing.assert_array_equal(values["shape_index"], shape_index(k1, k2))
    np.testing.assert_array_equal(values["curvedness"], curvedness(k1, k2))
    with pytest.raises(ConfigError, match="has no 'G'"):
        _layers.vertex_values(fields, "laplace_beltrami", "G", r_eq=2.0)


def test_colour_range_is_symmetric_robust_and_rounded() -> None:
    values = np.concatenate([np.linspace(-1.0, 3.7, 97), np.full(3, 50.0)])  # 3% spikes
    area = np.ones_like(values)
    low, high = _layers.colour_range([values], [area], "H_norm")
    assert (low, high) == (-4.0, 4.0)  # the spikes do not set the range; 3.7 rounds to 4
    assert _layers.colour_range([values], [area], "curvedness") == (0.0, 4.0)
    assert _layers.colour_range([values], [area], "shape_index") == (-1.0, 1.0)
    assert _layers.colour_range([np.zeros(4)], [np.ones(4)], "H") == (-1.0, 1.0)
    assert _layers.colour_range([np.full(3, 0.0123)], [np.ones(3)], "H") == (-0.015, 0.015)


def test_lesion_config_picks_a_configured_surface_or_a_mode() -> None:
    config = lesioncurv.load_config({"surfaces": [{"name": "fine", "mode": "sdf"}]})
    choices = _layers.surface_choices(config)
    assert choices[0] == "fine" and "raw" in choices and "sdf" in choices
    assert _layers.lesion_config(config, "fine")["surfaces"][0]["name"] == "fine"
    assert _layers.lesion_config(config, "taubin")["surfaces"][0]["mode"] == "taubin"
    with pytest.raises(ConfigError, match="unknown surface"):
        _layers.lesion_config(config, "smooth")


def test_lesion_results_report_progress_and_rows(tmp_path: Path) -> None:
    mask = lesioncurv.read_mask(PHANTOMS / "two_lesions.nii.gz")
    config = _layers.lesion_config(lesioncurv.load_config(), "raw")
    work = _layers.lesion_results(mask, None, config)
    progress = []
    while True:
        try:
            progress.append(next(work))
        except StopIteration as stop:
            results = stop.value
            break
    assert progress == [(0, 2), (1, 2), (2, 2)]
    rows = lesioncurv.extract(mask, config=config)
    assert [r.label for r in results] == [row["label"] for row in rows]
    for result, row in zip(results, rows, strict=True):
        assert same_cells(result.row, row)
    shown = _layers.key_values(
        results[0].row, surface_name="raw", method="triangular", quantity="H_norm"
    )
    cells = {text: (column, value) for text, column, value in shown}
    assert cells["R_eq (mm)"] == ("shape_r_eq", results[0].row["shape_r_eq"])
    assert cells["H·R_eq p95"][0] == "raw_triangular_H_norm_p95"
    path = _layers.write_rows_csv(tmp_path / "rows.csv", [r.row for r in results])
    with path.open(encoding="utf-8") as handle:
        written = list(csv.reader(handle))
    assert written[0] == list(results[0].row)
    assert written[1] == [format_cell(value) for value in results[0].row.values()]
    with pytest.raises(LabelError, match="no lesion rows"):
        _layers.write_rows_csv(tmp_path / "none.csv", [])
    empty = lesioncurv.read_mask(np.zeros((3, 3, 3), np.uint8), spacing=(1, 1, 1))
    with pytest.raises(LabelError, match="no nonzero label"):
        next(_layers.lesion_results(empty, None, config))
