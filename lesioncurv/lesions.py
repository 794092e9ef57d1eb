"""Stage 5 — the surfaces of every lesion of a mask, each with its curvatures, made once.

:func:`lesion_surfaces` meshes a mask once per configured surface and pairs the
meshes lesion by lesion with the ``raw`` surface (IBSI's mesh, the source of the
shape features), computing each named surface's per-vertex curvatures as the
lesion comes up. :class:`LesionResult` is one lesion of
:func:`lesioncurv.rows.describe_lesions`: those surfaces, their fields and the
lesion's CSV row, so that the row, the report and the ``mesh`` command all show
the same computation.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lesioncurv.curvature import curvatures
from lesioncurv.descriptors import DescriptorOptions, engine_methods
from lesioncurv.errors import LabelError
from lesioncurv.read import Mask
from lesioncurv.surface import SURFACE_MODES, Surface, surface_from_mask
from lesioncurv.surface.build import integer_label

__all__ = [
    "COMPACT_METHOD",
    "SHAPE_MODE",
    "SPICULE_SURFACE_NAME",
    "LesionResult",
    "NamedSurface",
    "configured_curvatures",
    "configured_surfaces",
    "curvature_methods",
    "lesion_surface_groups",
    "lesion_surfaces",
    "requested_labels",
]

SHAPE_MODE = "raw"  # IBSI's mesh recipe: marching cubes at 0.5 of the binary mask
#: The curvature method of the ``compact_*`` group (first surface and spicule surface).
COMPACT_METHOD = "triangular"
#: Name of :attr:`LesionResult.spicules`.
SPICULE_SURFACE_NAME = "spicules"


@dataclass(frozen=True, eq=False)
class NamedSurface:
    """One configured surface of a lesion and its per-vertex curvatures.

    Attributes
    ----------
    name : str
        The surface's name in the configuration (its columns' prefix).
    mode : str
        The surface mode that made it.
    surface : Surface or None
        The mesh; None when the mode lost this lesion (e.g. smoothing erased
        a tiny one), and then the row's columns of this surface are NaN.
    fields : dict of str to ndarray
        :func:`configured_curvatures` of ``surface`` (empty when it is None).
    """

    name: str
    mode: str
    surface: Surface | None
    fields: dict[str, np.ndarray]


@dataclass(frozen=True, eq=False)
class LesionResult:
    """Everything computed for one lesion: its surfaces, their curvatures and its CSV row.

    Attributes
    ----------
    label, component : int
        Which lesion (as in :class:`~lesioncurv.surface.Surface`).
    raw : Surface
        The ``raw`` surface (IBSI's recipe) the ``shape_*`` features come from.
    surfaces : tuple of NamedSurface
        The configured surfaces, in the configuration's order. A surface whose
        mode is ``raw`` without options is ``raw`` itself, not a second mesh.
    row : dict
        The lesion's row, columns in the order of :func:`lesioncurv.rows.row_columns`.
    spicules : NamedSurface or None
        The surface of the row's ``compact_*`` spicule columns (the configuration's
        ``spicule_surface`` mode, named ``spicules``) with its triangular
        curvature; it is ``raw`` or a configured surface when one has that mode
        with its default options.
    """

    label: int
    component: int
    raw: Surface
    surfaces: tuple[NamedSurface, ...]
    row: dict[str, Any]
    spicules: NamedSurface | None = None

    def surface(self, name: str) -> NamedSurface:
        """Return the configured surface called ``name``.

        Raises
        ------
        KeyError
            No configured surface has that name.
        """
        for named in self.surfaces:
            if named.name == name:
                return named
        raise KeyError(f"no surface named {name!r}; have {[s.name for s in self.surfaces]}")


def requested_labels(label: object, source: str) -> list[int] | None:
    """Return the labels a ``label=`` argument asks for: None (every label) or distinct ints.

    ``label`` is None, an integer (numpy's too) or a sequence or 1-D array of
    them. Anything else — a float even when whole, a bool, a string, an empty
    list, a label listed twice (it would give two identical rows) — is a
    :class:`~lesioncurv.errors.LabelError` naming ``source``.
    """
    if label is None:
        return None
    many = isinstance(label, np.ndarray) and label.ndim == 1
    if not many and (isinstance(label, str | bytes) or not isinstance(label, Sequence)):
        return [integer_label(label, source)]
    labels = [integer_label(item, source) for item in label]  # type: ignore[attr-defined]
    if not labels:
        raise LabelError(f"{source}: label is an empty list (None describes every label)")
    repeated = sorted(value for value, count in Counter(labels).items() if count > 1)
    if repeated:
        raise LabelError(
            f"{source}: label lists {', '.join(map(str, repeated))} more than once "
            "(each would give the same row again)"
        )
    return labels


def curvature_methods(config: Mapping[str, Any]) -> list[str]:
    """Return the :func:`~lesioncurv.curvatures` methods a configuration's descriptors need.

    The ``compact_*`` group reads the first surface's triangular fields, so
    ``triangular`` is always among them (and alone with ``descriptor_set: compact``).
    """
    if config.get("descriptor_set", "full") == "compact":
        return [COMPACT_METHOD]
    descriptors = {key: config[key] for key in DescriptorOptions.option_keys()}
    return sorted({*engine_methods(DescriptorOptions.from_mapping(descriptors)), COMPACT_METHOD})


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
    """Return :func:`~lesioncurv.curvatures` of a surface with a configuration's options.

    ``methods`` None computes every method; :func:`lesion_surfaces` passes
    :func:`curvature_methods` of the configuration.
    """
    return curvatures(
        surface.vertices,
        surface.faces,
        normals=config["normals"],
        weighting=config["weighting"],
        normal_iterations=config["normal_iterations"],
        methods=methods,
    )


def _lesion_key(surface: Surface) -> tuple[int, int]:
    return (surface.label, surface.component)


def _meshed_surfaces(
    mask: Mask, labels: list[int] | None, config: Mapping[str, Any], raw_surfaces: list[Surface]
) -> list[tuple[Mapping[str, Any], dict[tuple[int, int], Surface]]]:
    """Return each configured surface entry with its meshes by lesion (raw reused)."""
    meshed: list[tuple[Mapping[str, Any], dict[tuple[int, int], Surface]]] = []
    for entry in config["surfaces"]:
        if entry["mode"] == SHAPE_MODE and not entry["options"]:
            found = raw_surfaces
        else:
            found = configured_surfaces(mask, labels, config, entry["mode"], entry["options"])
        meshed.append((entry, {_lesion_key(surface): surface for surface in found}))
    return meshed


def _spicule_meshes(
    mask: Mask,
    labels: list[int] | None,
    config: Mapping[str, Any],
    raw_surfaces: list[Surface],
    meshed: list[tuple[Mapping[str, Any], dict[tuple[int, int], Surface]]],
) -> tuple[dict[tuple[int, int], Surface], int | None]:
    """Return the spicule surface's meshes by lesion and the index of the configured
    surface they are (None: meshed for it, or ``raw``)."""
    mode = config["spicule_surface"]
    defaults = SURFACE_MODES[mode].options().to_mapping()
    for index, (entry, by_key) in enumerate(meshed):
        if entry["mode"] == mode and dict(entry["options"]) == defaults:
            return by_key, index
    if mode == SHAPE_MODE:
        return {_lesion_key(surface): surface for surface in raw_surfaces}, None
    found = configured_surfaces(mask, labels, config, mode, {})
    return {_lesion_key(surface): surface for surface in found}, None


def _named_surfaces(
    raw: Surface,
    meshed: list[tuple[Mapping[str, Any], dict[tuple[int, int], Surface]]],
    config: Mapping[str, Any],
    methods: list[str],
) -> tuple[NamedSurface, ...]:
    named = []
    for entry, by_key in meshed:
        surface = by_key.get(_lesion_key(raw))
        fields = {} if surface is None else configured_curvatures(surface, config, methods=methods)
        named.append(NamedSurface(entry["name"], entry["mode"], surface, fields))
    return tuple(named)


def lesion_surface_groups(
    mask: Mask, labels: list[int] | None, config: Mapping[str, Any], *, spicules: bool = True
) -> Iterator[tuple[Surface, tuple[NamedSurface, ...], NamedSurface | None]]:
    """Yield ``(raw surface, named surfaces, spicule surface)`` of each lesion.

    As :func:`lesion_surfaces`, with the spicule surface
    (:attr:`LesionResult.spicules`, its triangular fields computed) third:
    None when ``spicules`` is false or its mode lost the lesion.
    """
    raw_surfaces = configured_surfaces(mask, labels, config, SHAPE_MODE, {})
    meshed = _meshed_surfaces(mask, labels, config, raw_surfaces)
    spicule_meshes: dict[tuple[int, int], Surface] = {}
    shared = None
    if spicules:
        spicule_meshes, shared = _spicule_meshes(mask, labels, config, raw_surfaces, meshed)
    methods = curvature_methods(config)
    for raw in raw_surfaces:
        named = _named_surfaces(raw, meshed, config, methods)
        surface = spicule_meshes.get(_lesion_key(raw))
        found = None
        if surface is not None:
            fields = (
                named[shared].fields
                if shared is not None
                else configured_curvatures(surface, config, methods=[COMPACT_METHOD])
            )
            found = NamedSurface(SPICULE_SURFACE_NAME, config["spicule_surface"], surface, fields)
        yield raw, named, found


def lesion_surfaces(
    mask: Mask, labels: list[int] | None, config: Mapping[str, Any]
) -> Iterator[tuple[Surface, tuple[NamedSurface, ...]]]:
    """Yield ``(raw surface, named surfaces)`` of each lesion of ``labels`` (None: every label).

    The mask is meshed once per configured surface up front (a configured
    ``raw`` surface without options reuses the raw meshes); each lesion's
    curvatures are computed when it is yielded, so a caller that keeps only
    rows holds one lesion's fields at a time.
    """
    for raw, named, _ in lesion_surface_groups(mask, labels, config, spicules=False):
        yield raw, named
