"""Regular triangles on a level-set mesh: edge flips, centroidal relaxation, spline projection.

Marching cubes connects the vertices of each cube in one of a few fixed
patterns, so its triangulation has vertices of valence 4 to 9 and long thin
triangles wherever the level passes near a grid node; tangential relaxation
(:mod:`lesioncurv.surface.remesh`) evens out the edge lengths but keeps that
connectivity. Per-vertex curvature estimates amplify positional noise most on
irregular fans. Measured on the exact signed distance of a 10 mm ball at 1 mm
nodes, triangular H, area-weighted median |error| (RMSE): vertices put on the
true sphere, 2.2 % (4.6 %) on the relaxed marching-cubes mesh, 0.7 % (1.5 %)
after the flips and the centroidal relaxation below (valences 5–7 only),
0.3 % on an icosphere of the same edge length; vertices on the trilinear zero
set, 2.8 % (4.7 %) and 2.0 % (3.1 %); on the spline's level set, 0.67 %
(1.6 %).

- :func:`flip_edges` flips an edge when that lowers ``Σ (valence − 6)²`` over
  its four vertices, or leaves it equal and the two triangles violate the
  Delaunay angle condition (the angles opposite the edge sum to more than
  π), or one of them faces against the field normal; only where the field
  normals of the four vertices agree within 25° (not at a spicule tip), when
  both new triangles lie within 60° of the field normal and no vertex drops
  below valence 4. A flip keeps the vertices, the vertex, edge and face
  counts (so the Euler characteristic), closedness and orientation.
- :func:`centroidal_relaxation` moves vertices towards the area-weighted
  centroids of their fans, in the tangent plane, back onto the zero set:
  even triangle areas.
- :func:`spline_projection` moves each vertex onto a level set of the
  field's cubic B-spline interpolant. Marching cubes and relaxation place the
  vertices on the *trilinear* zero set, which is only C⁰ across grid cells:
  its kinks and its O(h²) bias are curvature noise that does not shrink with
  the node spacing (the spline's zero set is C², the error O(h⁴)).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from lesioncurv.mesh import face_cross
from lesioncurv.surface.remesh import FieldSampler
from lesioncurv.surface.smoothing import revert_folds_with_normals
from lesioncurv.surface.topology import signed_volume, surface_area

__all__ = [
    "against_field",
    "centroidal_relaxation",
    "field_normals",
    "flip_edges",
    "keep_field_orientation",
    "smooth_vertices",
    "spline_projection",
]

# Largest vertex valence the flip kernel's fixed-width rings hold; meshes with
# a larger one are returned unflipped (marching cubes gives at most 12).
_MAX_VALENCE = 32
#: Both new triangles must lie within this angle's cosine of the field normal (60°).
_MIN_NORMAL_COSINE = 0.5
#: Flips only where the field normals of the four vertices agree within this cosine (25°):
#: a spicule tip or a crease keeps its triangles (a flip there shortens it).
_SMOOTH_COSINE = 0.9
#: Lowest valence a flip may leave (a valence-3 vertex is a spike for curvature).
_MIN_VALENCE = 4
_FLIP_PASSES = 8
#: Sweeps of :func:`centroidal_relaxation`.
_CENTROIDAL_SWEEPS = 10
# Angle-sum margin of the Delaunay test (no flip back and forth on ties).
_DELAUNAY_MARGIN = 1e-9
# Cube side, in nodes, kept round the vertices when the field is cropped for the
# spline (its prefilter is recursive: the crop's border changes values 8 nodes
# inside by about 0.27⁸ ≈ 3e-5 of the border's difference).
_SPLINE_MARGIN = 8


def field_normals(sampler: FieldSampler, vertices: np.ndarray, metric: np.ndarray) -> np.ndarray:
    """Return the unit outward normals (−∇φ per mm, normalised) of a field at ``vertices``."""
    gradient = -sampler.grad(vertices) / metric
    length = np.sqrt(np.einsum("ij,ij->i", gradient, gradient))
    return gradient / np.maximum(length, 1e-12)[:, None]


def against_field(points: np.ndarray, faces: np.ndarray, vertex_normals: np.ndarray) -> np.ndarray:
    """Return a mask of the faces whose normal points against their vertices' mean field normal.

    Marching cubes occasionally folds a fan (two triangles inside out round
    a vertex where the level passes near a grid node); flips and further
    relaxation would spread such a fold, so a mesh that has one is left as
    relaxation made it.
    """
    cross = face_cross(points, faces)
    reference = vertex_normals[faces].sum(axis=1)
    return np.einsum("ij,ij->i", cross, reference) < 0.0


@njit(cache=True)
def _ring_index(neighbours: np.ndarray, count: np.ndarray, vertex: int, other: int) -> int:
    """Return the slot of ``other`` in ``vertex``'s ring, -1 when absent."""
    for slot in range(count[vertex]):
        if neighbours[vertex, slot] == other:
            return slot
    return -1


