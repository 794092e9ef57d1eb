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
import scipy.sparse as sparse
from scipy import ndimage
from scipy.sparse.csgraph import connected_components

from lesioncurv.surface.smoothing import face_normals, revert_folds, umbrella_operator

__all__ = ["FieldSampler", "relax_onto_level_set"]


class FieldSampler:
    """Samples a scalar field (trilinear or spline) and its gradient at fractional grid indices."""

    def __init__(self, field: np.ndarray, *, order: int = 1) -> None:
        self.field = np.asarray(field, dtype=np.float64)
        # Trilinear (order 1) is the interpolant marching cubes itself assumes;
        # a cubic spline's zero set strays from it where the field has
        # grid-scale detail (single voxels), and the projection then balloons.
        self.order = int(order)
        self.coefficients = (
            self.field
            if self.order == 1
            else ndimage.spline_filter(self.field, order=self.order, mode="nearest")
        )
        self.gradient = [np.asarray(g) for g in np.gradient(self.field)]

    def value(self, points: np.ndarray) -> np.ndarray:
        """Return the field at ``points`` (k, 3) in index units."""
        return ndimage.map_coordinates(
            self.coefficients, points.T, order=self.order, mode="nearest", prefilter=False
        )

    def grad(self, points: np.ndarray) -> np.ndarray:
        """Return the field gradient (per index unit) at ``points`` (k, 3), trilinear."""
        return np.stack(
            [ndimage.map_coordinates(g, points.T, order=1, mode="nearest") for g in self.gradient],
            axis=1,
        )

    def project(self, points: np.ndarray, *, level: float = 0.0, steps: int = 2) -> np.ndarray:
        """Return ``points`` moved along the gradient onto ``field == level`` (Newton steps)."""
        for _ in range(steps):
            gradient = self.grad(points)
            squared = np.maximum(np.einsum("ij,ij->i", gradient, gradient), 1e-12)
            offset = (self.value(points) - level) / squared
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
    umbrella = umbrella_operator(faces, len(vertices))
    world = vertices * metric
    start = world.copy()
    reference = face_normals(world, faces)
    for _ in range(int(iterations)):
        gradient = sampler.grad(world / metric) / metric  # per mm
        normal = gradient / np.maximum(np.linalg.norm(gradient, axis=1, keepdims=True), 1e-12)
        move = umbrella @ world - world
        move -= np.einsum("ij,ij->i", move, normal)[:, None] * normal
        move *= step
        limit = max_shift * metric.min()
        length = np.linalg.norm(move, axis=1, keepdims=True)
        move *= np.minimum(1.0, limit / np.maximum(length, 1e-12))
        proposed = sampler.project((world + move) / metric) * metric
        # Newton steps can jump where the field is thin or flat: keep every
        # vertex within one fine node of where marching cubes put it, and
        # undo any move that folds a face.
        shift = proposed - start
        shift_length = np.linalg.norm(shift, axis=1, keepdims=True)
        bound = metric.min()
        proposed = start + shift * np.minimum(1.0, bound / np.maximum(shift_length, 1e-12))
        world = revert_folds(world, proposed, faces, reference)
    return _revert_changed_shells(start, world, faces) / metric


def _revert_changed_shells(start: np.ndarray, relaxed: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Return ``relaxed`` with each sheet whose volume changed by >10% put back to ``start``.

    A sheet smaller than the grid (a blob of a few triangles) has no
    meaningful field normal, and relaxing it can turn it inside out.
    """
    n = len(start)
    rows = faces[:, [0, 1, 2]].reshape(-1)
    cols = faces[:, [1, 2, 0]].reshape(-1)
    graph = sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    count, sheet = connected_components(graph, directed=False)
    face_sheet = sheet[faces[:, 0]]

    def volumes(points: np.ndarray) -> np.ndarray:
        a, b, c = (points[faces[:, k]] - points.mean(axis=0) for k in range(3))
        per_face = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
        return np.bincount(face_sheet, weights=per_face, minlength=count)

    before, after = volumes(start), volumes(relaxed)
    changed = (np.sign(after) != np.sign(before)) | (np.abs(after - before) > 0.1 * np.abs(before))
    result = relaxed.copy()
    back = changed[sheet]
    result[back] = start[back]
    return result
