"""``surface_from_mask``: from a label mask to one outward surface per lesion."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from functools import partial
from numbers import Integral
from typing import Any

import numpy as np
from scipy import ndimage

from lesioncurv.errors import LabelError, MeshError
from lesioncurv.options import Location, Options, parse_choice, parse_flag, parse_number, shown
from lesioncurv.read import Mask, read_mask
from lesioncurv.read.io import MaskSource
from lesioncurv.surface.canonical import canonicalise, crop_affine
from lesioncurv.surface.component_mesh import mesh_by_component
from lesioncurv.surface.conditioning import collapse_short_edges, remove_slivers
from lesioncurv.surface.modes import DEFAULT_SURFACE_MODE, SURFACE_MODES, mode_options
from lesioncurv.surface.topology import check_closed_manifold, signed_volume
from lesioncurv.surface.types import Surface

__all__ = ["COMPONENT_RULES", "integer_label", "surface_from_mask"]

#: How a label becomes lesions: "merge" one surface per label, "split" one per
#: connected component.
COMPONENT_RULES = ("merge", "split")

_CONNECTIVITY_NEIGHBOURS = {1: 6, 2: 18, 3: 26}
# Above this largest label value, find the labels by sorting instead of by
# one bounding box per possible value.
_MAX_LABEL_FOR_FIND_OBJECTS = 1 << 16


def _memory_order_view(labels: np.ndarray) -> tuple[np.ndarray, list[bool], np.ndarray]:
    """Return ``(view, flipped, view_axis_of)``: ``labels`` re-indexed in its memory order.

    numpy reductions and find_objects are an order of magnitude slower on
    views whose memory order is not C order (SimpleITK arrays transposed to
    (i, j, k), flipped canonical views), so whole-volume passes run on the
    permuted/flipped view that is C-ordered in memory: no copy either way.
    Original axis ``a`` is axis ``view_axis_of[a]`` of the view.
    """
    flipped = [stride < 0 for stride in labels.strides]
    unflipped = labels[tuple(slice(None, None, -1) if f else slice(None) for f in flipped)]
    order = np.argsort([-abs(stride) for stride in labels.strides], kind="stable")
    return unflipped.transpose(order), flipped, np.argsort(order)


def _nonzero_box(view: np.ndarray) -> tuple[int, tuple[slice, ...]]:
    """Return ``(largest label, bounding box of the nonzero voxels)`` of a C-ordered 3-D view.

    Two vectorised passes over the volume: the maximum across the slowest
    axis (a plane) and, within the plane's nonzero rectangle, the maximum of
    every slab. find_objects then only needs to scan that box.
    """
    plane = view.max(axis=0)
    largest = int(plane.max())
    if largest <= 0:
        return largest, tuple(slice(0, 0) for _ in range(3))
    rows = np.flatnonzero(plane.max(axis=1) > 0)
    columns = np.flatnonzero(plane.max(axis=0) > 0)
    box_1 = slice(int(rows[0]), int(rows[-1]) + 1)
    box_2 = slice(int(columns[0]), int(columns[-1]) + 1)
    slabs = np.flatnonzero(view[:, box_1, box_2].reshape(view.shape[0], -1).max(axis=1) > 0)
    return largest, (slice(int(slabs[0]), int(slabs[-1]) + 1), box_1, box_2)


def _to_original(
    box: tuple[slice, ...],
    offset: tuple[slice, ...],
    shape: tuple[int, ...],
    flipped: list[bool],
    view_axis_of: np.ndarray,
) -> tuple[slice, ...]:
    """Map a box of the cropped memory-order view back to the original array's indices."""
    result = []
    for axis, size in enumerate(shape):
        view_axis = int(view_axis_of[axis])
        start = int(box[view_axis].start) + int(offset[view_axis].start)
        stop = int(box[view_axis].stop) + int(offset[view_axis].start)
        result.append(slice(size - stop, size - start) if flipped[axis] else slice(start, stop))
    return tuple(result)


