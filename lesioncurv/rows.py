"""Stage 5 — one flat row per lesion: identity, IBSI shape features, curvature descriptors.

:func:`extract` is the whole pipeline for one mask (read → surface → curvature →
descriptors); :func:`row_columns` is the fixed header the same configuration
gives, so every row of a study has the same columns in the same order.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from lesioncurv._version import __version__
from lesioncurv.config import load_config
from lesioncurv.curvature import curvatures
from lesioncurv.descriptors import (
    SHAPE_FEATURES,
    Column,
    curvature_descriptors,
    describe_curvature_columns,
    mesh_surface_area,
    mesh_volume,
    slice_axis_from_affine,
    surface_shape_features,
)
from lesioncurv.read import Mask, check_same_geometry, read_mask
from lesioncurv.surface import Surface, surface_from_mask

__all__ = [
    "IDENTITY_COLUMNS",
    "TIMING_COLUMNS",
    "configured_curvatures",
    "configured_surfaces",
    "describe_row_columns",
    "extract",
    "row_columns",
]

_IDENTITY: tuple[Column, ...] = (
    Column(
        "case_id", "", "the case's name (batch: its case_id/ID column or row number + mask stem)"
    ),
    Column("status", "", "ok, or error (then `error` says why and the feature cells are empty)"),
    Column("error", "", "exception type and message of a failed case; empty when ok"),
    Column("warnings", "", "things to know about an ok row (e.g. lesion touches the border)"),
    Column("source", "", "the mask file (or a description of an in-memory mask)"),
    Column("image", "", "the image whose grid was checked against the mask, if given"),
    Column("label", "", "mask label of the lesion"),
    Column("component", "", "0: the whole label; k ≥ 1: k-th largest connected component"),
    Column("lesioncurv_version", "", "version of lesioncurv that wrote the row"),
    Column("surfaces", "", "name:mode of every surface the row describes, joined by +"),
    Column("normals", "", "vertex-normal rule (tip, angle, area, max)"),
    Column("weighting", "", "transfer weighting (paper: Eq. 10; area: φ'·A)"),
    Column("spacing_i", "mm", "voxel size along the mask's first index axis"),
    Column("spacing_j", "mm", "voxel size along the second index axis"),
    Column("spacing_k", "mm", "voxel size along the third (slice) index axis"),
    Column(
        "touches_border", "", "True when the lesion touches the image border (may be truncated)"
    ),
)
#: Columns that say which lesion a row describes and how it was computed.
IDENTITY_COLUMNS: tuple[str, ...] = tuple(column.name for column in _IDENTITY)
_TIMING = (Column("elapsed_s", "s", "seconds spent on this lesion (differs between runs)"),)
#: Columns that differ between two runs of the same work.
TIMING_COLUMNS: tuple[str, ...] = tuple(column.name for column in _TIMING)

SHAPE_PREFIX = "shape_"
SHAPE_MODE = "raw"  # IBSI's mesh recipe: marching cubes at 0.5 of the binary mask


def _descriptor_options(config: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "methods": config["methods"],
        "percentiles": config["percentiles"],
        "spectrum_bins": config["spectrum"],
        "flat_tolerance": config["flat_tolerance"],
        "directions": config["directions"],
        "alignment_angle_degrees": config["alignment_angle_degrees"],
    }


def _surface_columns(name: str, mode: str) -> list[Column]:
    # n_vertices is among the descriptor columns already.
    return [
        Column(f"{name}_n_faces", "1", f"triangles of the {mode!r} surface"),
        Column(f"{name}_mesh_volume", "mm³", f"signed volume enclosed by the {mode!r} surface"),
        Column(f"{name}_surface_area", "mm²", f"area of the {mode!r} surface"),
    ]


def describe_row_columns(config: Mapping[str, Any] | str | Path | None = None) -> list[Column]:
    """Return ``(name, unit, meaning)`` of every column :func:`extract` gives, in order.

    Identity columns, then ``elapsed_s``, then the IBSI shape features
    (``shape_*``, always from the ``raw`` surface, IBSI's recipe), then for
    every configured surface its mesh counts and curvature descriptors, each
    prefixed by the surface's name (``sdf_gauss_detail_triangular_H_mean``, ...).
    """
    config = load_config(config)
    columns = [*_IDENTITY, *_TIMING]
    columns += [
        Column(f"{SHAPE_PREFIX}{feature.name}", feature.unit, feature.meaning)
        for feature in SHAPE_FEATURES
    ]
    options = _descriptor_options(config)
    for surface in config["surfaces"]:
        name = surface["name"]
        columns += _surface_columns(name, surface["mode"])
        columns += describe_curvature_columns(prefix=f"{name}_", **options)
    return columns


def row_columns(config: Mapping[str, Any] | str | Path | None = None) -> list[str]:
    """Return the ordered column names of the rows :func:`extract` gives for a configuration."""
    return [column.name for column in describe_row_columns(config)]


def _engine_methods(config: Mapping[str, Any]) -> list[str]:
    wanted = set(config["methods"])
    if wanted - {"triangular"}:
        wanted.add("vertex")  # the reference mean methods pair their H with G_vertex
    if config["directions"]:
        wanted.add("direction")
    return sorted(wanted)


def _lesion_key(surface: Surface) -> tuple[int, int]:
    return (surface.label, surface.component)


def configured_surfaces(
    mask: Mask,
    labels: list[int] | None,
    config: Mapping[str, Any],
    mode: str,
    options: Mapping[str, Any],
) -> list[Surface]:
    """Return the surfaces of ``labels`` (None: every label) with a configuration's components."""
    found: list[Surface] = []
    for label in labels if labels is not None else [None]:
        found += surface_from_mask(
            mask, label=label, components=config["components"], mode=mode, options=options
        )
    return found


def configured_curvatures(
    surface: Surface, config: Mapping[str, Any], *, methods: list[str] | None = None
) -> dict[str, np.ndarray]:
    """Return :func:`~lesioncurv.curvatures` of a surface with a configuration's options."""
    return curvatures(
        surface.vertices,
        surface.faces,
        normals=config["normals"],
        weighting=config["weighting"],
        normal_iterations=config["normal_iterations"],
        methods=methods,
    )


def _lesion_row(
    raw: Surface,
    scales: list[tuple[str, Surface | None]],
    config: Mapping[str, Any],
    *,
    case_id: str,
    image: str,
    started: float,
) -> dict[str, Any]:
    spacing = raw.spacing
    warnings: list[str] = []
    if raw.touches_border:
        warnings.append("lesion touches the image border (it may be truncated)")
    row: dict[str, Any] = {
        "case_id": case_id,
        "status": "ok",
        "error": "",
        "warnings": "",
        "source": raw.source,
        "image": image,
        "label": raw.label,
        "component": raw.component,
        "lesioncurv_version": __version__,
        "surfaces": "+".join(f"{s['name']}:{s['mode']}" for s in config["surfaces"]),
        "normals": config["normals"],
        "weighting": config["weighting"],
        "spacing_i": float(spacing[0]),
        "spacing_j": float(spacing[1]),
        "spacing_k": float(spacing[2]),
        "touches_border": bool(raw.touches_border),
        "elapsed_s": 0.0,
    }
    shape = surface_shape_features(raw, prefix=SHAPE_PREFIX)
    row.update(shape)
    r_eq = shape[f"{SHAPE_PREFIX}r_eq"]
    chi = int(shape[f"{SHAPE_PREFIX}euler_characteristic"])
    options = _descriptor_options(config)
    engine_methods = _engine_methods(config)
    for name, surface in scales:
        if surface is None:
            # The surface mode lost this lesion (e.g. smoothing erased a tiny
            # one): its columns are NaN, and the row says why.
            for column in _surface_columns(name, "") + describe_curvature_columns(
                prefix=f"{name}_", **options
            ):
                row[column.name] = float("nan")
            warnings.append(f"{name}: the surface mode gave no surface for this lesion")
            continue
        fields = configured_curvatures(surface, config, methods=engine_methods)
        row[f"{name}_n_faces"] = len(surface.faces)
        row[f"{name}_mesh_volume"] = mesh_volume(surface.vertices, surface.faces)
        row[f"{name}_surface_area"] = mesh_surface_area(surface.vertices, surface.faces)
        descriptors = curvature_descriptors(
            fields,
            fields["vertex_area"],
            r_eq=r_eq,
            euler_characteristic=chi,
            slice_axis=slice_axis_from_affine(surface.region_affine),
            prefix=f"{name}_",
            **options,
        )
        row.update(descriptors)
        nonfinite = [key for key, value in descriptors.items() if not np.isfinite(value)]
        if nonfinite:
            warnings.append(
                f"{name}: {len(nonfinite)} descriptors are NaN (see n_nonfinite columns)"
            )
    row["warnings"] = "; ".join(warnings)
    row["elapsed_s"] = round(time.perf_counter() - started, 6)
    return row


def extract(
    mask: Any,
    *,
    label: int | list[int] | None = None,
    config: Mapping[str, Any] | str | Path | None = None,
    image: Any = None,
    case_id: str | None = None,
) -> list[dict[str, Any]]:
    """Return one flat dict per lesion of a mask: the CSV rows of :func:`row_columns`.

    Parameters
    ----------
    mask : path, Mask, SimpleITK/nibabel image
        Anything :func:`lesioncurv.read_mask` accepts.
    label : int or list of int, optional
        Label(s) to describe; overrides the configuration's ``labels``. None
        (and no labels in the configuration) describes every nonzero label.
    config : mapping, path or None
        Extraction configuration (see :func:`lesioncurv.config.load_config`).
    image : path or image, optional
        The image the mask segments. Only its geometry is used: it must lie on
        the mask's voxel grid, else :class:`~lesioncurv.errors.MaskGeometryError`.
    case_id : str, optional
        Written in the ``case_id`` column (default: the mask file's name).

    Raises
    ------
    LesioncurvError
        Unreadable or invalid mask, image/mask mismatch, absent or empty label.
    """
    started = time.perf_counter()
    config = load_config(config)
    mask = mask if isinstance(mask, Mask) else read_mask(mask)
    image_name = ""
    if image is not None:
        check_same_geometry(image, mask)
        image_name = str(image) if isinstance(image, str | Path) else f"<{type(image).__name__}>"
    if case_id is None:
        case_id = Path(mask.source).name if mask.source and not mask.source.startswith("<") else ""
    labels = [label] if isinstance(label, int) else label
    if labels is None:
        labels = config["labels"]

    raw_surfaces = configured_surfaces(mask, labels, config, SHAPE_MODE, {})
    scale_surfaces: list[tuple[str, dict[tuple[int, int], Surface]]] = []
    for scale in config["surfaces"]:
        if scale["mode"] == SHAPE_MODE and not scale["options"]:
            found = raw_surfaces
        else:
            found = configured_surfaces(mask, labels, config, scale["mode"], scale["options"])
        scale_surfaces.append((scale["name"], {_lesion_key(s): s for s in found}))

    columns = row_columns(config)
    rows = []
    for raw in raw_surfaces:
        key = _lesion_key(raw)
        scales = [(name, by_key.get(key)) for name, by_key in scale_surfaces]
        row = _lesion_row(raw, scales, config, case_id=case_id, image=image_name, started=started)
        if set(row) != set(columns):  # a bug, never a user error: the header is the contract
            raise RuntimeError(
                f"row keys differ from row_columns: {sorted(set(row) ^ set(columns))}"
            )
        rows.append({column: row[column] for column in columns})
        started = time.perf_counter()
    return rows
