"""Surface modes: how a binary lesion becomes a triangle mesh.

Every mode returns a closed, outward-oriented 2-manifold in the index frame of
the lesion's cropped region; :func:`lesioncurv.surface.surface_from_mask` maps
it to world coordinates. Parameters are physical (mm), never tuned to a case.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy import ndimage

from lesioncurv.surface.conditioning import clear_level_in_place
from lesioncurv.surface.levelset import (
    distance_to_background,
    fine_factors,
    signed_distance,
    smoothed_fine_field,
    upsample,
)
from lesioncurv.surface.marching import binary_surface, level_set_surface
from lesioncurv.surface.remesh import FieldSampler, relax_onto_level_set
from lesioncurv.surface.smoothing import taubin_smooth
from lesioncurv.surface.topology import signed_volume

__all__ = ["DEFAULT_SURFACE_MODE", "SURFACE_MODES", "SurfaceMode", "run_mode"]

MeshResult = tuple[np.ndarray, np.ndarray, dict[str, object]]


@dataclass(frozen=True)
class SurfaceMode:
    """A named way of meshing a lesion, with its default parameters (physical units)."""

    name: str
    summary: str
    build: Callable[..., MeshResult]
    defaults: Mapping[str, float] = field(default_factory=dict)


def _raw(region: np.ndarray, spacing: np.ndarray, *, connectivity: int, **_: float) -> MeshResult:
    """Return the level-0.5 marching-cubes mesh of the binary region (the paper's setting)."""
    padded = np.pad(region, 1)
    vertices, faces = binary_surface(padded, join_edge_neighbours=connectivity >= 2)
    return vertices - 1.0, faces, {}


def _auto(value: float, fallback: float) -> float:
    """Return ``value``, or ``fallback`` when it is 0 (the "derive it from the spacing" marker)."""
    return float(value) if value > 0 else float(fallback)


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
    lowest, highest = _positive_box(np.ascontiguousarray(field))
    if lowest[0] > highest[0]:
        return level_set_surface(field, level=0.0)  # nothing inside
    start = np.maximum(lowest - 1, 0)
    stop = np.minimum(highest + 2, field.shape)
    box = tuple(slice(int(a), int(b)) for a, b in zip(start, stop, strict=True))
    vertices, faces = level_set_surface(field[box], level=0.0)
    return vertices + start.astype(np.float64), faces


@njit(cache=True)
def _positive_box(field: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the lowest and highest index per axis of the nodes where ``field > 0`` (one pass)."""
    lowest = np.array(field.shape, dtype=np.int64)
    highest = np.full(3, -1, dtype=np.int64)
    for i in range(field.shape[0]):
        for j in range(field.shape[1]):
            for k in range(field.shape[2]):
                if field[i, j, k] > 0.0:
                    lowest[0] = min(lowest[0], i)
                    lowest[1] = min(lowest[1], j)
                    lowest[2] = min(lowest[2], k)
                    highest[0] = max(highest[0], i)
                    highest[1] = max(highest[1], j)
                    highest[2] = max(highest[2], k)
    return lowest, highest


def _level_set_mesh(
    region: np.ndarray,
    spacing: np.ndarray,
    *,
    fine_spacing_mm: float,
    spread_mm: float,
    interpolation_order: int,
    node_clearance: float,
    relax_iterations: float,
    shape_field: Callable[[_LesionFields], np.ndarray],
) -> MeshResult:
    """Return the zero-set mesh of a field built from the region's signed distance on a finer grid.

    ``shape_field(fields)`` returns the field to mesh on the fine grid
    (interpolated signed distance, smoothed etc.).
    """
    target = _auto(fine_spacing_mm, spacing.min())
    factors = fine_factors(spacing, target)
    fine_spacing = spacing / factors
    # Enough background that the smoothed zero set cannot reach the border.
    pad = 2 + np.ceil(3.0 * spread_mm / spacing).astype(np.int64)
    padded = np.pad(region, [(int(p), int(p)) for p in pad])
    fields = _LesionFields(padded, spacing, factors, int(interpolation_order))
    field = shape_field(fields)
    # If smoothing erased (nearly) the whole lesion — it is thinner than the
    # smoothing length everywhere — mesh the unsmoothed distance instead.
    fallback = not _keeps_volume(field, fine_spacing, np.count_nonzero(region) * np.prod(spacing))
    if fallback:
        field = fields.fine()
    # Keep the border outside whatever the smoothing did.
    field[[0, -1], :, :] = np.minimum(field[[0, -1], :, :], -fine_spacing.min())
    field[:, [0, -1], :] = np.minimum(field[:, [0, -1], :], -fine_spacing.min())
    field[:, :, [0, -1]] = np.minimum(field[:, :, [0, -1]], -fine_spacing.min())
    field = np.ascontiguousarray(field, dtype=np.float64)
    clear_level_in_place(field, level=0.0, clearance=node_clearance * fine_spacing.min())
    vertices, faces = _zero_set_surface(field)
    if relax_iterations > 0:
        relaxed = relax_onto_level_set(
            vertices,
            faces,
            FieldSampler(field),
            iterations=int(relax_iterations),
            metric=fine_spacing,
        )
        # Safety net: relaxation must even out triangles, not change the shape.
        before = signed_volume(vertices * fine_spacing, faces)
        after = signed_volume(relaxed * fine_spacing, faces)
        if after > 0 and abs(after - before) <= 0.1 * abs(before):
            vertices = relaxed
    info: dict[str, object] = {
        "fine_spacing_mm": fine_spacing.tolist(),
        "refinement": factors.tolist(),
        "fell_back_to_unsmoothed": fallback,
    }
    return vertices / factors - pad, faces, info


def _sdf(
    region: np.ndarray,
    spacing: np.ndarray,
    *,
    fine_spacing_mm: float,
    interpolation_order: float,
    node_clearance: float,
    relax_iterations: float,
    **_: float,
) -> MeshResult:
    """Signed distance interpolated between slices (shape-based interpolation), no smoothing."""
    return _level_set_mesh(
        region,
        spacing,
        fine_spacing_mm=fine_spacing_mm,
        spread_mm=0.0,
        interpolation_order=int(interpolation_order),
        node_clearance=node_clearance,
        relax_iterations=relax_iterations,
        shape_field=lambda fields: fields.fine(),
    )


def _sdf_gauss(
    region: np.ndarray,
    spacing: np.ndarray,
    *,
    sigma_mm: float,
    shrinkage_correction: float,
    fine_spacing_mm: float,
    detail_margin: float = 0.0,
    thin_width_mm: float = 0.0,
    min_length_mm: float = 0.0,
    interpolation_order: float,
    node_clearance: float,
    relax_iterations: float,
    **_: float,
) -> MeshResult:
    """Signed distance on the fine grid smoothed by an isotropic Gaussian of ``sigma_mm``."""
    # Never smooth over more than half the lesion's equivalent radius.
    equivalent_radius = (3.0 * np.count_nonzero(region) * np.prod(spacing) / (4.0 * np.pi)) ** (
        1 / 3
    )
    sigma = min(_auto(sigma_mm, 0.5 * spacing.max()), 0.5 * equivalent_radius)

    def smooth(fields: _LesionFields) -> np.ndarray:
        # Smoothing a distance field moves its zero set inward by σ²H
        # (φ_σ ≈ φ + σ²/2·Δφ and Δφ = -2H): the first-order term is subtracted.
        smoothed = smoothed_fine_field(
            fields.distance,
            fields.factors,
            order=fields.order,
            widths=[sigma / s for s in fields.fine_spacing],
            fine_spacing=fields.fine_spacing,
            laplacian_weight=max(float(shrinkage_correction), 0.0) * 0.5 * sigma**2,
        )
        if detail_margin > 0:
            smoothed = _keep_detail(
                smoothed, fields.fine(), spacing, fields.fine_spacing, detail_margin
            )
        if thin_width_mm > 0:
            length = _auto(min_length_mm, max(2.0, 1.5 * float(spacing.max())))
            thin = _thin_protrusions(
                fields.padded, spacing, width=thin_width_mm, min_length=length, depth=fields.depth
            )
            if thin.any():
                # The protrusions' own distance, unsmoothed, united with the body.
                distance = signed_distance(thin, spacing)
                detail = upsample(distance, fields.factors, order=fields.order)
                smoothed = np.maximum(smoothed, detail)
        return smoothed

    mesh = _level_set_mesh(
        region,
        spacing,
        fine_spacing_mm=fine_spacing_mm,
        spread_mm=sigma,
        interpolation_order=int(interpolation_order),
        node_clearance=node_clearance,
        relax_iterations=relax_iterations,
        shape_field=smooth,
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
    if depth is None:
        depth = distance_to_background(region, spacing)
    core = depth > radius
    if not core.any():
        return np.zeros_like(region)
    opened = (distance_to_background(~core, spacing) <= radius) & region
    thin = region & ~opened
    numbered, count = ndimage.label(thin, structure=np.ones((3, 3, 3), dtype=bool))
    if count == 0:
        return thin
    reach = distance_to_background(~opened, spacing)
    longest = _largest_per_label(numbered, reach, count)
    # Lookup table instead of np.isin: label -> kept.
    kept_label = np.concatenate([[False], longest >= min_length])
    kept = kept_label[numbered]
    if not kept.any():
        return kept
    near = distance_to_background(~kept, spacing) <= radius
    return kept | (near & region)


@njit(cache=True)
def _largest_per_label(labels: np.ndarray, values: np.ndarray, count: int) -> np.ndarray:
    """Return ``ndimage.maximum(values, labels, index=1..count)`` in one pass (labels 0 ignored)."""
    largest = np.full(count, -np.inf)
    flat_labels = labels.ravel()
    flat_values = values.ravel()
    for index in range(flat_labels.shape[0]):
        label = flat_labels[index]
        if label > 0 and flat_values[index] > largest[label - 1]:
            largest[label - 1] = flat_values[index]
    return largest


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
    return _detail_union(
        np.ascontiguousarray(smoothed, dtype=np.float64),
        np.ascontiguousarray(unsmoothed, dtype=np.float64),
        np.asarray(spacing, dtype=np.float64),
        np.asarray(fine_spacing, dtype=np.float64),
        float(margin),
        0.25 * float(fine_spacing.min()),
    )


@njit(cache=True, error_model="numpy")
def _gradient_component(field: np.ndarray, i: int, j: int, k: int, axis: int, step: float) -> float:
    """Return ``np.gradient(field, step, axis=axis)`` at node (i, j, k) (edge order 1)."""
    n = field.shape[axis]
    index = (i, j, k)[axis]
    lo = index - 1 if index > 0 else 0
    hi = index + 1 if index < n - 1 else n - 1
    if axis == 0:
        difference = field[hi, j, k] - field[lo, j, k]
    elif axis == 1:
        difference = field[i, hi, k] - field[i, lo, k]
    else:
        difference = field[i, j, hi] - field[i, j, lo]
    if 0 < index < n - 1:
        return difference / (2.0 * step)
    return difference / step


@njit(cache=True, error_model="numpy")
def _detail_union(
    smoothed: np.ndarray,
    unsmoothed: np.ndarray,
    spacing: np.ndarray,
    fine_spacing: np.ndarray,
    margin: float,
    width: float,
) -> np.ndarray:
    """Return the smooth maximum of ``smoothed`` and the eroded ``unsmoothed`` (see _keep_detail).

    Per node: the unsmoothed field's own normal (its gradient, normalised —
    across a spicule, not along the body), the support function of the voxel
    box along it (``0.5·Σ|n_a|·s_a``: how far a voxel corner reaches), the
    eroded field, and a polynomial smooth maximum ``width`` wide (no crease
    where body and spicule meet, so relaxation cannot fold it).
    """
    nx, ny, nz = unsmoothed.shape
    result = np.empty_like(unsmoothed)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                g0 = _gradient_component(unsmoothed, i, j, k, 0, fine_spacing[0])
                g1 = _gradient_component(unsmoothed, i, j, k, 1, fine_spacing[1])
                g2 = _gradient_component(unsmoothed, i, j, k, 2, fine_spacing[2])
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
    return result


def _taubin(
    region: np.ndarray,
    spacing: np.ndarray,
    *,
    connectivity: int,
    smoothing_mm: float,
    **_: float,
) -> MeshResult:
    """Raw mesh smoothed by Taubin λ|μ steps, each vertex kept within half a voxel of its start."""
    vertices, faces, _info = _raw(region, spacing, connectivity=connectivity)
    length = _auto(smoothing_mm, spacing.max())
    world = vertices * spacing
    smoothed = taubin_smooth(
        world, faces, smoothing_mm=length, lower=world - 0.5 * spacing, upper=world + 0.5 * spacing
    )
    return smoothed / spacing, faces, {"smoothing_mm": float(length)}


_LEVEL_SET_DEFAULTS = {
    "fine_spacing_mm": 0.0,
    "interpolation_order": 3.0,
    "node_clearance": 0.001,
    "relax_iterations": 10.0,
}

SURFACE_MODES: dict[str, SurfaceMode] = {
    "raw": SurfaceMode(
        name="raw",
        summary="marching cubes at 0.5 of the binary mask (the paper's setting)",
        build=_raw,
    ),
    "sdf": SurfaceMode(
        name="sdf",
        summary="signed distance (anisotropic EDT) interpolated between slices onto a fine grid",
        build=_sdf,
        defaults=dict(_LEVEL_SET_DEFAULTS),
    ),
    "sdf_gauss": SurfaceMode(
        name="sdf_gauss",
        summary="fine-grid signed distance smoothed by a Gaussian of sigma_mm "
        "(0 = half the largest voxel spacing)",
        build=_sdf_gauss,
        defaults={"sigma_mm": 3.0, "shrinkage_correction": 1.0, **_LEVEL_SET_DEFAULTS},
    ),
    "sdf_gauss_detail": SurfaceMode(
        name="sdf_gauss_detail",
        summary="sdf_gauss united with the unsmoothed signed distance eroded by detail_margin "
        "half-voxels: a smooth body that keeps spicules",
        build=_sdf_gauss,
        defaults={
            "sigma_mm": 3.0,
            "shrinkage_correction": 1.0,
            "detail_margin": 1.25,
            **_LEVEL_SET_DEFAULTS,
        },
    ),
    "sdf_gauss_spicules": SurfaceMode(
        name="sdf_gauss_spicules",
        summary="sdf_gauss united with the unsmoothed distance of thin protrusions "
        "(top-hat narrower than thin_width_mm, longer than min_length_mm)",
        build=_sdf_gauss,
        defaults={
            "sigma_mm": 3.0,
            "shrinkage_correction": 1.0,
            "thin_width_mm": 3.0,
            "min_length_mm": 0.0,
            **_LEVEL_SET_DEFAULTS,
        },
    ),
    "taubin": SurfaceMode(
        name="taubin",
        summary="raw mesh smoothed by Taubin lambda|mu steps over smoothing_mm "
        "(0 = largest spacing), vertices kept within half a voxel",
        build=_taubin,
        defaults={"smoothing_mm": 0.0},
    ),
}

#: The mode used when none is asked for, chosen on the anisotropic-phantom
#: accuracy benchmark together with the classification study
#: (docs/surfaces.md, "The default"; docs/classification.md): it beats the
#: accuracy bounds and, unlike ``sdf_gauss``, keeps spicules.
DEFAULT_SURFACE_MODE = "sdf_gauss_detail"


def run_mode(
    mode: str,
    region: np.ndarray,
    region_affine: np.ndarray,
    *,
    connectivity: int,
    options: Mapping[str, float] | None = None,
) -> MeshResult:
    """Return ``(vertices, faces, info)`` of a lesion meshed with ``mode`` (indices of ``region``).

    Raises
    ------
    ValueError
        Unknown mode or option names.
    """
    spec = SURFACE_MODES[mode]
    parameters = dict(spec.defaults)
    unknown = set(options or {}) - set(parameters)
    if unknown:
        raise ValueError(
            f"surface mode {mode!r} has no option(s) {sorted(unknown)}; "
            f"it takes {sorted(parameters) or 'none'}"
        )
    parameters.update(options or {})
    spacing = np.linalg.norm(region_affine[:3, :3], axis=0)
    vertices, faces, info = spec.build(region, spacing, connectivity=connectivity, **parameters)
    return vertices, faces, {"mode_options": parameters, **info}