def _label_boxes(
    labels: np.ndarray, wanted: int | None, source: str
) -> dict[int, tuple[slice, ...]]:
    """Return the bounding box of every nonzero label (or of ``wanted`` only).

    The volume is scanned once (in memory order) for its largest label and the
    box holding every nonzero voxel; the per-label search runs in that box.
    """
    if labels.size == 0:
        raise LabelError(f"{source}: mask is empty (no nonzero label)")
    view, flipped, view_axis_of = _memory_order_view(labels)
    largest, nonzero = _nonzero_box(view)
    if wanted is not None and (wanted <= 0 or wanted > largest):
        raise LabelError(_absent_message(wanted, labels, source))
    if largest == 0:
        raise LabelError(f"{source}: mask is empty (no nonzero label)")
    crop = view[nonzero]

    def original(box: tuple[slice, ...]) -> tuple[slice, ...]:
        return _to_original(box, nonzero, labels.shape, flipped, view_axis_of)

    def index_box(index: tuple[np.ndarray, ...]) -> tuple[slice, ...]:
        return original(tuple(slice(int(i.min()), int(i.max()) + 1) for i in index))

    if wanted is not None:
        return {wanted: _wanted_box(crop, wanted, original, index_box, labels, source)}
    if largest <= _MAX_LABEL_FOR_FIND_OBJECTS:
        boxes = ndimage.find_objects(crop)
        return {value + 1: original(box) for value, box in enumerate(boxes) if box is not None}
    result = {}
    for value in np.unique(crop):
        if value != 0:
            result[int(value)] = index_box(np.nonzero(crop == value))
    return result


def _wanted_box(
    crop: np.ndarray,
    wanted: int,
    original: Callable[[tuple[slice, ...]], tuple[slice, ...]],
    index_box: Callable[[tuple[np.ndarray, ...]], tuple[slice, ...]],
    labels: np.ndarray,
    source: str,
) -> tuple[slice, ...]:
    """Return the box of one label in the nonzero crop (LabelError when it is absent)."""
    if wanted <= _MAX_LABEL_FOR_FIND_OBJECTS:
        box = ndimage.find_objects(crop, max_label=wanted)[wanted - 1]
        if box is None:
            raise LabelError(_absent_message(wanted, labels, source))
        return original(box)
    index = np.nonzero(np.equal(crop, wanted))
    if len(index[0]) == 0:
        raise LabelError(_absent_message(wanted, labels, source))
    return index_box(index)


def _absent_message(wanted: int, labels: np.ndarray, source: str) -> str:
    present = np.unique(labels)
    present = present[present != 0]
    shown = ", ".join(str(int(v)) for v in present[:20]) + (", ..." if len(present) > 20 else "")
    return f"{source}: label {wanted} is absent from the mask (labels present: {shown or 'none'})"


def _components(region: np.ndarray, connectivity: int) -> list[np.ndarray]:
    """Return the connected components of a binary region, largest first."""
    structure = ndimage.generate_binary_structure(3, connectivity)
    numbered, count = ndimage.label(region, structure=structure)
    if count == 1:
        return [region]
    sizes = np.bincount(numbered.reshape(-1), minlength=count + 1)[1:]
    # Stable sort: equal sizes keep the raster order of the canonical grid.
    order = np.argsort(-sizes, kind="stable") + 1
    return [numbered == value for value in order]


