"""The Qt-free half of the napari plugin: layer geometry, shown quantities, colours, key values.

Everything here works on numpy arrays and lesioncurv objects only (it imports
neither napari nor Qt), so the reader, the widget, the writer and
:func:`lesioncurv.napari.view` share one definition of how a mask, a surface and
a curvature field become napari layer data, and the tests can check it without
a screen.

Axes
----
napari's world axes 0, 1, 2 are lesioncurv's world x, y, z: **L, P, S** in
millimetres (:data:`WORLD_AXES`). A layer's data axes are the mask's index axes,
reordered (:func:`layer_orientation`) so that data axis ``a`` is the index
axis that runs most nearly along world axis ``a``: napari slices a 2-D view
only along data axes that match world axes, and cannot slice a volume whose
affine swaps them. The layer's ``affine`` is then the mask's index→world
affine composed with that reordering, so Labels, Image and Surface layers
(whose vertices are world LPS mm as they come from
:func:`lesioncurv.surface_from_mask`) line up exactly.
"""

from __future__ import annotations

import csv
from collections.abc import Generator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lesioncurv.batch.csvio import format_cell
from lesioncurv.config import ExtractionConfig, load_config
from lesioncurv.curvature.derived import curvedness, principal_curvatures, shape_index
from lesioncurv.descriptors import METHODS, weighted_percentiles
from lesioncurv.errors import ConfigError, LabelError
from lesioncurv.lesions import LesionResult
from lesioncurv.read import Mask
from lesioncurv.read.validate import mask_from_array
from lesioncurv.rows import describe_lesions
from lesioncurv.surface import SURFACE_MODES

__all__ = [
    "COLOUR_PERCENTILE",
    "METADATA_KEY",
    "QUANTITY_TITLES",
    "WORLD_AXES",
    "Computed",
    "LayerData",
    "colormap_name",
    "colour_range",
    "display_name",
    "image_layer",
    "key_values",
    "labels_layer",
    "layer_orientation",
    "lesion_config",
    "lesion_results",
    "mask_from_layer",
    "mask_labels",
    "method_quantities",
    "present_labels",
    "quantity_field_name",
    "surface_choices",
    "surface_layer",
    "surface_point_data",
    "vertex_values",
    "write_rows_csv",
]

#: napari's world axes 0, 1, 2 in lesioncurv's frame: x = left, y = posterior, z = superior.
WORLD_AXES: tuple[str, str, str] = ("L", "P", "S")

#: What the widget can colour a surface by, with the colour bar's title.
QUANTITY_TITLES: dict[str, str] = {
    "H": "H (1/mm)",
    "G": "G (1/mm²)",
    "k1": "k1 (1/mm)",
    "k2": "k2 (1/mm)",
    "shape_index": "shape index",
    "curvedness": "curvedness (1/mm)",
    "H_norm": "H·R_eq",
}

#: Area-weighted percentile of |values| that bounds the colour range (as in the lesion report).
COLOUR_PERCENTILE = 95.0
#: Colour limits are rounded up to one of these times a power of ten (readable colour-bar ticks).
_ROUND_STEPS = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0)

#: Largest label value :func:`present_labels` counts with np.bincount (else it sorts).
_BINCOUNT_LIMIT = 1 << 20

#: Key under which lesioncurv keeps what it needs in a layer's ``metadata``.
METADATA_KEY = "lesioncurv"

#: A napari layer-data tuple: (data, layer keyword arguments, layer type).
LayerData = tuple[Any, dict[str, Any], str]


def layer_orientation(affine: np.ndarray) -> tuple[tuple[int, int, int], np.ndarray]:
    """Return ``(order, layer_affine)``: the data axis order and napari affine of a grid.

    ``order[a]`` is the index axis of the grid that runs most nearly along
    world axis ``a`` (L, P, S), so ``np.transpose(labels, order)`` is the
    layer's data; ``layer_affine`` maps that data's indices to world LPS mm.
    For a grid whose axes are the world axes in some order and sign (nearly
    every scan) ``layer_affine`` is diagonal, as napari's 2-D slicing needs.
    """
    affine = np.asarray(affine, dtype=np.float64)
    weight = np.abs(affine[:3, :3] / np.linalg.norm(affine[:3, :3], axis=0))
    order = [-1, -1, -1]
    # Greedy on the largest direction cosines: an exact assignment for any grid
    # tilted by less than 45 degrees, and a permutation in every case.
    for flat in np.argsort(-weight, axis=None, kind="stable"):
        world_axis, index_axis = divmod(int(flat), 3)
        if order[world_axis] < 0 and index_axis not in order:
            order[world_axis] = index_axis
    permutation = np.eye(4)[:, [*order, 3]]
    return (order[0], order[1], order[2]), affine @ permutation


