"""Surface modes: how a binary lesion becomes a triangle mesh.

Every mode returns a closed, outward-oriented 2-manifold in the index frame of
the lesion's cropped region; :func:`lesioncurv.surface.surface_from_mask` maps
it to world coordinates. Parameters are physical (mm), never tuned to a case.

Each mode declares its options as a typed class (:class:`SdfGaussOptions`, ...):
defaults, bounds and a one-line doc per option. :data:`SURFACE_MODES` describes
the modes (name, summary, options class); :func:`mode_options` validates a
mapping into a mode's options.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from numba import njit

from lesioncurv.errors import ConfigError
from lesioncurv.options import AUTO, Options, choice, flag, integer, number
from lesioncurv.surface.conditioning import clear_level_in_place
from lesioncurv.surface.gradient import node_gradient
from lesioncurv.surface.levelset import (
    INTERPOLATION_ORDERS,
    distance_to_background,
    fine_factors,
    signed_distance,
    smoothed_fine_field,
    upsample,
)
from lesioncurv.surface.marching import binary_surface, level_set_surface
from lesioncurv.surface.morphology import thin_pieces
from lesioncurv.surface.regularize import (
    against_field,
    centroidal_relaxation,
    field_normals,
    flip_edges,
    keep_field_orientation,
    smooth_vertices,
    spline_projection,
)
from lesioncurv.surface.remesh import FieldSampler, relax_onto_level_set
from lesioncurv.surface.smoothing import taubin_smooth
from lesioncurv.surface.topology import signed_volume, surface_area

__all__ = [
    "DEFAULT_SURFACE_MODE",
    "MAX_AUTO_NODES_PER_VOXEL",
    "SURFACE_MODES",
    "LevelSetOptions",
    "RawOptions",
    "SdfGaussDetailOptions",
    "SdfGaussOptions",
    "SdfGaussSpiculesOptions",
    "SdfOptions",
    "SurfaceMode",
    "TaubinOptions",
    "auto_fine_spacing",
    "mode_options",
    "run_mode",
]

MeshResult = tuple[np.ndarray, np.ndarray, dict[str, object]]
#: A smooth body on the fine grid and how to unite details with it (None: none).
BodyAndDetail = tuple[np.ndarray, Callable[[np.ndarray], np.ndarray] | None]
#: Meshes a fine field: (field, fine spacing, node clearance mm, relaxation sweeps) -> mesh.
ZeroSet = Callable[[np.ndarray, np.ndarray, float, float], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class SurfaceMode:
    """A named way of meshing a lesion: one-line summary and its typed options class."""

    name: str
    summary: str
    options: type[Options]

    @property
    def defaults(self) -> dict[str, Any]:
        """Return the mode's default options as plain values."""
        return self.options().to_mapping()


def _raw(region: np.ndarray, spacing: np.ndarray, *, connectivity: int) -> MeshResult:
    """Return the level-0.5 marching-cubes mesh of the binary region (the paper's setting)."""
    padded = np.pad(region, 1)
    vertices, faces = binary_surface(padded, join_edge_neighbours=connectivity >= 2)
    return vertices - 1.0, faces, {}


#: ``fine_spacing_mm: auto`` never puts more fine-grid nodes than this into one
#: voxel. One thick axis stays below it (0.1 × 0.1 × 4 mm is 40); two thick axes
#: multiplied it (a 5 mm ball at 5 × 0.05 × 1 mm: 100 × 1 × 20 = 2000 nodes per
#: voxel, 400,000 triangles and minutes per surface).
MAX_AUTO_NODES_PER_VOXEL = 64


def auto_fine_spacing(spacing: np.ndarray) -> float:
    """Return the fine grid's node spacing for ``fine_spacing_mm: auto``, in mm.

    The smallest voxel spacing, so that slices are interpolated to the in-plane
    resolution, unless the refinement would then put more than
    :data:`MAX_AUTO_NODES_PER_VOXEL` nodes into a voxel: then the smallest
    spacing that does not (found by bisection; the node count only falls as the
    spacing grows).
    """
    spacing = np.asarray(spacing, dtype=np.float64)

    def nodes_per_voxel(target: float) -> int:
        return int(np.prod(fine_factors(spacing, target)))

    low, high = float(spacing.min()), float(spacing.max())
    if nodes_per_voxel(low) <= MAX_AUTO_NODES_PER_VOXEL:
        return low
    for _ in range(60):  # to well below a micrometre
        middle = 0.5 * (low + high)
        if nodes_per_voxel(middle) <= MAX_AUTO_NODES_PER_VOXEL:
            high = middle
        else:
            low = middle
    return high


