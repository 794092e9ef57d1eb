"""Stage 5 — one flat row per lesion: identity, IBSI shape features, curvature descriptors.

:func:`describe_lesions` is the whole pipeline for one mask (read → surface →
curvature → descriptors) and keeps, per lesion, the surfaces and curvature
fields its row was computed from (:class:`~lesioncurv.lesions.LesionResult`);
:func:`extract` is its rows. :func:`row_columns` is the fixed header the same
configuration gives, so every row of a study has the same columns in the same
order.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np

from lesioncurv._version import __version__
from lesioncurv.config import ExtractionConfig, load_config
from lesioncurv.descriptors import (
    SHAPE_FEATURES,
    Column,
    DescriptorOptions,
    curvature_descriptors,
    describe_curvature_columns,
    mesh_volume,
    slice_axis_from_affine,
    surface_shape_features,
)
from lesioncurv.descriptors.compact import (
    LesionVoxels,
    SpiculeSurface,
    compact_columns,
    compact_descriptors,
)
from lesioncurv.diagnostics import (
    DATETIME_COLUMN,
    DIAGNOSTIC_COLUMNS,
    lesion_diagnostics,
    mask_diagnostics,
    utc_now,
)
from lesioncurv.errors import MaskValueError
from lesioncurv.lesions import (
    SHAPE_MODE,
    LesionResult,
    NamedSurface,
    configured_curvatures,
    configured_surfaces,
    lesion_surface_groups,
    requested_labels,
)
from lesioncurv.mesh import euler_characteristic
from lesioncurv.read import Mask, check_same_geometry, read_mask
from lesioncurv.surface import Surface

if TYPE_CHECKING:
    from typing_extensions import Unpack

__all__ = [
    "DIAGNOSTICS_COLUMNS",
    "IDENTITY_COLUMNS",
    "SHAPE_MODE",
    "TIMING_COLUMNS",
    "LesionKeywords",
    "LesionResult",
    "configured_curvatures",
    "configured_surfaces",
    "describe_lesions",
    "describe_row_columns",
    "extract",
    "row_columns",
]

_IDENTITY: tuple[Column, ...] = (
    Column(
        "case_id", "", "the case's name (batch: its case_id/ID column or row number + mask stem)"
    ),
    Column(
        "status",
        "",
        "ok; error (then `error` says why and the feature cells are empty); or skipped (a "
        "lesion under min_voxels: `error` says so and the feature cells are NaN)",
    ),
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
_TIMING = (
    Column("elapsed_s", "s", "seconds spent on this lesion (differs between runs)"),
    DATETIME_COLUMN,
)
#: Columns that differ between two runs of the same work (leave them out of comparisons).
TIMING_COLUMNS: tuple[str, ...] = tuple(column.name for column in _TIMING)
#: Provenance columns (PyRadiomics' ``diagnostics_*``), after the timing columns.
DIAGNOSTICS_COLUMNS: tuple[str, ...] = tuple(column.name for column in DIAGNOSTIC_COLUMNS)

SHAPE_PREFIX = "shape_"


def _surface_columns(name: str, mode: str) -> list[Column]:
    # n_vertices is among the descriptor columns already, and so is the area
    # (vertex_area_total: the per-vertex areas sum to the mesh's area).
    return [
        Column(f"{name}_n_faces", "1", f"triangles of the {mode!r} surface"),
        Column(f"{name}_mesh_volume", "mm³", f"signed volume enclosed by the {mode!r} surface"),
    ]


def describe_row_columns(config: Mapping[str, Any] | str | Path | None = None) -> list[Column]:
    """Return ``(name, unit, meaning)`` of every column :func:`extract` gives, in order.

    Identity columns, then the timing columns (``elapsed_s``,
    ``diagnostics_datetime_utc``), the provenance columns
    (:data:`DIAGNOSTICS_COLUMNS`), then the IBSI shape features
    (``shape_*``, always from the ``raw`` surface, IBSI's recipe), the compact
    group (``compact_*``, :mod:`lesioncurv.descriptors.compact`), then — with
    ``descriptor_set: full``, the default — for every configured surface its
    mesh counts and curvature descriptors, each prefixed by the surface's name
    (``sdf_gauss_detail_triangular_H_mean``, ...).
    """
    config = load_config(config)
    columns = [*_IDENTITY, *_TIMING, *DIAGNOSTIC_COLUMNS]
    columns += [
        Column(f"{SHAPE_PREFIX}{feature.name}", feature.unit, feature.meaning)
        for feature in SHAPE_FEATURES
    ]
    columns += compact_columns(flat_tolerance=config["flat_tolerance"])
    if config["descriptor_set"] == "compact":
        return columns
    for surface in config["surfaces"]:
        name = surface["name"]
        columns += _surface_columns(name, surface["mode"])
        columns += describe_curvature_columns(prefix=f"{name}_", options=config.descriptors)
    return columns


def row_columns(config: Mapping[str, Any] | str | Path | None = None) -> list[str]:
    """Return the ordered column names of the rows :func:`extract` gives for a configuration."""
    return [column.name for column in describe_row_columns(config)]


def _identity_cells(
    raw: Surface, config: Mapping[str, Any], *, case_id: str, image: str
) -> dict[str, Any]:
    spacing = raw.spacing
    return {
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
        DATETIME_COLUMN.name: utc_now(),
    }


#: A surface whose enclosed volume is further than this fraction from the
#: lesion's voxel volume gets a row warning. Smoothed surfaces keep the voxel
#: volume within 3 % on the 3,694 LIDC-IDRI development annotations; a lesion
#: only a few voxels thick (a 2 × 2-voxel rod keeps 41 %) is thinned by the
#: smoothing beyond what the bounded level shift gives back.
VOLUME_WARNING_FRACTION = 0.05


def _volume_note(volume: float, voxel_volume: float) -> str:
    """Return a warning when the surface's volume is far from the voxel volume ("" if not)."""
    if not voxel_volume > 0 or abs(volume / voxel_volume - 1.0) <= VOLUME_WARNING_FRACTION:
        return ""
    change = 100.0 * (volume / voxel_volume - 1.0)
    return (
        f"its volume {volume:.4g} mm^3 is {abs(change):.0f} % "
        f"{'below' if change < 0 else 'above'} the voxel volume {voxel_volume:.4g} mm^3 "
        "(parts a few voxels thin lose volume to smoothing, voxels joined only by an edge "
        "or a corner to any surface)"
    )


def _surface_cells(
    named: NamedSurface, options: DescriptorOptions, *, r_eq: float, voxel_volume: float
) -> tuple[dict[str, Any], str]:
    """Return the columns of one named surface and a warning about them ("" if none)."""
    name, surface = named.name, named.surface
    if surface is None:
        # The surface mode lost this lesion (e.g. smoothing erased a tiny
        # one): its columns are NaN, and the row says why.
        columns = _surface_columns(name, "") + describe_curvature_columns(
            prefix=f"{name}_", options=options
        )
        warning = f"{name}: the surface mode gave no surface for this lesion"
        return {column.name: float("nan") for column in columns}, warning
    cells: dict[str, Any] = {
        f"{name}_n_faces": len(surface.faces),
        f"{name}_mesh_volume": mesh_volume(surface.vertices, surface.faces),
    }
    descriptors = curvature_descriptors(
        named.fields,
        named.fields["vertex_area"],
        r_eq=r_eq,
        # Gauss–Bonnet of this surface: ∫G dA over it is 2π·χ of its own mesh.
        euler_characteristic=euler_characteristic(surface.faces),
        slice_axis=slice_axis_from_affine(surface.region_affine),
        prefix=f"{name}_",
        options=options,
    )
    cells.update(descriptors)
    nonfinite = sum(1 for value in descriptors.values() if not np.isfinite(value))
    notes = [f"{nonfinite} descriptors are NaN (see n_nonfinite columns)"] if nonfinite else []
    volume = cells[f"{name}_mesh_volume"]
    if surface.mode != "raw" and (note := _volume_note(volume, voxel_volume)):
        notes.append(note)
    listed = surface.info.get("topology_fallbacks")
    fallbacks = [str(mode) for mode in listed] if isinstance(listed, list) else []
    if fallbacks:
        # The mode would have changed the mask's topology there (a false handle,
        # a shredded wall): those components were meshed as listed instead.
        notes.append(
            f"{len(fallbacks)} component(s) meshed with {', '.join(sorted(set(fallbacks)))} "
            "to keep the mask's topology"
        )
    fragments = surface.info.get("fragments_removed")
    if isinstance(fragments, int) and fragments > 0:
        # Small pieces the smoothing cut off (a spicule tip at its neck): the
        # rest of the surface kept its smoothing.
        notes.append(f"{fragments} detached fragment(s) dropped to keep the mask's topology")
    return cells, "; ".join(f"{name}: {note}" for note in notes)


def _compact_cells(
    raw: Surface,
    first: NamedSurface,
    spicules: NamedSurface | None,
    config: ExtractionConfig,
    *,
    r_eq: float,
) -> tuple[dict[str, float], list[str]]:
    """Return the ``compact_*`` columns and warnings about them."""
    warnings = []
    fields = first.fields if first.surface is not None else None
    if fields is None and config["descriptor_set"] == "compact":
        warnings.append(f"compact: {first.name} gave no surface; its columns are NaN")
    spicule_surface = None
    if spicules is not None and spicules.surface is not None:
        spicule_surface = SpiculeSurface(
            spicules.surface.vertices, spicules.surface.faces, spicules.fields["H_triangular"]
        )
    else:
        warnings.append(
            f"compact: the {config['spicule_surface']} mode gave no spicule surface; "
            "its columns are NaN"
        )
    cells = compact_descriptors(
        fields,
        spicule_surface,
        r_eq=r_eq,
        voxels=LesionVoxels(raw.region, raw.spacing),
        # the staircase a voxel grid leaves is half a voxel high: not a spicule
        min_height_mm=0.5 * float(np.min(raw.spacing)),
        flat_tolerance=config["flat_tolerance"],
    )
    return cells, warnings


def _lesion_row(
    raw: Surface,
    surfaces: tuple[NamedSurface, ...],
    config: ExtractionConfig,
    *,
    case_id: str,
    image: str,
    started: float,
    spicules: NamedSurface | None = None,
) -> dict[str, Any]:
    row = _identity_cells(raw, config, case_id=case_id, image=image)
    warnings: list[str] = []
    if raw.touches_border:
        warnings.append("lesion touches the image border (it may be truncated)")
    shape = surface_shape_features(raw, prefix=SHAPE_PREFIX)
    row.update(shape)
    r_eq = shape[f"{SHAPE_PREFIX}r_eq"]
    compact, notes = _compact_cells(raw, surfaces[0], spicules, config, r_eq=r_eq)
    row.update(compact)
    warnings += notes
    if config["descriptor_set"] == "compact":
        surfaces = ()
    for named in surfaces:
        cells, warning = _surface_cells(
            named,
            config.descriptors,
            r_eq=r_eq,
            voxel_volume=shape[f"{SHAPE_PREFIX}voxel_volume"],
        )
        row.update(cells)
        if warning:
            warnings.append(warning)
    row["warnings"] = "; ".join(warnings)
    row["elapsed_s"] = round(time.perf_counter() - started, 6)
    return row


def _check_label_count(mask: Mask, limit: int) -> None:
    """Raise MaskValueError when a mask holds more than ``limit`` labels (0: no limit).

    Hundreds of "lesions" in one mask is an image passed as a mask far more
    often than a segmentation: refusing before any meshing saves the minutes
    it would take and says what to do.
    """
    if not limit:
        return
    values = mask.labels
    high = int(values.max()) if values.size else 0
    if high <= 1 << 16:  # a histogram is fast; np.unique would sort the volume
        count = int(np.count_nonzero(np.bincount(values.ravel().astype(np.intp, copy=False))[1:]))
    else:
        count = int(np.count_nonzero(np.unique(values)))
    if count > limit:
        raise MaskValueError(
            f"{mask.source}: mask holds {count} distinct labels, more than max_labels = {limit}: "
            "is it an image rather than a segmentation? Give the label(s) to describe "
            "(--label, or the configuration's labels), or raise max_labels (--max-labels; "
            "0: no limit)"
        )


def _skipped_row(
    raw: Surface, config: ExtractionConfig, columns: list[str], *, case_id: str, image: str
) -> dict[str, Any]:
    """Return the row of a lesion under ``min_voxels``: identity, why, NaN features."""
    row: dict[str, Any] = dict.fromkeys(columns, float("nan"))
    row.update(_identity_cells(raw, config, case_id=case_id, image=image))
    voxels = int(np.count_nonzero(raw.region))
    row["status"] = "skipped"
    row["error"] = (
        f"LesionTooSmall: {voxels} voxel(s), fewer than min_voxels = {config['min_voxels']}"
    )
    return row


def _image_name(image: Any, mask: Mask, config: ExtractionConfig) -> str:
    if image is None:
        return ""
    check_same_geometry(image, mask, tolerance=config["geometry_tolerance"])
    return str(image) if isinstance(image, str | Path) else f"<{type(image).__name__}>"


class LesionKeywords(TypedDict, total=False):
    """The keyword arguments of :func:`extract` and :func:`describe_lesions`, each optional
    (None when not given; see :func:`extract`)."""

    label: int | list[int] | None
    config: Mapping[str, Any] | str | Path | None
    image: Any
    case_id: str | None


def _lesion_results(mask: Any, keywords: LesionKeywords, function: str) -> Iterator[LesionResult]:
    """Yield :func:`describe_lesions` one lesion at a time (see there)."""
    unknown = [name for name in keywords if name not in LesionKeywords.__annotations__]
    if unknown:
        raise TypeError(f"{function}() got an unexpected keyword argument {unknown[0]!r}")
    started = time.perf_counter()
    config = load_config(keywords.get("config"))
    source, mask = mask, mask if isinstance(mask, Mask) else read_mask(mask)
    image_name = _image_name(keywords.get("image"), mask, config)
    case_id = keywords.get("case_id")
    if case_id is None:
        case_id = Path(mask.source).name if mask.source and not mask.source.startswith("<") else ""
    labels = requested_labels(keywords.get("label"), mask.source)
    if labels is None:
        labels = config["labels"]
    if labels is None:
        _check_label_count(mask, config["max_labels"])
    columns = row_columns(config)
    shared = mask_diagnostics(source, mask, config)
    for raw, surfaces, spicules in lesion_surface_groups(mask, labels, config):
        provenance = {**shared, **lesion_diagnostics(raw, mask)}
        if provenance["diagnostics_lesion_voxels"] < config["min_voxels"]:
            row = _skipped_row(raw, config, columns, case_id=case_id, image=image_name)
        else:
            row = _lesion_row(
                raw,
                surfaces,
                config,
                case_id=case_id,
                image=image_name,
                started=started,
                spicules=spicules,
            )
        row.update(provenance)
        # The reader's notes on the file (e.g. a NIfTI's qform and sform disagree) come first.
        row["warnings"] = "; ".join(filter(None, [*mask.warnings, row["warnings"]]))
        row["elapsed_s"] = round(time.perf_counter() - started, 6)
        if set(row) != set(columns):  # a bug, never a user error: the header is the contract
            raise RuntimeError(
                f"row keys differ from row_columns: {sorted(set(row) ^ set(columns))}"
            )
        yield LesionResult(
            label=raw.label,
            component=raw.component,
            raw=raw,
            surfaces=surfaces,
            row={column: row[column] for column in columns},
            spicules=spicules,
        )
        started = time.perf_counter()


def describe_lesions(mask: Any, **keywords: Unpack[LesionKeywords]) -> list[LesionResult]:
    """Return one :class:`~lesioncurv.lesions.LesionResult` per lesion of a mask.

    Each holds the lesion's ``raw`` surface (the shape features' mesh), every
    configured surface with its per-vertex curvatures (the configuration's
    normals, weighting and methods) and the lesion's CSV row, exactly the row
    :func:`extract` gives. Every mesh and every curvature field is computed
    once. Parameters and errors are those of :func:`extract`, which needs
    less memory when only the rows are wanted (it holds one lesion's fields
    at a time, this function all of them).
    """
    return list(_lesion_results(mask, keywords, "describe_lesions"))


def extract(mask: Any, **keywords: Unpack[LesionKeywords]) -> list[dict[str, Any]]:
    """Return one flat dict per lesion of a mask: the CSV rows of :func:`row_columns`.

    These are the rows of :func:`describe_lesions`, made one lesion at a time.

    Parameters
    ----------
    mask : path, Mask, SimpleITK/nibabel image
        Anything :func:`lesioncurv.read_mask` accepts.
    label : int or sequence of int, optional, keyword-only
        Label(s) to describe, each once (numpy integers too; a float, even
        ``1.0``, is a LabelError); overrides the configuration's ``labels``. None
        (and no labels in the configuration) describes every nonzero label.
    config : mapping, path or None, keyword-only
        Extraction configuration (see :func:`lesioncurv.config.load_config`).
    image : path or image, optional, keyword-only
        The image the mask segments. Only its geometry is used: it must lie on
        the mask's voxel grid, else :class:`~lesioncurv.errors.MaskGeometryError`.
    case_id : str, optional, keyword-only
        Written in the ``case_id`` column (default: the mask file's name).

    Raises
    ------
    LesioncurvError
        Unreadable or invalid mask, image/mask mismatch, absent or empty label.
    """
    return [result.row for result in _lesion_results(mask, keywords, "extract")]