@njit(cache=True)
def _ring_remove(neighbours: np.ndarray, owner: np.ndarray, count: np.ndarray, v: int, w: int):
    """Remove the directed edge ``v → w`` from ``v``'s ring (the last slot fills the gap)."""
    slot = _ring_index(neighbours, count, v, w)
    last = count[v] - 1
    neighbours[v, slot] = neighbours[v, last]
    owner[v, slot] = owner[v, last]
    count[v] = last


@njit(cache=True)
def _ring_set(
    neighbours: np.ndarray, owner: np.ndarray, count: np.ndarray, v: int, w: int, face: int
):
    """Record that the directed edge ``v → w`` belongs to ``face`` (adding it when new)."""
    slot = _ring_index(neighbours, count, v, w)
    if slot < 0:
        slot = count[v]
        neighbours[v, slot] = w
        count[v] = slot + 1
    owner[v, slot] = face


@njit(cache=True, error_model="numpy")
def _corner(points: np.ndarray, apex: int, p: int, q: int) -> tuple[float, float, float, float]:
    """Return ``(p − apex) × (q − apex)`` and ``(p − apex) · (q − apex)``."""
    # Tuples, not array slices: no allocation in this innermost helper.
    u = (
        points[p, 0] - points[apex, 0],
        points[p, 1] - points[apex, 1],
        points[p, 2] - points[apex, 2],
    )
    w = (
        points[q, 0] - points[apex, 0],
        points[q, 1] - points[apex, 1],
        points[q, 2] - points[apex, 2],
    )
    return (
        u[1] * w[2] - u[2] * w[1],
        u[2] * w[0] - u[0] * w[2],
        u[0] * w[1] - u[1] * w[0],
        u[0] * w[0] + u[1] * w[1] + u[2] * w[2],
    )


@njit(cache=True, error_model="numpy")
def _unit_cross(points: np.ndarray, a: int, b: int, c: int) -> tuple[float, float, float, float]:
    """Return the unit normal of triangle (a, b, c) and twice its area."""
    n0, n1, n2, _ = _corner(points, a, b, c)
    length = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    scale = 1.0 / max(length, 1e-300)
    return n0 * scale, n1 * scale, n2 * scale, length


@njit(cache=True, error_model="numpy")
def _normal_agreement(points: np.ndarray, normals: np.ndarray, a: int, b: int, c: int) -> float:
    """Return the cosine between triangle (a, b, c)'s normal and its vertices' mean field normal.

    -2 for a degenerate triangle (no normal).
    """
    n0, n1, n2, length = _unit_cross(points, a, b, c)
    if length <= 0.0:
        return -2.0
    r0 = normals[a, 0] + normals[b, 0] + normals[c, 0]
    r1 = normals[a, 1] + normals[b, 1] + normals[c, 1]
    r2 = normals[a, 2] + normals[b, 2] + normals[c, 2]
    reference = max(np.sqrt(r0 * r0 + r1 * r1 + r2 * r2), 1e-300)
    return (n0 * r0 + n1 * r1 + n2 * r2) / reference


@njit(cache=True, error_model="numpy")
def _angle(points: np.ndarray, apex: int, p: int, q: int) -> float:
    """Return the angle at ``apex`` of the triangle (apex, p, q)."""
    c0, c1, c2, dot = _corner(points, apex, p, q)
    return np.arctan2(np.sqrt(c0 * c0 + c1 * c1 + c2 * c2), dot)