def _auto(value: float | str, fallback: float) -> float:
    """Return ``value``, or ``fallback`` when it is ``"auto"`` (derive it from the spacing)."""
    return float(fallback) if value == AUTO else float(value)


# A smoothed field that keeps less than this fraction of the voxel volume has
# erased the lesion rather than smoothed it.
_MIN_KEPT_VOLUME_FRACTION = 0.25


def _keeps_volume(field: np.ndarray, fine_spacing: np.ndarray, voxel_volume: float) -> bool:
    """Return True when the region ``field > 0`` holds a fair share of the lesion's voxel volume."""
    kept = np.count_nonzero(field > 0) * float(np.prod(fine_spacing))
    return kept >= _MIN_KEPT_VOLUME_FRACTION * voxel_volume


class _LesionFields:
    """The padded lesion and the fields made from it, each computed once and only when asked for."""

    def __init__(
        self, padded: np.ndarray, spacing: np.ndarray, factors: np.ndarray, order: int
    ) -> None:
        self.padded = padded
        self.spacing = spacing
        self.factors = factors
        self.fine_spacing = spacing / factors
        self.order = order
        # The inside EDT is both half of the signed distance and the depth the
        # spicule top-hat opens with: compute it once.
        self.depth = distance_to_background(padded, spacing)
        self.distance = signed_distance(padded, spacing, inside=self.depth)
        self._fine: np.ndarray | None = None

    def fine(self) -> np.ndarray:
        """Return the unsmoothed signed distance interpolated onto the fine grid."""
        if self._fine is None:
            self._fine = upsample(self.distance, self.factors, order=self.order)
        return self._fine


