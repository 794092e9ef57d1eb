"""Tangential relaxation of a level-set mesh, with re-projection onto the level set.

Marching cubes places vertices exactly on the iso-surface but triangulates
irregularly: slivers and tiny triangles round grid nodes. Per-vertex curvature
on such meshes is noisy even for a perfect field (measured on the exact
signed distance of a 10 mm sphere at 1 mm: triangular H relative RMSE 29%).
Moving every vertex towards the mean of its neighbours *within the tangent
plane* and then back onto the zero set (Newton steps along the field
gradient) evens out the triangles without moving the surface: the same
sphere then gives 4–5%, and the smallest triangle grows from 3e-4 to 0.3 of
the median area. Connectivity is untouched, so the closed 2-manifold is kept.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy import ndimage

from lesioncurv.mesh import components, face_cross, face_volumes
from lesioncurv.surface.gradient import interior_gradient, node_gradient
from lesioncurv.surface.smoothing import revert_folds_with_normals, umbrella_operator

__all__ = ["FieldSampler", "relax_onto_level_set"]


@njit(cache=True, error_model="numpy")
def _cell(x: float, n: int) -> tuple[int, float]:
    """Return ``(lower node, fraction)`` of ``x`` clamped onto ``n`` nodes ("nearest" mode)."""
    x = min(max(x, 0.0), n - 1.0)
    lower = min(int(np.floor(x)), n - 2)
    return lower, x - lower


@njit(cache=True, error_model="numpy", inline="always")
def _sample_point(
    field: np.ndarray, x: float, y: float, z: float
) -> tuple[float, float, float, float]:
    """Return the trilinear field and trilinear central-difference gradient at one point.

    The same numbers as ``map_coordinates(field, order=1, mode="nearest")`` and
    ``map_coordinates(np.gradient(field)[a], order=1, mode="nearest")`` (up to
    the order of the additions), without the gradient volumes.
    """
    nx, ny, nz = field.shape
    bx, fx = _cell(x, nx)
    by, fy = _cell(y, ny)
    bz, fz = _cell(z, nz)
    value = 0.0
    g0 = 0.0
    g1 = 0.0
    g2 = 0.0
    # the cell and the nodes its differences use are inside: no border clamps
    interior = 1 <= bx and bx + 2 < nx and 1 <= by and by + 2 < ny and 1 <= bz and bz + 2 < nz
    for di in range(2):
        i = bx + di
        wx = fx if di else 1.0 - fx
        for dj in range(2):
            j = by + dj
            wxy = wx * (fy if dj else 1.0 - fy)
            for dk in range(2):
                k = bz + dk
                weight = wxy * (fz if dk else 1.0 - fz)
                value += weight * field[i, j, k]
                if interior:
                    d0, d1, d2 = interior_gradient(field, i, j, k, 1.0, 1.0, 1.0)
                else:
                    d0, d1, d2 = node_gradient(field, i, j, k, 1.0, 1.0, 1.0)
                g0 += weight * d0
                g1 += weight * d1
                g2 += weight * d2
    return value, g0, g1, g2


@njit(cache=True, error_model="numpy")
def _trilinear_kernel(
    field: np.ndarray, points: np.ndarray, values: np.ndarray, gradients: np.ndarray
) -> None:
    """Write :func:`_sample_point`'s values ``(k,)`` and gradients ``(k, 3)`` at ``points``."""
    for p in range(points.shape[0]):
        value, g0, g1, g2 = _sample_point(field, points[p, 0], points[p, 1], points[p, 2])
        values[p] = value
        gradients[p, 0] = g0
        gradients[p, 1] = g1
        gradients[p, 2] = g2