@njit(cache=True, error_model="numpy")
def _wants_flip(
    points: np.ndarray, normals: np.ndarray, a: int, b: int, c: int, d: int, gain: int
) -> bool:
    """Return True when the edge a–b of triangles (a, b, c), (b, a, d) is to become c–d.

    ``gain`` is how much the flip lowers ``Σ (valence − 6)²`` over a, b, c, d.
    """
    quad = (a, b, c, d)
    for i in range(4):
        for j in range(i + 1, 4):
            p, q = quad[i], quad[j]
            cosine = (
                normals[p, 0] * normals[q, 0]
                + normals[p, 1] * normals[q, 1]
                + normals[p, 2] * normals[q, 2]
            )
            if cosine < _SMOOTH_COSINE:
                return False  # a tip or a crease: its triangles stay as they are
    if _normal_agreement(points, normals, a, d, c) < _MIN_NORMAL_COSINE:
        return False
    if _normal_agreement(points, normals, d, b, c) < _MIN_NORMAL_COSINE:
        return False
    inverted = (
        _normal_agreement(points, normals, a, b, c) < 0.0
        or _normal_agreement(points, normals, b, a, d) < 0.0
    )
    opposite = _angle(points, c, a, b) + _angle(points, d, b, a)
    return inverted or gain > 0 or (gain == 0 and opposite > np.pi + _DELAUNAY_MARGIN)


@njit(cache=True)
# C901 allowed (a numba kernel): one serial sweep over the edges with its skip
# conditions and the ring updates of a flip, kept as one compiled loop
def _flip_kernel(  # noqa: C901
    points: np.ndarray,
    faces: np.ndarray,
    normals: np.ndarray,
    passes: int,
    neighbours: np.ndarray,
    owner: np.ndarray,
    count: np.ndarray,
) -> int:
    """Flip ``faces`` in place and return the number of flips (see :func:`flip_edges`).

    ``neighbours`` and ``owner`` (int64, ``(n_vertices, _MAX_VALENCE)``) and
    ``count`` (int64 zeros, ``(n_vertices,)``) are the caller's scratch for
    the vertex rings: the kernel allocates nothing (every allocation is
    compiled code of its own).
    """
    for face in range(faces.shape[0]):
        for corner in range(3):
            v = faces[face, corner]
            if count[v] >= _MAX_VALENCE - 2:
                return 0  # nothing flipped yet: the faces are as given
            _ring_set(neighbours, owner, count, v, faces[face, (corner + 1) % 3], face)
    total = 0
    for _ in range(passes):
        flipped = 0
        for first in range(faces.shape[0]):
            for corner in range(3):
                a = faces[first, corner]
                b = faces[first, (corner + 1) % 3]
                c = faces[first, (corner + 2) % 3]
                if a > b or count[a] <= _MIN_VALENCE or count[b] <= _MIN_VALENCE:
                    continue
                if count[c] >= _MAX_VALENCE - 2:
                    continue
                slot = _ring_index(neighbours, count, b, a)
                if slot < 0:
                    continue
                second = owner[b, slot]
                d = faces[second, 0] + faces[second, 1] + faces[second, 2] - a - b
                if d == c or count[d] >= _MAX_VALENCE - 2:
                    continue
                if _ring_index(neighbours, count, c, d) >= 0:
                    continue  # the new edge exists already: a flip would be non-manifold
                # Σ (valence − 6)² before minus after (a, b lose an edge, c, d gain one).
                gain = 2 * (count[a] + count[b] - count[c] - count[d]) - 4
                if not _wants_flip(points, normals, a, b, c, d, gain):
                    continue
                faces[first, 0], faces[first, 1], faces[first, 2] = a, d, c
                faces[second, 0], faces[second, 1], faces[second, 2] = d, b, c
                _ring_remove(neighbours, owner, count, a, b)
                _ring_remove(neighbours, owner, count, b, a)
                _ring_set(neighbours, owner, count, a, d, first)
                _ring_set(neighbours, owner, count, d, c, first)
                _ring_set(neighbours, owner, count, b, c, second)
                _ring_set(neighbours, owner, count, c, d, second)
                flipped += 1
                break  # this face changed: its other edges are looked at next pass
        total += flipped
        if flipped == 0:
            break
    return total