def _zero_set_surface(field: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return ``level_set_surface(field, level=0.0)``, scanning only the cubes that can hold it.

    The smoothing margin leaves most of the fine grid far outside; marching
    cubes over the box of the inside nodes plus one node gives the same
    vertices and faces in the same order (no other cube has a sign change).
    """
    lowest, highest = _positive_box(field)
    if lowest[0] > highest[0]:
        return level_set_surface(field, level=0.0)  # nothing inside
    start = np.maximum(lowest - 1, 0)
    stop = np.minimum(highest + 2, field.shape)
    box = tuple(slice(int(a), int(b)) for a, b in zip(start, stop, strict=True))
    vertices, faces = level_set_surface(field[box], level=0.0)
    return vertices + start.astype(np.float64), faces


def _positive_box(field: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the lowest and highest index per axis of the nodes where ``field > 0``
    (``lowest = field.shape``, ``highest = -1`` when there are none).

    numpy, not a compiled kernel: as fast on a 512 × 512 × 300 grid (one
    comparison pass, then reductions of its planes; the last axis only within
    the rows found) and nothing to compile.
    """
    lowest = np.array(field.shape, dtype=np.int64)
    highest = np.full(3, -1, dtype=np.int64)
    inside = np.greater(field, 0.0)
    rows = np.any(inside, axis=2)
    i = np.flatnonzero(np.any(rows, axis=1))
    if i.size == 0:
        return lowest, highest
    j = np.flatnonzero(np.any(rows, axis=0))
    k = np.flatnonzero(np.any(inside[i[0] : i[-1] + 1, j[0] : j[-1] + 1], axis=(0, 1)))
    lowest[:] = i[0], j[0], k[0]
    highest[:] = i[-1], j[-1], k[-1]
    return lowest, highest


#: The level is found when the zero-set volume is this close to the target (relative).
_VOLUME_TOLERANCE = 1e-3
_VOLUME_ITERATIONS = 4
_RELAXED_VOLUME_TOLERANCE = 5e-3


def _volume_level(
    field_at: Callable[[float], np.ndarray],
    fine_spacing: np.ndarray,
    *,
    target: float,
    max_shift: float,
) -> float:
    """Return the level ``c`` whose field ``field_at(c) > 0`` encloses ``target`` mm³ (to 0.1 %).

    Smoothing and interpolation move a distance field's zero set a little
    inwards; shifting the smooth body's level moves it back along the normals
    everywhere at once (a distance-like field: dV/dc = −area). Newton steps on
    marching-cubes volumes, the shift bounded by ``max_shift`` (half the largest
    voxel spacing, a voxel's own uncertainty).
    """
    level = 0.0
    for _ in range(_VOLUME_ITERATIONS):
        vertices, faces = _zero_set_surface(field_at(level))
        if len(faces) == 0:
            return 0.0
        points = vertices * fine_spacing
        error = signed_volume(points, faces) - target
        if abs(error) <= _VOLUME_TOLERANCE * target:
            break
        area = surface_area(points, faces)
        level = float(np.clip(level + error / area, -max_shift, max_shift))
    return level


def _shifted(
    body: np.ndarray, combine: Callable[[np.ndarray], np.ndarray] | None, level: float
) -> np.ndarray:
    """Return a fresh float64 field: the body lowered by ``level``, then its details united."""
    field = body - level
    if combine is not None:
        field = combine(field)
    return np.ascontiguousarray(field, dtype=np.float64)


def _relaxed_zero_set(
    field: np.ndarray, fine_spacing: np.ndarray, clearance: float, relax_iterations: float
) -> tuple[np.ndarray, np.ndarray]:
    """Return the zero set of ``field`` (modified in place), relaxed onto the level set."""
    clear_level_in_place(field, level=0.0, clearance=clearance)
    vertices, faces = _zero_set_surface(field)
    return _relaxed(vertices, faces, FieldSampler(field), fine_spacing, relax_iterations), faces


def _relaxed(
    vertices: np.ndarray,
    faces: np.ndarray,
    sampler: FieldSampler,
    fine_spacing: np.ndarray,
    relax_iterations: float,
) -> np.ndarray:
    """Return the vertices relaxed onto the sampler's zero set (as given if it moved the shape)."""
    if relax_iterations > 0:
        relaxed = relax_onto_level_set(
            vertices,
            faces,
            sampler,
            iterations=int(relax_iterations),
            metric=fine_spacing,
        )
        # Safety net: relaxation must even out triangles, not change the shape.
        before = signed_volume(vertices * fine_spacing, faces)
        after = signed_volume(relaxed * fine_spacing, faces)
        if after > 0 and abs(after - before) <= 0.1 * abs(before):
            vertices = relaxed
    return vertices


def _regular_zero_set(
    field: np.ndarray,
    fine_spacing: np.ndarray,
    clearance: float,
    relax_iterations: float,
    *,
    edge_flips: bool,
    projection_order: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Return :func:`_relaxed_zero_set`'s mesh with regular triangles on a smooth zero set.

    ``edge_flips``: valence and Delaunay flips guided by the field normal,
    then the relaxation again on the new fans and a centroidal one (not at
    tips);
    ``projection_order`` 3: the vertices are moved onto a level set of the
    field's cubic spline, not the trilinear zero set
    (:mod:`lesioncurv.surface.regularize`; docs/surfaces.md, "Mesh
    conditioning").
    """
    vertices, faces = _relaxed_zero_set(field, fine_spacing, clearance, relax_iterations)
    if len(faces) == 0:
        return vertices, faces
    sampler = FieldSampler(field)
    normals = field_normals(sampler, vertices, fine_spacing)
    if against_field(vertices * fine_spacing, faces, normals).any():
        return vertices, faces  # a fold of marching cubes: regularising would spread it
    if edge_flips:
        faces, flipped = flip_edges(vertices * fine_spacing, faces, normals)
        if flipped:
            relaxed = _relaxed(vertices, faces, sampler, fine_spacing, relax_iterations)
            # A second relaxation would pull spicule tips in: smooth parts only.
            smooth = smooth_vertices(faces, normals, len(vertices))
            relaxed[~smooth] = vertices[~smooth]
            vertices = keep_field_orientation(
                vertices, relaxed, faces, fine_spacing, vertex_normals=normals
            )
            near_tip = np.zeros(len(vertices), dtype=bool)
            near_tip[faces[(~smooth[faces]).any(axis=1)].reshape(-1)] = True
            vertices = centroidal_relaxation(
                sampler, vertices, faces, fine_spacing, vertex_normals=normals, movable=~near_tip
            )
    if projection_order == 3:
        vertices = spline_projection(field, vertices, faces, fine_spacing, vertex_normals=normals)
    return vertices, faces


def _level_set_mesh(
    region: np.ndarray,
    spacing: np.ndarray,
    *,
    fine_spacing_mm: float | str,
    spread_mm: float,
    interpolation_order: int,
    node_clearance: float,
    relax_iterations: int,
    shape_field: Callable[[_LesionFields], BodyAndDetail],
    zero_set: ZeroSet = _relaxed_zero_set,
) -> MeshResult:
    """Return the zero-set mesh of a field built from the region's signed distance on a finer grid.

    ``shape_field(fields)`` returns the smooth body to mesh on the fine grid
    (interpolated signed distance, smoothed etc.) and the function that unites
    it with the unsmoothed details (None: no details). The body's level is
    shifted until the mesh keeps the mask's voxel volume; details are not, so
    a thin spicule is never thinned by the shift. ``zero_set`` meshes a
    field: :func:`_relaxed_zero_set`'s signature.
    """
    target = _auto(fine_spacing_mm, auto_fine_spacing(spacing))
    factors = fine_factors(spacing, target)
    fine_spacing = spacing / factors
    # Enough background that the smoothed zero set cannot reach the border.
    pad = 2 + np.ceil(3.0 * spread_mm / spacing).astype(np.int64)
    padded = np.pad(region, [(int(p), int(p)) for p in pad])
    fields = _LesionFields(padded, spacing, factors, int(interpolation_order))
    body, combine = shape_field(fields)
    voxel_volume = float(np.count_nonzero(region) * np.prod(spacing))
    # If smoothing erased (nearly) the whole lesion — it is thinner than the
    # smoothing length everywhere — mesh the unsmoothed distance instead.
    fallback = not _keeps_volume(_shifted(body, combine, 0.0), fine_spacing, voxel_volume)
    if fallback:
        body, combine = fields.fine(), None

    def field_at(level: float) -> np.ndarray:
        field = _shifted(body, combine, level)
        # Keep the border outside whatever the smoothing and the shift did.
        outside = -fine_spacing.min()
        for axis in range(3):
            edge = np.take(field, [0, -1], axis=axis)
            index = [slice(None)] * 3
            index[axis] = [0, -1]  # type: ignore[call-overload]
            field[tuple(index)] = np.minimum(edge, outside)
        return field

    max_shift = 0.5 * float(spacing.max())
    level = _volume_level(field_at, fine_spacing, target=voxel_volume, max_shift=max_shift)
    clearance = node_clearance * fine_spacing.min()
    vertices, faces = zero_set(field_at(level), fine_spacing, clearance, relax_iterations)
    # Relaxation moves small lesions' vertices inwards a little (chords of a
    # curved level set): one more Newton step on the relaxed mesh when it shows.
    points = vertices * fine_spacing
    error = signed_volume(points, faces) - voxel_volume if len(faces) else 0.0
    if abs(error) > _RELAXED_VOLUME_TOLERANCE * voxel_volume:
        level = float(np.clip(level + error / surface_area(points, faces), -max_shift, max_shift))
        vertices, faces = zero_set(field_at(level), fine_spacing, clearance, relax_iterations)
    info: dict[str, object] = {
        "fine_spacing_mm": fine_spacing.tolist(),
        "refinement": factors.tolist(),
        "fell_back_to_unsmoothed": fallback,
        "volume_level_mm": float(level),
    }
    return vertices / factors - pad, faces, info


def _sdf(
    region: np.ndarray,
    spacing: np.ndarray,
    *,
    connectivity: int,
    fine_spacing_mm: float | str,
    interpolation_order: int,
    node_clearance: float,
    relax_iterations: int,
) -> MeshResult:
    """Signed distance interpolated between slices (shape-based interpolation), no smoothing.

    ``connectivity`` is not used: a level set's topology is the field's.
    """
    return _level_set_mesh(
        region,
        spacing,
        fine_spacing_mm=fine_spacing_mm,
        spread_mm=0.0,
        interpolation_order=int(interpolation_order),
        node_clearance=node_clearance,
        relax_iterations=relax_iterations,
        shape_field=lambda fields: (fields.fine(), None),
    )


def _sdf_gauss(
    region: np.ndarray,
    spacing: np.ndarray,
    *,
    connectivity: int,
    sigma_mm: float | str,
    shrinkage_correction: float,
    fine_spacing_mm: float | str,
    detail_margin: float = 0.0,
    thin_width_mm: float = 0.0,
    min_length_mm: float | str = AUTO,
    edge_flips: bool = False,
    projection_order: int = 1,
    interpolation_order: int,
    node_clearance: float,
    relax_iterations: int,
) -> MeshResult:
    """Signed distance on the fine grid smoothed by an isotropic Gaussian of ``sigma_mm``.

    ``connectivity`` is not used (see :func:`_sdf`). ``edge_flips`` and
    ``projection_order`` (``sdf_gauss_spicules`` only): see
    :func:`_regular_zero_set`.
    """
    # Never smooth over more than half the lesion's equivalent radius.
    equivalent_radius = (3.0 * np.count_nonzero(region) * np.prod(spacing) / (4.0 * np.pi)) ** (
        1 / 3
    )
    sigma = min(_auto(sigma_mm, 0.5 * spacing.max()), 0.5 * equivalent_radius)

    def smooth(fields: _LesionFields) -> BodyAndDetail:
        # Smoothing a distance field moves its zero set inward by σ²H
        # (φ_σ ≈ φ + σ²/2·Δφ and Δφ = -2H): the first-order term is subtracted.
        smoothed = smoothed_fine_field(
            fields.distance,
            fields.factors,
            order=fields.order,
            widths=[sigma / s for s in fields.fine_spacing],
            fine_spacing=fields.fine_spacing,
            laplacian_weight=float(shrinkage_correction) * 0.5 * sigma**2,
        )
        if detail_margin > 0:
            unsmoothed = fields.fine()
            return smoothed, lambda body: _keep_detail(
                body, unsmoothed, spacing, fields.fine_spacing, detail_margin
            )
        if thin_width_mm > 0:
            length = _auto(min_length_mm, max(2.0, 1.5 * float(spacing.max())))
            thin = _thin_protrusions(
                fields.padded, spacing, width=thin_width_mm, min_length=length, depth=fields.depth
            )
            if thin.any():
                # The protrusions' own distance, unsmoothed, united with the body.
                detail = upsample(
                    signed_distance(thin, spacing), fields.factors, order=fields.order
                )
                return smoothed, lambda body: np.maximum(body, detail)
        return smoothed, None

    mesh = _level_set_mesh(
        region,
        spacing,
        fine_spacing_mm=fine_spacing_mm,
        spread_mm=sigma,
        interpolation_order=int(interpolation_order),
        node_clearance=node_clearance,
        relax_iterations=relax_iterations,
        shape_field=smooth,
        zero_set=(
            partial(
                _regular_zero_set,
                edge_flips=bool(edge_flips),
                projection_order=int(projection_order),
            )
            if edge_flips or projection_order != 1
            else _relaxed_zero_set
        ),
    )
    return mesh[0], mesh[1], {**mesh[2], "sigma_mm": float(sigma)}


def _thin_protrusions(
    region: np.ndarray,
    spacing: np.ndarray,
    *,
    width: float,
    min_length: float,
    depth: np.ndarray | None = None,
) -> np.ndarray:
    """Return the voxels of protrusions thinner than ``width`` and longer than ``min_length`` (mm).

    A morphological top-hat with an exact anisotropic ball (both steps by
    Euclidean distance transforms with ``sampling=spacing``): the opening of
    radius ``width / 2`` keeps the body; what it removes is thin. Of that, only
    connected pieces reaching at least ``min_length`` beyond the opened body
    count as spicules — the staircase corners a smooth body leaves are shorter.
    The kept pieces are grown ``width / 2`` into the body so that they overlap
    the smoothed body they will be united with. ``depth``, when given, is the
    already computed EDT of ``region``.
    """
    radius = 0.5 * width
    pieces = thin_pieces(region, spacing, radius_mm=radius, inside=depth)
    if pieces.n_pieces == 0:
        return np.zeros_like(region)
    # Lookup table instead of np.isin: label -> kept.
    kept_label = np.concatenate([[False], pieces.reach >= min_length])
    kept = kept_label[pieces.labels]
    if not kept.any():
        return kept
    near = distance_to_background(~kept, spacing) <= radius
    return kept | (near & region)


def _keep_detail(
    smoothed: np.ndarray,
    unsmoothed: np.ndarray,
    spacing: np.ndarray,
    fine_spacing: np.ndarray,
    margin: float,
) -> np.ndarray:
    """Return the union of the smoothed object and the unsmoothed one eroded by a voxel margin.

    Smoothing erases anything thinner than σ — spicules included. The
    unsmoothed signed distance, eroded by ``margin`` times the voxel's half
    extent along the local normal (``0.5·Σ|n_a|·s_a``, the most a staircase
    corner sticks out of the surface it samples), lies inside the smooth body wherever
    the body is smooth, but still covers a spicule that is wider than the
    margin: the union (pointwise max) keeps the spicule and the smooth body.
    """
    # One compiled pass over the fine grid instead of np.gradient's three
    # volumes and their normalised stack (same formulas, same order).
    unsmoothed = np.ascontiguousarray(unsmoothed, dtype=np.float64)
    result = np.empty_like(unsmoothed)  # here: an allocation in a kernel is compiled code
    _detail_union(
        np.ascontiguousarray(smoothed, dtype=np.float64),
        unsmoothed,
        np.asarray(spacing, dtype=np.float64),
        np.asarray(fine_spacing, dtype=np.float64),
        float(margin),
        0.25 * float(fine_spacing.min()),
        result,
    )
    return result


@njit(cache=True, error_model="numpy")
def _detail_union(
    smoothed: np.ndarray,
    unsmoothed: np.ndarray,
    spacing: np.ndarray,
    fine_spacing: np.ndarray,
    margin: float,
    width: float,
    result: np.ndarray,
) -> None:
    """Write the smooth maximum of ``smoothed`` and the eroded ``unsmoothed`` to ``result``
    (see _keep_detail).

    Per node: the unsmoothed field's own normal (its gradient, normalised —
    across a spicule, not along the body), the support function of the voxel
    box along it (``0.5·Σ|n_a|·s_a``: how far a voxel corner reaches), the
    eroded field, and a polynomial smooth maximum ``width`` wide (no crease
    where body and spicule meet, so relaxation cannot fold it).
    """
    nx, ny, nz = unsmoothed.shape
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                g0, g1, g2 = node_gradient(
                    unsmoothed, i, j, k, fine_spacing[0], fine_spacing[1], fine_spacing[2]
                )
                norm = max(np.sqrt(g0 * g0 + g1 * g1 + g2 * g2), 1e-12)
                half_extent = 0.5 * (
                    abs(g0 / norm) * spacing[0]
                    + abs(g1 / norm) * spacing[1]
                    + abs(g2 / norm) * spacing[2]
                )
                detail = unsmoothed[i, j, k] - margin * half_extent
                body = smoothed[i, j, k]
                blend = min(max(0.5 + 0.5 * (body - detail) / width, 0.0), 1.0)
                result[i, j, k] = detail + blend * (body - detail) + width * blend * (1.0 - blend)


def _taubin(
    region: np.ndarray,
    spacing: np.ndarray,
    *,
    connectivity: int,
    smoothing_mm: float | str,
) -> MeshResult:
    """Raw mesh smoothed by Taubin λ|μ steps, each vertex kept within half a voxel of its start."""
    vertices, faces, _info = _raw(region, spacing, connectivity=connectivity)
    length = _auto(smoothing_mm, spacing.max())
    world = vertices * spacing
    smoothed = taubin_smooth(
        world, faces, smoothing_mm=length, lower=world - 0.5 * spacing, upper=world + 0.5 * spacing
    )
    return smoothed / spacing, faces, {"smoothing_mm": float(length)}


@dataclass(frozen=True)
class RawOptions(Options):
    """The ``raw`` mode has no options."""


@dataclass(frozen=True)
class LevelSetOptions(Options):
    """Options of every level-set mode: the fine grid, its interpolation and the mesh clean-up."""

    fine_spacing_mm: float | str = number(
        AUTO,
        "node spacing of the fine grid in mm, ≥ 0.05 (the grid holds (extent / spacing)³ nodes); "
        "auto: the smallest voxel spacing, or coarser where that would put more than 64 nodes "
        "into one voxel",
        minimum=0.05,
        maximum=20.0,
        auto=True,
    )
    interpolation_order: int = choice(
        3,
        INTERPOLATION_ORDERS,
        "slice interpolation of the signed distance: 3 not-a-knot cubic spline, 1 linear",
    )
    node_clearance: float = number(
        0.001,
        "grid values within this fraction of the fine spacing of the zero level are pushed off "
        "it (no sliver triangles), in [0, 0.1]; 0: off",
        minimum=0.0,
        maximum=0.1,
    )
    relax_iterations: int = integer(
        10,
        "tangential relaxation sweeps that even out the triangles on the zero set, 0-100; 0: off",
        minimum=0,
        maximum=100,
    )


@dataclass(frozen=True)
class SdfOptions(LevelSetOptions):
    """Options of the ``sdf`` mode (those of every level-set mode)."""


@dataclass(frozen=True)
class SdfGaussOptions(LevelSetOptions):
    """Options of the ``sdf_gauss`` mode: the level-set ones and the Gaussian."""

    sigma_mm: float | str = number(
        3.0,
        "Gaussian σ in mm, in (0, 50], never more than half the lesion's equivalent radius; "
        "auto: half the largest voxel spacing",
        above=0.0,
        maximum=50.0,
        auto=True,
    )
    shrinkage_correction: float = number(
        1.0,
        "multiple of the first-order shrinkage σ²/2·Δφ added back, in [0, 2] (1: a sphere keeps "
        "its radius; 0: none)",
        minimum=0.0,
        maximum=2.0,
    )


@dataclass(frozen=True)
class SdfGaussDetailOptions(SdfGaussOptions):
    """Options of the ``sdf_gauss_detail`` mode: those of ``sdf_gauss`` and the detail margin."""

    detail_margin: float = number(
        1.25,
        "erosion of the unsmoothed distance in voxel half-extents along the normal, in (0, 10]: "
        "spicules wider than it are kept",
        above=0.0,
        maximum=10.0,
    )


@dataclass(frozen=True)
class SdfGaussSpiculesOptions(SdfGaussOptions):
    """Options of the ``sdf_gauss_spicules`` mode: those of ``sdf_gauss`` and the spicule test."""

    thin_width_mm: float = number(
        3.0,
        "protrusions narrower than this (mm, in (0, 20]) are spicule candidates",
        above=0.0,
        maximum=20.0,
    )
    min_length_mm: float | str = number(
        AUTO,
        "a candidate counts as a spicule when it reaches this far (mm, in (0, 100]) beyond the "
        "body; auto: max(2 mm, 1.5 × largest spacing)",
        above=0.0,
        maximum=100.0,
        auto=True,
    )
    edge_flips: bool = flag(
        True,
        "after relaxation, flip edges towards valence 6 and Delaunay triangles that follow the "
        "field normal, then relax again and towards the fans' centroids (even triangles: less "
        "curvature noise)",
    )
    projection_order: int = choice(
        3,
        (1, 3),
        "vertices end on a level set of the field's 1 trilinear or 3 cubic-spline interpolant "
        "(3: the level that keeps the relaxed mesh's volume)",
    )


@dataclass(frozen=True)
class TaubinOptions(Options):
    """Options of the ``taubin`` mode."""

    smoothing_mm: float | str = number(
        AUTO,
        "smoothing length in mm, in (0, 20] (λ|μ pairs grow as its square); auto: the largest "
        "voxel spacing",
        above=0.0,
        maximum=20.0,
        auto=True,
    )


def _mode(name: str, summary: str, options: type[Options]) -> SurfaceMode:
    return SurfaceMode(name=name, summary=summary, options=options)


#: The surface modes by name: summary and options class of each.
SURFACE_MODES: dict[str, SurfaceMode] = {
    mode.name: mode
    for mode in (
        _mode("raw", "marching cubes at 0.5 of the binary mask (the paper's setting)", RawOptions),
        _mode(
            "sdf",
            "signed distance (anisotropic EDT) interpolated between slices onto a fine grid",
            SdfOptions,
        ),
        _mode(
            "sdf_gauss",
            "fine-grid signed distance smoothed by a Gaussian of sigma_mm",
            SdfGaussOptions,
        ),
        _mode(
            "sdf_gauss_detail",
            "sdf_gauss united with the unsmoothed signed distance eroded by detail_margin "
            "half-voxels: a smooth body that keeps spicules",
            SdfGaussDetailOptions,
        ),
        _mode(
            "sdf_gauss_spicules",
            "sdf_gauss united with the unsmoothed distance of thin protrusions "
            "(top-hat narrower than thin_width_mm, longer than min_length_mm)",
            SdfGaussSpiculesOptions,
        ),
        _mode(
            "taubin",
            "raw mesh smoothed by Taubin lambda|mu steps over smoothing_mm, vertices kept "
            "within half a voxel",
            TaubinOptions,
        ),
    )
}

_BUILDERS: dict[str, Callable[..., MeshResult]] = {
    "raw": _raw,
    "sdf": _sdf,
    "sdf_gauss": _sdf_gauss,
    "sdf_gauss_detail": _sdf_gauss,
    "sdf_gauss_spicules": _sdf_gauss,
    "taubin": _taubin,
}

#: The mode used when none is asked for, chosen on the anisotropic-phantom
#: accuracy benchmark together with the classification study
#: (docs/surfaces.md, "The default"; docs/classification.md): it beats the
#: accuracy bounds and, unlike ``sdf_gauss``, keeps spicules.
DEFAULT_SURFACE_MODE = "sdf_gauss_detail"


def mode_options(
    mode: str,
    options: Options | Mapping[str, Any] | None = None,
    *,
    where: str | None = None,
    path: str = "",
) -> Options:
    """Return the validated options of a surface mode (its defaults for None).

    Parameters
    ----------
    mode : str
        A key of :data:`SURFACE_MODES`.
    options : the mode's options class, mapping or None
        A mapping is validated into the mode's options class (missing keys
        take their defaults).
    where, path : str
        Source and dotted key of ``options``, named in errors (default
        ``<MODE options>`` and "").

    Raises
    ------
    ConfigError
        Unknown ``mode`` (a ``ValueError`` too), an option the mode does not
        have, a bad value, or the options object of another mode.
    """
    spec = SURFACE_MODES.get(mode)
    if spec is None:
        raise ConfigError(f"unknown surface mode {mode!r}; choose one of {sorted(SURFACE_MODES)}")
    where = f"<{mode} options>" if where is None else where
    if isinstance(options, Options) and not isinstance(options, spec.options):
        raise ConfigError(
            f"{where}: mode {mode!r} takes {spec.options.__name__}, not {type(options).__name__}"
        )
    return spec.options.from_mapping(options, where=where, path=path)


def run_mode(
    mode: str,
    region: np.ndarray,
    region_affine: np.ndarray,
    *,
    connectivity: int,
    options: Options | Mapping[str, Any] | None = None,
) -> MeshResult:
    """Return ``(vertices, faces, info)`` of a lesion meshed with ``mode`` (indices of ``region``).

    ``options`` is validated by :func:`mode_options`; ``info["mode_options"]``
    holds the options used, as plain values.
    """
    parameters = mode_options(mode, options).to_mapping()
    spacing = np.linalg.norm(region_affine[:3, :3], axis=0)
    build = _BUILDERS[mode]
    vertices, faces, info = build(region, spacing, connectivity=connectivity, **parameters)
    return vertices, faces, {"mode_options": parameters, **info}