def _sample_trilinear(field: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the trilinear values ``(k,)`` and gradients ``(k, 3)`` of ``field`` at ``points``
    (k, 3) in index units (the outputs allocated here: an allocation in a kernel is
    compiled code of its own)."""
    values = np.empty(points.shape[0])
    gradients = np.empty((points.shape[0], 3))
    _trilinear_kernel(field, points, values, gradients)
    return values, gradients


def _rows(array: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three columns of an (n, 3) array."""
    return array[:, 0], array[:, 1], array[:, 2]


def _length(array: np.ndarray) -> np.ndarray:
    """The length of every row of an (n, 3) array, summed in axis order as the kernels did."""
    x, y, z = _rows(array)
    return np.sqrt(x * x + y * y + z * z)


# The sweep is numpy around one compiled sampler (:func:`_sample_trilinear`):
# the field samples are the work, and the per-vertex arithmetic around them
# costs a few vector passes, so it is not worth compiled kernels of its own
# (each would be compiled on a machine's first run). The operations and their
# order are those of the former per-vertex loops, so the bits are the same.


def _tangential_targets(
    field: np.ndarray,
    world: np.ndarray,
    neighbour_mean: np.ndarray,
    metric: np.ndarray,
    step: float,
    limit: float,
) -> np.ndarray:
    """Return (index units) each vertex moved ``step`` of the way towards its neighbour mean.

    The move is tangential: projected onto the plane normal to the field
    gradient (per mm) at the vertex, and shortened to at most ``limit`` mm.
    """
    gradient = _sample_trilinear(field, world / metric)[1] / metric
    normal = gradient / np.maximum(_length(gradient), 1e-12)[:, None]
    move = neighbour_mean - world
    m0, m1, m2 = _rows(move)
    n0, n1, n2 = _rows(normal)
    along = m0 * n0 + m1 * n1 + m2 * n2
    move = (move - along[:, None] * normal) * step
    scale = np.minimum(1.0, limit / np.maximum(_length(move), 1e-12))
    return (world + move * scale[:, None]) / metric


def _newton_step(field: np.ndarray, points: np.ndarray) -> None:
    """Move ``points`` (index units, in place) one Newton step towards ``field == 0``."""
    value, gradient = _sample_trilinear(field, points)
    g0, g1, g2 = _rows(gradient)
    offset = value / np.maximum(g0 * g0 + g1 * g1 + g2 * g2, 1e-12)
    points -= offset[:, None] * gradient


def _within(start: np.ndarray, proposed: np.ndarray, bound: float) -> np.ndarray:
    """Return ``proposed`` pulled back to at most ``bound`` from ``start`` (per vertex)."""
    shift = proposed - start
    scale = np.minimum(1.0, bound / np.maximum(_length(shift), 1e-12))
    return start + shift * scale[:, None]


class FieldSampler:
    """Samples a scalar field (trilinear or spline) and its gradient at fractional grid indices."""

    def __init__(self, field: np.ndarray, *, order: int = 1) -> None:
        self.field = np.ascontiguousarray(field, dtype=np.float64)
        if min(self.field.shape) < 2:
            raise ValueError(f"field must have at least 2 nodes per axis, got {self.field.shape}")
        # Trilinear (order 1) is the interpolant marching cubes itself assumes;
        # a cubic spline's zero set strays from it where the field has
        # grid-scale detail (single voxels), and the projection then balloons.
        self.order = int(order)
        self.coefficients = (
            self.field
            if self.order == 1
            else ndimage.spline_filter(self.field, order=self.order, mode="nearest")
        )

    def value(self, points: np.ndarray) -> np.ndarray:
        """Return the field at ``points`` (k, 3) in index units."""
        if self.order == 1:
            return self.value_and_grad(points)[0]
        return ndimage.map_coordinates(
            self.coefficients, points.T, order=self.order, mode="nearest", prefilter=False
        )

    def grad(self, points: np.ndarray) -> np.ndarray:
        """Return the field gradient (per index unit) at ``points`` (k, 3), trilinear."""
        points = np.ascontiguousarray(points, dtype=np.float64)
        return _sample_trilinear(self.field, points)[1]

    def value_and_grad(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(value(points), grad(points))``, in one pass when the field is trilinear."""
        if self.order != 1:
            return self.value(points), self.grad(points)
        points = np.ascontiguousarray(points, dtype=np.float64)
        return _sample_trilinear(self.field, points)

    def project(self, points: np.ndarray, *, level: float = 0.0, steps: int = 2) -> np.ndarray:
        """Return ``points`` moved along the gradient onto ``field == level`` (Newton steps)."""
        for _ in range(steps):
            value, gradient = self.value_and_grad(points)
            squared = np.maximum(np.einsum("ij,ij->i", gradient, gradient), 1e-12)
            offset = (value - level) / squared
            points = points - offset[:, None] * gradient
        return points


def relax_onto_level_set(
    vertices: np.ndarray,
    faces: np.ndarray,
    sampler: FieldSampler,
    *,
    iterations: int,
    metric: np.ndarray,
    step: float = 0.5,
    max_shift: float = 0.5,
) -> np.ndarray:
    """Return vertex positions (index units of the field) after tangential relaxation.

    Parameters
    ----------
    vertices : (n, 3) float
        Vertices in the field's index units, on its zero set.
    faces : (m, 3) int
        Connectivity (unchanged).
    sampler : FieldSampler
        The field whose zero set the vertices stay on.
    iterations : int
        Relaxation sweeps.
    metric : (3,) float
        Grid spacing in mm, so "tangent" and "neighbour mean" are physical on
        anisotropic grids.
    step : float
        Fraction of the tangential move towards the neighbour mean per sweep.
    max_shift : float
        Largest move per sweep in grid nodes (keeps the projection local).
    """
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    metric = np.asarray(metric, dtype=np.float64)
    umbrella = umbrella_operator(faces, len(vertices))
    world = np.ascontiguousarray(vertices * metric)
    start = world.copy()
    reference = face_cross(world, faces)
    normals = reference
    limit = max_shift * float(metric.min())
    bound = float(metric.min())
    trilinear = sampler.order == 1
    for _ in range(int(iterations)):
        neighbour_mean = umbrella @ world
        if trilinear:
            target = _tangential_targets(sampler.field, world, neighbour_mean, metric, step, limit)
            for _newton in range(2):
                _newton_step(sampler.field, target)
            projected = target
        else:
            gradient = sampler.grad(world / metric)
            target = _tangential_targets_from_gradient(
                world, neighbour_mean, gradient, metric, step, limit
            )
            projected = sampler.project(target)
        # Newton steps can jump where the field is thin or flat: keep every
        # vertex within one fine node of where marching cubes put it.
        proposed = _within(start, projected * metric, bound)
        # Undo any move that folds a face.
        world, normals = revert_folds_with_normals(
            world, proposed, faces, reference, previous_normals=normals
        )
    return _revert_changed_shells(start, world, faces) / metric


def _tangential_targets_from_gradient(
    world: np.ndarray,
    neighbour_mean: np.ndarray,
    index_gradient: np.ndarray,
    metric: np.ndarray,
    step: float,
    limit: float,
) -> np.ndarray:
    """:func:`_tangential_targets` with the gradient given (fields sampled by spline)."""
    gradient = index_gradient / metric  # per mm
    normal = gradient / np.maximum(np.linalg.norm(gradient, axis=1, keepdims=True), 1e-12)
    move = neighbour_mean - world
    move -= np.einsum("ij,ij->i", move, normal)[:, None] * normal
    move *= step
    length = np.linalg.norm(move, axis=1, keepdims=True)
    move *= np.minimum(1.0, limit / np.maximum(length, 1e-12))
    return (world + move) / metric


def _revert_changed_shells(start: np.ndarray, relaxed: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Return ``relaxed`` with each sheet whose volume changed by >10% put back to ``start``.

    A sheet smaller than the grid (a blob of a few triangles) has no
    meaningful field normal, and relaxing it can turn it inside out.
    """
    count, sheet = components(faces, len(start))
    face_sheet = sheet[faces[:, 0]]

    def volumes(points: np.ndarray) -> np.ndarray:
        return np.bincount(face_sheet, weights=face_volumes(points, faces), minlength=count)

    before, after = volumes(start), volumes(relaxed)
    changed = (np.sign(after) != np.sign(before)) | (np.abs(after - before) > 0.1 * np.abs(before))
    result = relaxed.copy()
    back = changed[sheet]
    result[back] = start[back]
    return result