def flip_edges(
    points: np.ndarray, faces: np.ndarray, normals: np.ndarray, *, passes: int = _FLIP_PASSES
) -> tuple[np.ndarray, int]:
    """Return the faces after valence and Delaunay edge flips guided by the field normals, and
    the flip count (the rule: the module docstring).

    Parameters
    ----------
    points : (n, 3) float
        Vertices in mm (angles are physical on anisotropic grids).
    faces : (m, 3) int
        A closed, consistently oriented 2-manifold.
    normals : (n, 3) float
        Unit outward normals of the field at the vertices (:func:`field_normals`).
    passes : int
        Sweeps over the edges; stops early when one flips nothing.

    Edges are visited in face order, so the result is a function of the mesh
    alone (a mirrored lesion, meshed in its canonical orientation, gets the
    same flips).
    """
    flipped = np.array(faces, dtype=np.int64, order="C", copy=True)
    n_vertices = len(points)
    count = _flip_kernel(
        np.ascontiguousarray(points, dtype=np.float64),
        flipped,
        np.ascontiguousarray(normals, dtype=np.float64),
        int(passes),
        np.full((n_vertices, _MAX_VALENCE), -1, dtype=np.int64),
        np.full((n_vertices, _MAX_VALENCE), -1, dtype=np.int64),
        np.zeros(n_vertices, dtype=np.int64),
    )
    return flipped, int(count)


def spline_projection(
    field: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
    metric: np.ndarray,
    *,
    vertex_normals: np.ndarray | None = None,
    bound: float = 0.25,
    steps: int = 3,
) -> np.ndarray:
    """Return ``vertices`` (index units) moved onto a level set of the field's cubic spline.

    Newton steps on the cubic B-spline interpolant of ``field`` (cropped to
    the vertices' box and a margin). The level is the one that keeps the
    mesh's volume (the trilinear zero set lies inside a convex spline zero set
    by O(h²·curvature); the volume was already set by the caller): one Newton
    step of the level on the projected volume, dV/dc = −area. A vertex whose
    move would exceed ``bound`` nodes stays where it was (on a smooth field
    the moves are 0.03–0.1 node); a move that would fold a
    face (against its previous normal or the field's, ``vertex_normals``) is
    undone (:func:`keep_field_orientation`).
    """
    lowest = np.maximum(np.floor(vertices.min(axis=0)).astype(np.int64) - _SPLINE_MARGIN, 0)
    highest = np.minimum(
        np.ceil(vertices.max(axis=0)).astype(np.int64) + _SPLINE_MARGIN + 1, field.shape
    )
    box = tuple(slice(int(a), int(b)) for a, b in zip(lowest, highest, strict=True))
    if min(b - a for a, b in zip(lowest, highest, strict=True)) < 4:
        return vertices
    sampler = FieldSampler(field[box], order=3)
    offset = lowest.astype(np.float64)
    start = vertices - offset

    def projected_to(level: float, points: np.ndarray) -> np.ndarray:
        moved = sampler.project(points, level=level, steps=int(steps))
        shift = moved - start
        # A long move means grid-scale detail (a one-voxel wall, an unsmoothed
        # tip), where the spline overshoots: such a vertex stays where it was.
        far = np.einsum("ij,ij->i", shift, shift) > bound * bound
        moved[far] = start[far]
        return moved

    projected = projected_to(0.0, start)
    volume = signed_volume(vertices * metric, faces)
    points = (projected + offset) * metric
    level = (signed_volume(points, faces) - volume) / surface_area(points, faces)
    projected = projected_to(level, projected) + offset
    return keep_field_orientation(vertices, projected, faces, metric, vertex_normals=vertex_normals)