def display_name(source: str, fallback: str) -> str:
    """Return a layer name for a source: the file name without its volume suffix."""
    if not source or source.startswith("<"):
        return fallback
    name = Path(source).name
    for suffix in (".nii.gz", ".nii", ".nrrd", ".nhdr", ".mha", ".mhd"):
        if name.lower().endswith(suffix):
            return name[: -len(suffix)] or fallback
    return name


def labels_layer(mask: Mask, *, name: str | None = None) -> LayerData:
    """Return the napari Labels layer data of a mask, in world LPS mm.

    The layer's ``metadata["lesioncurv"]`` keeps the mask's own affine, axis
    order and source, so :func:`mask_from_layer` gives back the very mask
    (same index order, same bits downstream).
    """
    order, layer_affine = layer_orientation(mask.affine)
    metadata = {
        METADATA_KEY: {
            "affine": mask.affine.copy(),
            "order": order,
            "source": mask.source,
            "layer_affine": layer_affine.copy(),
        }
    }
    kwargs = {
        "name": name or display_name(mask.source, "mask"),
        "affine": layer_affine,
        "metadata": metadata,
    }
    return np.transpose(mask.labels, order), kwargs, "labels"


def image_layer(array: np.ndarray, affine: np.ndarray, *, name: str) -> LayerData:
    """Return the napari Image layer data of an intensity volume indexed like its affine."""
    order, layer_affine = layer_orientation(affine)
    kwargs = {"name": name, "affine": layer_affine, "colormap": "gray", "blending": "additive"}
    return np.transpose(np.asarray(array), order), kwargs, "image"


def mask_from_layer(
    data: Any, metadata: Mapping[str, Any], *, world_affine: np.ndarray, name: str
) -> Mask:
    """Return the :class:`~lesioncurv.read.Mask` a Labels layer shows.

    A layer made by :func:`labels_layer` whose affine is unchanged gives the
    original mask's index order, affine and source; any other Labels layer
    gives its data with ``world_affine`` (its data→world map, read as LPS mm).

    Raises
    ------
    MaskError
        The layer is not a 3-D integer volume with a usable affine.
    """
    info = metadata.get(METADATA_KEY) if isinstance(metadata, Mapping) else None
    array = np.asarray(data)
    if info is not None and np.allclose(world_affine, info["layer_affine"]):
        inverse = tuple(int(axis) for axis in np.argsort(info["order"]))
        return mask_from_array(
            np.transpose(array, inverse), info["affine"], source=str(info["source"])
        )
    return mask_from_array(array, world_affine, source=f"<napari layer {name}>")


def surface_choices(config: Mapping[str, Any]) -> list[str]:
    """Return the surfaces the widget offers: the configuration's, then every other mode."""
    names = [surface["name"] for surface in config["surfaces"]]
    return names + [mode for mode in SURFACE_MODES if mode not in names]


def lesion_config(config: Mapping[str, Any], surface: str) -> ExtractionConfig:
    """Return ``config`` describing only ``surface`` (a configured name or a surface mode).

    Raises
    ------
    ConfigError
        ``surface`` is neither a configured surface nor a surface mode.
    """
    configured = {entry["name"]: entry for entry in config["surfaces"]}
    if surface not in configured and surface not in SURFACE_MODES:
        raise ConfigError(
            f"<widget>: unknown surface {surface!r}; choose one of {surface_choices(config)}"
        )
    return load_config({**config, "surfaces": [configured.get(surface, surface)]})


def present_labels(labels: np.ndarray) -> list[int]:
    """Return the nonzero values of a non-negative integer label array, in increasing order."""
    labels = np.asarray(labels)
    if labels.size == 0:
        return []
    if labels.dtype.kind in "ub" or (labels.dtype.kind == "i" and labels.min() >= 0):
        if int(labels.max()) < _BINCOUNT_LIMIT:  # a count beats a sort of the whole volume
            present = np.flatnonzero(np.bincount(labels.ravel()))
            return [int(label) for label in present if label > 0]
    return [int(label) for label in np.unique(labels) if label > 0]


def mask_labels(mask: Mask) -> list[int]:
    """Return the nonzero labels of a mask, in increasing order."""
    return present_labels(mask.labels)


