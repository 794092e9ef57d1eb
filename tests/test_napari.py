"""The napari plugin in a real viewer: reader, widget (in its worker thread), writer, view, picture.

Needs the ``napari-test`` extra (napari, a Qt binding, pytest-qt, pytest-xvfb)
and a screen: pytest-xvfb starts a virtual one where Xvfb is installed. The
tests skip without them, except where LESIONCURV_NAPARI_TESTS=required (CI),
where a missing piece is an error.
"""

from __future__ import annotations

import csv
import importlib
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

REQUIRED = os.environ.get("LESIONCURV_NAPARI_TESTS") == "required"


def _need(module: str) -> Any:
    return importlib.import_module(module) if REQUIRED else pytest.importorskip(module)


napari = _need("napari")
_need("pytestqt")
if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    if REQUIRED:
        raise RuntimeError("napari tests are required but there is no screen (install xvfb)")
    pytest.skip("no screen: install xvfb (pytest-xvfb then starts one)", allow_module_level=True)

from test_napari_base import screenshot_script  # noqa: E402

import lesioncurv  # noqa: E402
import lesioncurv.napari  # noqa: E402
from lesioncurv.batch.csvio import format_cell  # noqa: E402
from lesioncurv.napari._reader import get_reader, read_layers  # noqa: E402
from lesioncurv.napari._widget import LesionCurvatureWidget  # noqa: E402
from lesioncurv.napari._writer import write_surface  # noqa: E402
from lesioncurv.rows import TIMING_COLUMNS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SPICULATED = ROOT / "phantoms" / "data" / "spiculated_aniso.nii.gz"
TWO_LESIONS = ROOT / "phantoms" / "data" / "two_lesions.nii.gz"
WORKER_TIMEOUT_MS = 300_000  # first numba compilation included


def _read_vtk(path: Path) -> Any:
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    reader = vtk.vtkXMLPolyDataReader() if path.suffix == ".vtp" else vtk.vtkPolyDataReader()
    reader.SetFileName(str(path))
    if path.suffix == ".vtk":
        reader.ReadAllFieldsOn()
    reader.Update()
    polydata = reader.GetOutput()
    points = vtk_to_numpy(polydata.GetPoints().GetData())
    fields = polydata.GetPointData()
    arrays = {
        fields.GetArrayName(i): vtk_to_numpy(fields.GetArray(i))
        for i in range(fields.GetNumberOfArrays())
    }
    cells = vtk_to_numpy(polydata.GetPolys().GetConnectivityArray()).reshape(-1, 3)
    return points, cells, arrays


def _open_with_widget(viewer: Any, path: Path, **choices: Any) -> LesionCurvatureWidget:
    """Open a mask through the plugin's reader and dock the widget with these choices."""
    [labels] = viewer.open(str(path), plugin="lesioncurv")
    widget = LesionCurvatureWidget(viewer)
    viewer.window.add_dock_widget(widget, name="Lesion curvature")
    widget.choose(layer=labels, **choices)
    return widget


def _compute(qtbot: Any, widget: LesionCurvatureWidget) -> None:
    """Run the widget's computation in its worker thread and wait until it is shown."""
    widget.computed = None
    worker = widget.compute()
    qtbot.waitUntil(lambda: widget.computed is not None, timeout=WORKER_TIMEOUT_MS)
    qtbot.waitUntil(lambda: not worker.is_running, timeout=WORKER_TIMEOUT_MS)