def centroidal_relaxation(
    sampler: FieldSampler,
    vertices: np.ndarray,
    faces: np.ndarray,
    metric: np.ndarray,
    *,
    vertex_normals: np.ndarray,
    movable: np.ndarray,
    iterations: int = _CENTROIDAL_SWEEPS,
    step: float = 0.5,
) -> np.ndarray:
    """Return ``vertices`` (index units) after tangential sweeps towards their fans' centroids.

    Each sweep moves every ``movable`` vertex ``step`` of the way towards the
    area-weighted mean of its triangles' centroids, within the tangent plane
    of the field, then back onto the trilinear zero set (two Newton steps):
    a discrete centroidal Voronoi relaxation, which evens out triangle
    *areas* where the umbrella operator of the relaxation evens out edge
    lengths. No vertex moves more than one node (the smallest spacing) from
    where it started; a move that would fold a face, against its normal or
    the field's (``vertex_normals``), is undone.
    """
    start = vertices * metric
    points = start.copy()
    n_vertices = len(vertices)
    corners = faces.reshape(-1)
    bound = float(metric.min())
    for _ in range(int(iterations)):
        a, b, c = points[faces[:, 0]], points[faces[:, 1]], points[faces[:, 2]]
        cross = face_cross(points, faces)
        area = 0.5 * np.sqrt(np.einsum("ij,ij->i", cross, cross))
        weight = np.bincount(corners, weights=np.repeat(area, 3), minlength=n_vertices)
        centroid = (a + b + c) / 3.0
        target = (
            np.stack(
                [
                    np.bincount(
                        corners,
                        weights=np.repeat(area * centroid[:, axis], 3),
                        minlength=n_vertices,
                    )
                    for axis in range(3)
                ],
                axis=1,
            )
            / np.maximum(weight, 1e-300)[:, None]
        )
        normal = field_normals(sampler, points / metric, metric)
        move = target - points
        move -= np.einsum("ij,ij->i", move, normal)[:, None] * normal
        move[~movable] = 0.0
        proposed = sampler.project((points + step * move) / metric) * metric
        shift = proposed - start
        length = np.sqrt(np.einsum("ij,ij->i", shift, shift))
        proposed = start + shift * np.minimum(1.0, bound / np.maximum(length, 1e-12))[:, None]
        points = (
            keep_field_orientation(
                points / metric, proposed / metric, faces, metric, vertex_normals=vertex_normals
            )
            * metric
        )
    return points / metric


def smooth_vertices(faces: np.ndarray, vertex_normals: np.ndarray, n_vertices: int) -> np.ndarray:
    """Return a mask of the vertices whose faces' field normals agree within 25° (not a tip).

    Per face the smallest cosine between its vertices' normals; per vertex
    the smallest over its faces (the values sorted in decreasing order, so
    the last write, the smallest, wins).
    """
    n = vertex_normals[faces]
    cosines = np.minimum(
        np.minimum(
            np.einsum("ij,ij->i", n[:, 0], n[:, 1]), np.einsum("ij,ij->i", n[:, 1], n[:, 2])
        ),
        np.einsum("ij,ij->i", n[:, 2], n[:, 0]),
    )
    order = np.argsort(-cosines, kind="stable")
    smallest = np.ones(n_vertices)
    smallest[faces[order].reshape(-1)] = np.repeat(cosines[order], 3)
    return smallest >= _SMOOTH_COSINE


def keep_field_orientation(
    previous: np.ndarray,
    proposed: np.ndarray,
    faces: np.ndarray,
    metric: np.ndarray,
    *,
    vertex_normals: np.ndarray | None,
) -> np.ndarray:
    """Return ``proposed`` (index units) with the moves that fold a face undone.

    A face folds when it turns by 90° or more against its normal in
    ``previous``, or against the mean field normal of its vertices
    (``vertex_normals``, per vertex, when given): a triangle marching cubes
    made inside out stays as small as it was (sliver removal then takes it)
    instead of being spread by the relaxation.
    """
    world = previous * metric
    before = face_cross(world, faces)
    reference = before if vertex_normals is None else vertex_normals[faces].sum(axis=1)
    kept, _ = revert_folds_with_normals(
        world, proposed * metric, faces, reference, previous_normals=before
    )
    return kept / metric