def lesion_results(
    mask: Mask, labels: Sequence[int] | None, config: Mapping[str, Any]
) -> Generator[tuple[int, int], None, list[LesionResult]]:
    """Describe lesions label by label, yielding ``(labels done, labels in all)``.

    A generator for a worker thread: its return value (``StopIteration.value``)
    is the list of :class:`~lesioncurv.lesions.LesionResult` of
    :func:`lesioncurv.describe_lesions`, in label order. ``labels`` None
    describes every nonzero label.

    Raises
    ------
    LabelError
        The mask has no nonzero label.
    """
    wanted = list(labels) if labels is not None else mask_labels(mask)
    if not wanted:
        raise LabelError(f"{mask.source}: mask has no nonzero label")
    results: list[LesionResult] = []
    yield 0, len(wanted)
    for done, label in enumerate(wanted, start=1):
        results += describe_lesions(mask, label=label, config=config)
        yield done, len(wanted)
    return results


def method_quantities(method: str) -> list[str]:
    """Return the :data:`QUANTITY_TITLES` keys a curvature method can show.

    Raises
    ------
    ConfigError
        Unknown method.
    """
    if method not in METHODS:
        raise ConfigError(f"<widget>: unknown curvature method {method!r}; use one of {[*METHODS]}")
    own = METHODS[method].quantities
    shown = [quantity for quantity in QUANTITY_TITLES if quantity in own]
    return shown + (["H_norm"] if "H" in own else [])


def vertex_values(
    fields: Mapping[str, np.ndarray], method: str, quantity: str, *, r_eq: float
) -> np.ndarray:
    """Return one quantity of one method per vertex, from :func:`lesioncurv.curvatures` fields.

    ``H``, ``G``, ``k1`` and ``k2`` are the engine's arrays themselves;
    ``H_norm`` is ``H · r_eq`` (the row's ``shape_r_eq``); the shape index and
    curvedness come from k1, k2 as in the descriptors (k1, k2 of a mean-only
    method pair its H with the vertex G, docs/methods.md).

    Raises
    ------
    ConfigError
        The method cannot show that quantity.
    """
    if quantity not in method_quantities(method):
        raise ConfigError(
            f"<widget>: method {method!r} has no {quantity!r}; use one of "
            f"{method_quantities(method)}"
        )
    spec = METHODS[method]
    if quantity in ("H", "H_norm"):
        assert spec.H is not None  # method_quantities checked it
        return fields[spec.H] * r_eq if quantity == "H_norm" else fields[spec.H]
    if quantity == "G":
        assert spec.G is not None
        return fields[spec.G]
    assert spec.k1 is not None and spec.k2 is not None and spec.H is not None
    if spec.k1 in fields and spec.k2 in fields:
        k1, k2 = fields[spec.k1], fields[spec.k2]
    else:
        assert spec.paired_G is not None
        k1, k2 = principal_curvatures(fields[spec.H], fields[spec.paired_G])
    derived = {"k1": k1, "k2": k2}
    if quantity in derived:
        return derived[quantity]
    return shape_index(k1, k2) if quantity == "shape_index" else curvedness(k1, k2)


def colour_range(
    values: Sequence[np.ndarray], areas: Sequence[np.ndarray], quantity: str
) -> tuple[float, float]:
    """Return the colour limits of a quantity over one or more lesions' vertices.

    Signed quantities get a range symmetric about 0 out to the area-weighted
    :data:`COLOUR_PERCENTILE` of ``|value|`` (a few spike tips do not wash out
    the rest), rounded up to a readable number (1, 1.5, 2, 2.5, 3, 4, 5, 6 or 8
    times a power of ten); curvedness, never negative, runs from 0 to that
    limit; the shape index keeps its own range [−1, 1].
    """
    if quantity == "shape_index":
        return -1.0, 1.0
    flat = np.concatenate([np.asarray(v, dtype=np.float64) for v in values])
    weight = np.concatenate([np.asarray(a, dtype=np.float64) for a in areas])
    finite = np.isfinite(flat) & np.isfinite(weight) & (weight > 0)
    limit = 0.0
    if finite.any():
        magnitude = np.abs(flat[finite])
        limit = float(weighted_percentiles(magnitude, weight[finite], [COLOUR_PERCENTILE])[0])
    limit = _round_up(limit) if limit > 0 else 1.0  # 0: a flat field, shown in one colour
    return (0.0, limit) if quantity == "curvedness" else (-limit, limit)


def _round_up(value: float) -> float:
    scale = 10.0 ** np.floor(np.log10(value))
    return next(step * scale for step in _ROUND_STEPS if step * scale >= value * (1 - 1e-12))