def test_npe2_validate_passes() -> None:
    npe2 = Path(sys.executable).with_name("npe2")
    command = [str(npe2)] if npe2.exists() else [sys.executable, "-m", "npe2"]
    result = subprocess.run(
        [*command, "validate", "lesioncurv", "--imports"], capture_output=True, text=True
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "valid" in result.stdout


def test_reader_claims_volumes_and_opens_a_mask_as_labels_in_world_lps(tmp_path: Path) -> None:
    assert get_reader(str(SPICULATED)) is read_layers
    assert get_reader(str(tmp_path / "notes.txt")) is None
    assert get_reader(str(tmp_path)) is None  # a folder without a DICOM series
    mask = lesioncurv.read_mask(SPICULATED)
    [(data, kwargs, layer_type)] = read_layers(str(SPICULATED))
    assert layer_type == "labels" and kwargs["name"] == "spiculated_aniso"
    # The phantom's grid runs along L, P, S: the data is the mask itself, the affine its own.
    np.testing.assert_array_equal(data, mask.labels)
    np.testing.assert_array_equal(kwargs["affine"], mask.affine)


def test_reader_opens_a_non_mask_volume_as_an_image(tmp_path: Path) -> None:
    nib = pytest.importorskip("nibabel")
    mask = lesioncurv.read_mask(SPICULATED)
    intensity = np.where(mask.labels > 0, 900.0, -700.0) + np.linspace(
        0, 1, mask.labels.size
    ).reshape(mask.shape)
    ras = np.diag([-1.0, -1.0, 1.0, 1.0]) @ mask.affine
    path = tmp_path / "ct.nii.gz"
    nib.save(nib.Nifti1Image(intensity.astype(np.float32), ras), str(path))
    [(data, kwargs, layer_type)] = read_layers([str(path)])
    assert layer_type == "image" and kwargs["name"] == "ct"
    np.testing.assert_allclose(data, intensity.astype(np.float32))
    np.testing.assert_allclose(kwargs["affine"], mask.affine)


def test_viewer_opens_the_phantom_through_the_plugin(make_napari_viewer: Any) -> None:
    viewer = make_napari_viewer()
    [layer] = viewer.open(str(SPICULATED), plugin="lesioncurv")
    mask = lesioncurv.read_mask(SPICULATED)
    assert isinstance(layer, napari.layers.Labels)
    np.testing.assert_allclose(layer.affine.affine_matrix, mask.affine)
    # The world extent of the layer is the mask's grid in LPS mm.
    corners = mask.index_to_world(np.array([[0, 0, 0], np.array(mask.shape) - 1]))
    extent = layer.extent.world
    np.testing.assert_allclose(np.sort(extent, axis=0), np.sort(corners, axis=0), atol=1e-9)


def test_widget_shows_the_surface_of_surface_from_mask_with_its_curvatures(
    make_napari_viewer: Any, qtbot: Any, tmp_path: Path
) -> None:
    viewer = make_napari_viewer()
    widget = _open_with_widget(
        viewer, SPICULATED, label=1, surface="sdf_gauss_detail", method="triangular", quantity="H"
    )
    _compute(qtbot, widget)

    surface_layer = viewer.layers[-1]
    assert isinstance(surface_layer, napari.layers.Surface)
    vertices, faces, values = surface_layer.data
    mask = lesioncurv.read_mask(SPICULATED)
    [expected] = lesioncurv.surface_from_mask(mask, label=1, mode="sdf_gauss_detail")
    np.testing.assert_array_equal(vertices, expected.vertices)  # world LPS mm, same bits
    np.testing.assert_array_equal(faces, expected.faces)
    np.testing.assert_array_equal(surface_layer.affine.affine_matrix, np.eye(4))
    fields = lesioncurv.curvatures(expected.vertices, expected.faces)
    np.testing.assert_array_equal(values, fields["H_triangular"])
    lo, hi = surface_layer.contrast_limits
    assert lo == -hi and hi > 0

    # The table holds the row's own cells, and the row is extract's of the mask read (the
    # widget describes the layer's labels in memory, so the mask digest is of the array).
    [row] = lesioncurv.extract(lesioncurv.read_mask(SPICULATED))
    assert widget.computed is not None
    shown_row = widget.computed.results[0].row
    assert list(shown_row) == list(row)
    assert all(
        format_cell(shown_row[key]) == format_cell(row[key])
        for key in row
        if key not in TIMING_COLUMNS
    )
    cells = widget.table_cells()
    assert cells["R_eq (mm)"] == [row["shape_r_eq"]]
    assert cells["H (1/mm) p95"] == [row["sdf_gauss_detail_triangular_H_p95"]]

    # H·R_eq is H times the row's R_eq.
    widget.choose(quantity="H_norm")
    _compute(qtbot, widget)
    normalised = viewer.layers[-1]
    assert normalised.name.endswith("H·R_eq (triangular)")
    np.testing.assert_array_equal(normalised.data[2], fields["H_triangular"] * row["shape_r_eq"])

    # Saving: the row as CSV, the mesh with the shown quantity and every field.
    [csv_path] = widget.save_row(tmp_path / "row.csv")
    with csv_path.open(encoding="utf-8") as handle:
        header, cells_written = list(csv.reader(handle))
    assert header == list(row)
    assert cells_written[header.index("shape_r_eq")] == format_cell(row["shape_r_eq"])
    for suffix in (".vtk", ".vtp"):
        [mesh_path] = widget.save_mesh(tmp_path / f"lesion{suffix}")
        points, cells_read, arrays = _read_vtk(mesh_path)
        np.testing.assert_array_equal(points, expected.vertices)
        np.testing.assert_array_equal(cells_read, expected.faces)
        np.testing.assert_array_equal(arrays["H_triangular"], fields["H_triangular"])
        np.testing.assert_array_equal(arrays["H_norm_triangular"], normalised.data[2])


def test_widget_describes_all_labels_and_saves_a_mesh_per_lesion(
    make_napari_viewer: Any, qtbot: Any, tmp_path: Path
) -> None:
    viewer = make_napari_viewer()
    widget = _open_with_widget(
        viewer, TWO_LESIONS, label=None, surface="raw", method="vertex", quantity="G"
    )
    widget._run_button.native.click()  # as a person would: the button starts the worker
    qtbot.waitUntil(lambda: widget.computed is not None, timeout=WORKER_TIMEOUT_MS)
    qtbot.waitUntil(lambda: widget._run_button.enabled, timeout=WORKER_TIMEOUT_MS)
    surfaces = [layer for layer in viewer.layers if isinstance(layer, napari.layers.Surface)]
    assert len(surfaces) == 2
    assert surfaces[0].contrast_limits == surfaces[1].contrast_limits  # one shared range
    rows = lesioncurv.extract(TWO_LESIONS, config={"surfaces": ["raw"]})
    assert widget.table_cells()["volume (mm³)"] == [row["shape_mesh_volume"] for row in rows]
    written = widget.save_mesh(tmp_path / "lesions.vtk")
    assert [path.name for path in written] == ["lesions_label1.vtk", "lesions_label2.vtk"]


def test_widget_reports_a_failed_computation(make_napari_viewer: Any, qtbot: Any) -> None:
    viewer = make_napari_viewer()
    empty = viewer.add_labels(np.zeros((5, 6, 7), dtype=np.uint8), name="empty")
    widget = LesionCurvatureWidget(viewer)
    widget.choose(layer=empty)
    widget._run_button.native.click()
    qtbot.waitUntil(lambda: widget._run_button.enabled, timeout=WORKER_TIMEOUT_MS)
    assert widget._status_label.value.startswith("failed: <napari layer empty>: ")
    assert "no nonzero label" in widget._status_label.value and widget.computed is None
    with pytest.raises(lesioncurv.LabelError, match="nothing computed yet"):
        widget.save_row("row.csv")


def test_writer_saves_a_surface_layer_through_napari(
    make_napari_viewer: Any, tmp_path: Path
) -> None:
    viewer = make_napari_viewer()
    mask = lesioncurv.read_mask(SPICULATED)
    lesioncurv.napari.view(mask, viewer=viewer, surface="raw", quantity="shape_index")
    surface_layer = viewer.layers[-1]
    path = tmp_path / "surface.vtp"
    surface_layer.save(str(path), plugin="lesioncurv")
    points, cells, arrays = _read_vtk(path)
    vertices, faces, values = surface_layer.data
    np.testing.assert_array_equal(points, vertices)
    np.testing.assert_array_equal(cells, faces)
    np.testing.assert_array_equal(arrays["shape_index_triangular"], values)
    assert "G_vertex" in arrays and arrays["normal"].shape == (len(vertices), 3)
    # A plain Surface layer with a scale: world coordinates, its values as "values".
    plain = viewer.add_surface((vertices, faces, values * 2), scale=(2.0, 1.0, 1.0))
    [written] = write_surface(str(tmp_path / "plain.vtk"), plain.data, {"scale": plain.scale})
    points, _, arrays = _read_vtk(Path(written))
    np.testing.assert_allclose(points, vertices * [2.0, 1.0, 1.0])
    np.testing.assert_array_equal(arrays["values"], values * 2)


def test_view_of_the_spiculated_phantom_renders_a_coloured_picture(make_napari_viewer: Any) -> None:
    viewer = make_napari_viewer(show=True)
    image_values = np.asarray(lesioncurv.read_mask(SPICULATED).labels, dtype=np.float32)
    lesioncurv.napari.view(SPICULATED, image_values, viewer=viewer, quantity="H_norm")
    assert [type(layer).__name__ for layer in viewer.layers] == ["Image", "Labels", "Surface"]
    surface_layer = viewer.layers[-1]
    assert surface_layer.colormap.name == "RdBu_r" and surface_layer.colorbar.visible
    canvas = viewer.screenshot(canvas_only=True, size=(300, 400), flash=False)
    assert canvas.shape == (300, 400, 4)
    rgb = canvas[..., :3].astype(np.int64)
    packed = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
    assert np.unique(packed).size > 200  # a shaded, coloured surface, not a blank canvas
    assert (rgb.sum(axis=2) > 60).mean() > 0.02  # something covers the black background


def test_screenshot_script_takes_the_whole_window(make_napari_viewer: Any) -> None:
    script = screenshot_script()
    image = script.screenshot(make_napari_viewer(show=True), window_size=(700, 500))
    assert image.ndim == 3 and image.shape[2] == 4 and image.shape[0] >= 400
    packed = (image[..., 0].astype(np.int64) << 16) | (image[..., 1] << 8) | image[..., 2]
    assert np.unique(packed).size > 200