def _trim(region: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(cropped, start)``: ``region`` cut to the bounding box of its True voxels."""
    index = np.nonzero(region)
    start = np.array([int(i.min()) for i in index])
    stop = np.array([int(i.max()) + 1 for i in index])
    return region[tuple(slice(a, b) for a, b in zip(start, stop, strict=True))], start


@dataclass(frozen=True)
class _Lesion:
    """A lesion's voxels cut to their box, where the box lies, and which lesion it is."""

    region: np.ndarray
    region_affine: np.ndarray
    label: int
    component: int
    touches_border: bool


@dataclass(frozen=True)
class _Checked:
    """``surface_from_mask``'s options, validated (connectivity as an int)."""

    options: Options
    connectivity: int
    min_edge_fraction: float


_CALL = Location("surface_from_mask()")


def _checked_mode(mode: object) -> str:
    """Return ``mode`` if it is a key of SURFACE_MODES; ConfigError naming the choices else."""
    refused = "an unknown surface mode"
    return str(parse_choice(mode, _CALL.key("mode"), tuple(SURFACE_MODES), refused=refused))


def _checked_options(
    mode: object,
    options: Options | Mapping[str, Any] | None,
    components: object,
    connectivity: object,
    min_edge_fraction: object,
    validate: object,
) -> _Checked:
    """Return the validated options, once, before any mask is read; ConfigError else.

    The messages read as the configuration's: ``surface_from_mask(): 'connectivity'
    must be one of 1, 2, 3; got 5``.
    """
    parse_choice(components, _CALL.key("components"), COMPONENT_RULES)
    chosen_connectivity = parse_choice(
        connectivity, _CALL.key("connectivity"), tuple(_CONNECTIVITY_NEIGHBOURS)
    )
    fraction = parse_number(min_edge_fraction, _CALL.key("min_edge_fraction"), minimum=0.0)
    parse_flag(validate, _CALL.key("validate"))
    chosen = mode_options(_checked_mode(mode), options)
    return _Checked(chosen, int(chosen_connectivity), fraction)


def integer_label(label: object, source: str) -> int:
    """Return ``label`` as an int; LabelError unless it is an integer (numpy's too).

    A float is refused even when whole (``1.0``): a label is an identity, and
    a float there is a mistake upstream (an image's values, a mean). So is a
    boolean, although Python counts ``True`` as 1.
    """
    value = label.item() if isinstance(label, np.ndarray) and label.ndim == 0 else label
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise LabelError(f"{source}: label must be an integer, got {shown(label)}")
    return int(value)


def _lesions_of_label(
    labels: np.ndarray,
    affine: np.ndarray,
    box: tuple[slice, ...],
    value: int,
    components: str,
    connectivity: int,
    source: str,
) -> Iterator[tuple[_Lesion, str]]:
    """Yield each lesion of one label (the label, or each component) and how errors name it."""
    region = np.equal(labels[box], value)
    start = np.array([s.start for s in box])
    touches_border = bool(
        any(s.start == 0 or s.stop == n for s, n in zip(box, labels.shape, strict=True))
    )
    pieces = _components(region, connectivity) if components == "split" else [region]
    for number, piece in enumerate(pieces, start=1):
        piece_region, piece_start = _trim(piece)
        what = f"{source}: label {value}" + (f" component {number}" if len(pieces) > 1 else "")
        lesion = _Lesion(
            region=piece_region,
            region_affine=crop_affine(affine, start + piece_start),
            label=value,
            component=number if components == "split" else 0,
            touches_border=touches_border,
        )
        yield lesion, what


def _lesion_surface(
    lesion: _Lesion,
    *,
    mode: str,
    options: Options,
    connectivity: int,
    min_edge_length: float,
    validate: bool,
    source: str,
    what: str,
) -> Surface:
    """Return the world-space surface of one lesion (component by component, outward)."""
    affine = lesion.region_affine
    vertices, faces, info = mesh_by_component(
        lesion.region, affine, mode=mode, connectivity=connectivity, options=options
    )
    world = vertices @ affine[:3, :3].T + affine[:3, 3]
    if min_edge_length > 0:
        world, faces = collapse_short_edges(world, faces, min_length=min_edge_length)
    if np.linalg.det(affine[:3, :3]) < 0:
        # A reflected index→world map turns outward index faces inward.
        faces = np.ascontiguousarray(faces[:, ::-1])
    if mode != "raw":  # raw is IBSI's mesh as it is; the others are ours to condition
        world, faces = remove_slivers(world, faces)
    if validate:
        check_closed_manifold(world, faces, what=what)
        if not signed_volume(world, faces) > 0:
            raise MeshError(f"{what}: mesh has non-positive signed volume")
    return Surface(
        vertices=world,
        faces=faces,
        label=lesion.label,
        component=lesion.component,
        mode=mode,
        source=source,
        region=lesion.region,
        region_affine=affine,
        touches_border=lesion.touches_border,
        info={"connectivity": _CONNECTIVITY_NEIGHBOURS[connectivity], "world_frame": "LPS", **info},
    )


def surface_from_mask(
    mask: MaskSource,
    *,
    label: int | None = None,
    components: str = "merge",
    mode: str = DEFAULT_SURFACE_MODE,
    connectivity: int = 2,
    options: Options | Mapping[str, Any] | None = None,
    min_edge_fraction: float = 0.0,
    validate: bool = True,
) -> list[Surface]:
    """Return the outward-oriented closed surfaces of a mask's lesions, one per label or component.

    Parameters
    ----------
    mask : Mask or anything :func:`lesioncurv.read_mask` accepts
        The label mask.
    label : int, optional
        The label to mesh (a Python or numpy integer; a float, even ``1.0``, or
        a bool is refused). None (default) meshes every nonzero label.
    components : {"merge", "split"}
        "merge": one surface per label (which may have several closed sheets).
        "split": one surface per connected component of each label, largest
        first (``Surface.component`` = 1, 2, ...).
    mode : str
        A key of :data:`SURFACE_MODES`; default :data:`DEFAULT_SURFACE_MODE`.
        ``"raw"`` is marching cubes at 0.5 of the binary mask (IBSI's recipe).
    connectivity : {1, 2, 3}
        6, 18 or 26 neighbours: which voxels form one component and, in ``raw``
        mode, whether edge-sharing voxels are joined by a tube (2, 3) or not (1);
        corner-sharing voxels are never joined (docs/surfaces.md).
    options : the mode's options class (e.g. SdfGaussOptions), mapping or None
        Mode parameters in physical units; a mapping is validated into the
        mode's options class, missing keys take their defaults.
    min_edge_fraction : float
        Also collapse edges shorter than this fraction of the smallest spacing
        (0 = off; :func:`~lesioncurv.surface.conditioning.collapse_short_edges`).
    validate : bool
        Check every mesh is a closed oriented 2-manifold with positive volume
        (:class:`~lesioncurv.errors.MeshError` otherwise: that would be a bug).

    Returns
    -------
    list of Surface
        By label, then component; vertices world mm (LPS) float64, faces int64
        counter-clockwise seen from outside.

    Raises
    ------
    LabelError
        ``label`` is not an integer or is absent, or the mask has no nonzero voxel.
    ConfigError
        Unknown ``mode``, ``components`` or ``connectivity``, a negative or
        non-finite ``min_edge_fraction``, a ``validate`` that is not a bool, or
        a bad option; the message names the argument, its value and the choices.

    Notes
    -----
    Every component is meshed on its own crop in a content-chosen orientation,
    with the raw mesh's sheets and Euler characteristic, and level-set modes
    keep the voxel volume (docs/surfaces.md, "Faithful to the mask"). Flipped,
    permuted, reflected or zero-padded versions of one mask give mirrored or
    identical meshes.
    """
    checked = _checked_options(mode, options, components, connectivity, min_edge_fraction, validate)
    connectivity = checked.connectivity
    mask_object: Mask = read_mask(mask)
    source = mask_object.source
    labels, affine = canonicalise(mask_object.labels, mask_object.affine)
    boxes = _label_boxes(labels, None if label is None else integer_label(label, source), source)
    min_edge_length = checked.min_edge_fraction * float(mask_object.spacing.min())
    build = partial(_lesion_surface, mode=mode, options=checked.options, connectivity=connectivity)
    build = partial(build, min_edge_length=min_edge_length, validate=validate, source=source)
    return [
        build(lesion, what=what)
        for value in sorted(boxes)
        for lesion, what in _lesions_of_label(
            labels, affine, boxes[value], value, components, connectivity, source
        )
    ]