def colormap_name(quantity: str) -> str:
    """Return the colour map of a quantity: diverging for signed ones (as in the report)."""
    return {"shape_index": "Spectral_r", "curvedness": "magma"}.get(quantity, "RdBu_r")


def quantity_field_name(method: str, quantity: str) -> str:
    """Return the point-field name of a shown quantity in a written mesh (``H_norm_triangular``)."""
    return f"{quantity}_{method}"


def surface_layer(
    result: LesionResult,
    method: str,
    quantity: str,
    *,
    name: str,
    limits: tuple[float, float],
) -> LayerData:
    """Return the napari Surface layer data of a lesion's first surface coloured by a quantity.

    The vertices and faces are the surface's own (world LPS mm, outward), the
    values :func:`vertex_values` of its curvature fields; ``metadata`` keeps
    every field for the writer.

    Raises
    ------
    LabelError
        The surface mode gave no surface for this lesion.
    """
    named = result.surfaces[0]
    if named.surface is None:
        raise LabelError(
            f"{result.raw.source}: surface mode {named.mode!r} gave no surface for "
            f"label {result.label}"
        )
    values = vertex_values(named.fields, method, quantity, r_eq=float(result.row["shape_r_eq"]))
    metadata = {
        METADATA_KEY: {
            "values_name": quantity_field_name(method, quantity),
            "point_data": dict(named.fields),
            "label": result.label,
            "component": result.component,
        }
    }
    kwargs = {
        "name": name,
        "colormap": colormap_name(quantity),
        "contrast_limits": limits,
        "shading": "smooth",
        "metadata": metadata,
    }
    return (named.surface.vertices, named.surface.faces, values), kwargs, "surface"


def surface_point_data(values: np.ndarray, metadata: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Return the per-vertex fields to write with a Surface layer: its values, then lesioncurv's.

    ``values`` are the layer's vertex values, shape ``(n,)`` or ``(k, n)`` (one
    row per time point in napari), written as an ``(n, k)`` field.
    """
    info = metadata.get(METADATA_KEY, {}) if isinstance(metadata, Mapping) else {}
    array = np.asarray(values, dtype=np.float64)
    point_data = {str(info.get("values_name", "values")): array if array.ndim == 1 else array.T}
    for key, field in info.get("point_data", {}).items():
        point_data.setdefault(key, field)
    return point_data


_SHAPE_KEYS: tuple[tuple[str, str], ...] = (
    ("volume (mm³)", "shape_mesh_volume"),
    ("surface area (mm²)", "shape_surface_area"),
    ("R_eq (mm)", "shape_r_eq"),
    ("sphericity", "shape_sphericity"),
    ("max 3-D diameter (mm)", "shape_maximum_3d_diameter"),
)


def key_values(
    row: Mapping[str, Any], *, surface_name: str, method: str, quantity: str
) -> list[tuple[str, str, Any]]:
    """Return ``(description, column, value)`` of the row cells the widget shows.

    The lesion's size and shape, the surface's face count, then the shown
    quantity's area-weighted mean, sd and every percentile the row holds, and
    the method's normalised mean-curvature integral and bending energy. Each
    value is the row's own cell; columns the row lacks are left out.
    """
    base = f"{surface_name}_{method}_{quantity}"
    title = QUANTITY_TITLES[quantity]
    wanted = [*_SHAPE_KEYS, ("faces", f"{surface_name}_n_faces")]
    wanted += [(f"{title} mean", f"{base}_mean"), (f"{title} sd", f"{base}_sd")]
    wanted += [
        (f"{title} {column.rsplit('_', 1)[1]}", column)
        for column in row
        if column.startswith(f"{base}_p") and column[len(base) + 2 :].replace("_", "").isdigit()
    ]
    wanted += [
        ("∫H dA / R_eq", f"{surface_name}_{method}_H_integral_norm"),
        ("bending energy", f"{surface_name}_{method}_bending_energy"),
    ]
    return [(text, column, row[column]) for text, column in wanted if column in row]


def write_rows_csv(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Return the path written: the rows as a CSV with the batch output's cell format.

    Raises
    ------
    LabelError
        No rows to write.
    """
    path = Path(path)
    if not rows:
        raise LabelError(f"{path}: no lesion rows to write (compute a lesion first)")
    columns = list(rows[0])
    with path.open("w", newline="", encoding="utf-8") as out:
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(columns)
        writer.writerows([format_cell(row.get(column)) for column in columns] for row in rows)
    return path


@dataclass(frozen=True)
class Computed:
    """One run of the widget: the lesions and the choices they were shown with."""

    results: tuple[LesionResult, ...]
    surface_name: str
    method: str
    quantity: str
    source_layer: str
