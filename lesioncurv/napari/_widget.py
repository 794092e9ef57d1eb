"""The "Lesion curvature" dock widget: a lesion's surface coloured by curvature, and its row.

Pick a Labels layer, a label (or all), a surface, a curvature method and a
quantity, then Compute: :func:`lesioncurv.describe_lesions` runs in a worker
thread (napari's ``thread_worker``) with a progress bar, and each lesion's
surface is added as a Surface layer coloured by the quantity (a colour range
symmetric about 0, clipped at a robust percentile, with a colour bar). The
table shows the lesion's key cells of its CSV row, and the row (CSV) and the
mesh with every curvature field (.vtk/.vtp) can be saved. The computation is
exactly :func:`lesioncurv.extract`'s for that configuration: the values shown
are the row's.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Generator, Iterable, Mapping
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from magicgui.widgets import ComboBox, Container, Label, ProgressBar, PushButton, Table

from lesioncurv.config import load_config
from lesioncurv.descriptors import METHODS
from lesioncurv.errors import LabelError, LesioncurvError
from lesioncurv.export import write_mesh
from lesioncurv.lesions import LesionResult
from lesioncurv.napari._layers import (
    QUANTITY_TITLES,
    Computed,
    colour_range,
    key_values,
    lesion_config,
    lesion_results,
    mask_from_layer,
    method_quantities,
    present_labels,
    surface_choices,
    surface_layer,
    surface_point_data,
    write_rows_csv,
)
from lesioncurv.napari._writer import layer_world_affine

if TYPE_CHECKING:
    import napari

__all__ = ["ALL_LABELS", "LesionCurvatureWidget", "mesh_paths"]

#: The label choice that describes every nonzero label.
ALL_LABELS = 0


def _drive(work: Generator[tuple[int, int], None, Any]) -> Generator[tuple[int, int], None, Any]:
    # thread_worker needs a generator function; this one runs a generator object.
    return (yield from work)


def _run_here(
    work: Generator[tuple[int, int], None, Any], progress: Callable[[tuple[int, int]], None]
) -> Any:
    while True:
        try:
            progress(next(work))
        except StopIteration as stop:
            return stop.value


def _state(layer: Any) -> dict[str, Any]:
    return {
        "scale": layer.scale,
        "translate": layer.translate,
        "rotate": layer.rotate,
        "shear": layer.shear,
        "affine": layer.affine.affine_matrix,
    }


def _lesion_name(result: LesionResult) -> str:
    return f"label {result.label}" + (f".{result.component}" if result.component else "")


def _cell(value: Any) -> Any:
    # numpy scalars as Python numbers: the table shows ints as ints, floats to 4 decimals.
    return value.item() if isinstance(value, np.generic) else value


def mesh_paths(path: str | Path, results: Iterable[LesionResult]) -> list[Path]:
    """Return one output path per lesion: ``path`` for one, else ``<stem>_label<n><suffix>``."""
    path = Path(path)
    results = list(results)
    if len(results) == 1:
        return [path]
    names = [_lesion_name(result).replace(" ", "").replace(".", "_") for result in results]
    return [path.with_name(f"{path.stem}_{name}{path.suffix}") for name in names]


class LesionCurvatureWidget(Container):
    """Dock widget computing and showing one or all lesions of a Labels layer.

    Parameters
    ----------
    napari_viewer : napari.Viewer
        The viewer whose Labels layers are offered and where the surfaces go.
    config : mapping, path or None
        Extraction configuration (:func:`lesioncurv.load_config`); the widget's
        surface choice replaces its surfaces.

    Attributes
    ----------
    computed : Computed or None
        The last computation: its lesions and the choices they are shown with.
    """

    def __init__(
        self,
        napari_viewer: napari.viewer.Viewer,
        *,
        config: Mapping[str, Any] | str | Path | None = None,
    ) -> None:
        self._viewer = napari_viewer
        self._base_config = load_config(config)
        self.computed: Computed | None = None
        self.worker: Any = None
        surfaces = surface_choices(self._base_config)
        self._layer_box = ComboBox(label="labels layer", choices=self._labels_layers, nullable=True)
        self._label_box = ComboBox(label="label", choices=self._label_choices)
        self._surface_box = ComboBox(label="surface", choices=surfaces, value=surfaces[0])
        self._method_box = ComboBox(label="method", choices=list(METHODS), value="triangular")
        self._quantity_box = ComboBox(label="quantity", choices=self._quantity_choices)
        self._quantity_box.value = "H_norm"
        self._run_button = PushButton(text="Compute")
        self._progress_bar = ProgressBar(value=0, min=0, max=1, label="progress")
        self._status_label = Label(value="", label="status")
        self._row_table = Table(value={"data": [], "index": [], "columns": []}, label="row")
        self._row_table.read_only = True
        self._save_row_button = PushButton(text="Save row (CSV)…", enabled=False)
        self._save_mesh_button = PushButton(text="Save mesh (.vtk/.vtp)…", enabled=False)
        super().__init__(
            widgets=[
                self._layer_box,
                self._label_box,
                self._surface_box,
                self._method_box,
                self._quantity_box,
                self._run_button,
                self._progress_bar,
                self._status_label,
                self._row_table,
                self._save_row_button,
                self._save_mesh_button,
            ]
        )
        self._layer_box.changed.connect(self._label_box.reset_choices)
        self._method_box.changed.connect(self._quantity_box.reset_choices)
        self._run_button.clicked.connect(self._on_compute)
        self._save_row_button.clicked.connect(partial(self._ask_path, self.save_row, "CSV (*.csv)"))
        self._save_mesh_button.clicked.connect(
            partial(self._ask_path, self.save_mesh, "VTK (*.vtk);;VTK XML (*.vtp)")
        )
        self._viewer.layers.events.inserted.connect(self.reset_choices)
        self._viewer.layers.events.removed.connect(self.reset_choices)

    # -- choices -------------------------------------------------------------------------

    def _labels_layers(self, _: Any = None) -> list[Any]:
        from napari.layers import Labels

        return [layer for layer in self._viewer.layers if isinstance(layer, Labels)]

    def _label_choices(self, _: Any = None) -> list[tuple[str, int]]:
        layer = self._layer_box.value
        if layer is None:
            return [("all", ALL_LABELS)]
        labels = present_labels(np.asarray(layer.data))
        return [("all", ALL_LABELS)] + [(str(label), label) for label in labels]

    def _quantity_choices(self, _: Any = None) -> list[tuple[str, str]]:
        return [(QUANTITY_TITLES[q], q) for q in method_quantities(self._method_box.value)]

    def choose(
        self,
        *,
        layer: Any = None,
        label: int | None = None,
        surface: str | None = None,
        method: str | None = None,
        quantity: str | None = None,
    ) -> None:
        """Set the widget's choices (None keeps a choice); ``label`` None means all labels."""
        if layer is not None:
            self._layer_box.value = layer
        self._label_box.value = ALL_LABELS if label is None else int(label)
        for box, value in ((self._surface_box, surface), (self._method_box, method)):
            if value is not None:
                box.value = value
        if quantity is not None:
            self._quantity_box.value = quantity

    # -- computing -----------------------------------------------------------------------

    def _work(self) -> tuple[Generator[tuple[int, int], None, Any], dict[str, Any]]:
        layer = self._layer_box.value
        if layer is None:
            raise LabelError("<widget>: no Labels layer to describe; open a mask first")
        mask = mask_from_layer(
            layer.data,
            layer.metadata,
            world_affine=layer_world_affine(_state(layer), layer.ndim),
            name=layer.name,
        )
        config = lesion_config(self._base_config, self._surface_box.value)
        labels = None if self._label_box.value == ALL_LABELS else [int(self._label_box.value)]
        choice = {
            "surface_name": config["surfaces"][0]["name"],
            "method": self._method_box.value,
            "quantity": self._quantity_box.value,
            "source_layer": layer.name,
        }
        return lesion_results(mask, labels, config), choice

    def compute(self, *, block: bool = False) -> Any:
        """Describe the chosen lesions and show them; return the worker (None when ``block``).

        With ``block`` the work runs in the calling thread and the layers are
        there on return (for notebooks and scripts); otherwise in a napari
        worker thread whose ``finished`` signal says when it is done.

        Raises
        ------
        LesioncurvError
            Bad choices or mask (at once), or, with ``block``, a failed computation.
        """
        from napari.qt.threading import thread_worker

        work, choice = self._work()
        self._progress_bar.value = 0
        self._status_label.value = "computing…"
        if block:
            self._show(_run_here(work, self._on_progress), choice)
            return None
        self._run_button.enabled = False
        # _on_error shows every failure (with the file it names); napari would re-raise it too.
        worker = thread_worker(_drive, start_thread=False, ignore_errors=True)(work)
        worker.yielded.connect(self._on_progress)
        worker.returned.connect(partial(self._show, choice=choice))
        worker.errored.connect(self._on_error)
        worker.finished.connect(self._on_finished)
        self.worker = worker
        worker.start()
        return worker

    def _on_compute(self, *_: Any) -> None:
        try:
            self.compute()
        except LesioncurvError as error:
            self._on_error(error)

    def _on_progress(self, progress: tuple[int, int]) -> None:
        done, total = progress
        self._progress_bar.max = max(total, 1)
        self._progress_bar.value = done

    def _on_error(self, error: BaseException) -> None:
        from napari.utils.notifications import show_error

        self._status_label.value = f"failed: {error}"
        show_error(f"lesioncurv: {error}")

    def _on_finished(self) -> None:
        self._run_button.enabled = True

    # -- showing -------------------------------------------------------------------------

    def _show(self, results: list[LesionResult], choice: dict[str, Any]) -> None:
        computed = Computed(results=tuple(results), **choice)
        shown = [result for result in results if result.surfaces[0].surface is not None]
        method, quantity = computed.method, computed.quantity
        limits = colour_range(
            [self._values(result, computed) for result in shown],
            [result.surfaces[0].fields["vertex_area"] for result in shown],
            quantity,
        )
        for number, result in enumerate(shown):
            name = f"{computed.source_layer} {_lesion_name(result)}: {QUANTITY_TITLES[quantity]}"
            self._add_surface(
                surface_layer(result, method, quantity, name=f"{name} ({method})", limits=limits),
                colour_bar=number == 0,
            )
        if shown:
            self._viewer.dims.ndisplay = 3
        self.computed = computed
        self._fill_table(computed)
        lost = len(results) - len(shown)
        self._status_label.value = f"{len(shown)} lesion(s) shown" + (
            f"; {lost} without a surface (their row columns are NaN)" if lost else ""
        )
        self._save_row_button.enabled = self._save_mesh_button.enabled = bool(results)

    @staticmethod
    def _values(result: LesionResult, computed: Computed) -> np.ndarray:
        data, _, _ = surface_layer(
            result, computed.method, computed.quantity, name="", limits=(0, 1)
        )
        return np.asarray(data[2])

    def _add_surface(
        self, layer_data: tuple[Any, dict[str, Any], str], *, colour_bar: bool
    ) -> None:
        from napari.layers import Layer

        data, kwargs, layer_type = layer_data
        if kwargs["name"] in self._viewer.layers:
            self._viewer.layers.remove(kwargs["name"])
        layer = self._viewer.add_layer(Layer.create(data, kwargs, layer_type))
        layer.colorbar.visible = colour_bar

    def _fill_table(self, computed: Computed) -> None:
        columns = [_lesion_name(result) for result in computed.results]
        by_lesion = [
            key_values(
                result.row,
                surface_name=computed.surface_name,
                method=computed.method,
                quantity=computed.quantity,
            )
            for result in computed.results
        ]
        index = [text for text, _, _ in by_lesion[0]] if by_lesion else []
        cells = [{text: _cell(value) for text, _, value in lesion} for lesion in by_lesion]
        data = [[lesion.get(text) for lesion in cells] for text in index]
        self._row_table.value = {"data": data, "index": index, "columns": columns}

    def table_cells(self) -> dict[str, list[Any]]:
        """Return the table as ``{row description: [the row's cell per lesion]}``."""
        value = self._row_table.value
        return {text: list(row) for text, row in zip(value["index"], value["data"], strict=True)}

    # -- saving --------------------------------------------------------------------------

    def _computed(self) -> Computed:
        if self.computed is None or not self.computed.results:
            raise LabelError("<widget>: nothing computed yet; press Compute first")
        return self.computed

    def save_row(self, path: str | Path) -> list[Path]:
        """Return ``[path]`` after writing the computed lesions' CSV rows there."""
        return [write_rows_csv(path, [result.row for result in self._computed().results])]

    def save_mesh(self, path: str | Path) -> list[Path]:
        """Return the files written: each computed lesion's surface with its fields.

        The shown quantity comes first, then every curvature field of the
        surface (:func:`lesioncurv.curvatures`' names), in world LPS mm. Several
        lesions go to one file each (:func:`mesh_paths`).
        """
        computed = self._computed()
        shown = [result for result in computed.results if result.surfaces[0].surface is not None]
        if not shown:
            raise LabelError("<widget>: the surface mode gave no surface for these lesions")
        written = []
        for result, target in zip(shown, mesh_paths(path, shown), strict=True):
            (vertices, faces, values), kwargs, _ = surface_layer(
                result, computed.method, computed.quantity, name="", limits=(0, 1)
            )
            point_data = surface_point_data(values, kwargs["metadata"])
            written.append(write_mesh(target, vertices, faces, point_data=point_data))
        return written

    def _ask_path(self, save: Callable[[str], list[Path]], filters: str, *_: Any) -> None:
        from napari.utils.notifications import show_info
        from qtpy.QtWidgets import QFileDialog

        path, chosen = QFileDialog.getSaveFileName(self.native, "Save", "", filters)
        if not path:
            return
        suffix = re.search(r"\*(\.\w+)", chosen)
        if not Path(path).suffix and suffix:  # a name typed without its extension
            path += suffix.group(1)
        try:
            written = save(path)
        except LesioncurvError as error:
            self._on_error(error)
            return
        show_info(f"lesioncurv: wrote {', '.join(str(item) for item in written)}")
