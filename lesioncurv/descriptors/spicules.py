"""Spicules: thin protrusions measured against a heat-smoothed copy of the surface itself.

A radiologist calls a margin spiculated when thin protrusions stand out of the
lesion's body: how many, how long and how sharp, relative to the lesion's size.
This module measures that from the mesh alone (vertices, faces and, for the
sharpness, per-vertex mean curvature), with no voxel grid and no data set in
mind:

1. **Reference.** :func:`heat_smoothed` runs one implicit step of heat flow on
   the surface, ``(M + t·L) x̃ = M x`` with the finite-element (cotangent)
   stiffness matrix ``L``, the lumped vertex areas ``M`` and ``t = scale²``
   (mm²), then moves and scales each connected piece back to its centroid and
   enclosed volume. Features much thinner than ``scale`` retract into the body
   (a thin cylinder's curvature is high, so it flows fast); the body, several
   scales wide, barely moves. A sphere stays a sphere of the same radius.
2. **Heights.** :func:`protrusion_heights` is each vertex's displacement
   from its reference position along its own outward normal: ≈ 0 on the
   body, positive where the surface stands out (most at a spicule's tip: by
   how far the tip retracts at this scale, an index of its length rather
   than the length itself), negative in notches.
3. **Regions.** :func:`surface_regions` labels the connected pieces of the
   vertices whose height exceeds a threshold (sparse graph of the mesh edges,
   :func:`scipy.sparse.csgraph.connected_components`); a region whose peak
   stands at least twice the threshold is a spicule.

:func:`spicule_descriptors` reports them size-normalised (heights ÷ R_eq,
area fractions and the tips' H·R_eq), so they are
invariant under rigid motion and under scaling when ``scale`` is a fraction of
R_eq (the default) and ``min_height_mm`` scales too (0 by default). Everything
is vectorised: sparse matrix products, ``np.bincount`` and sorted reductions;
no loop runs over vertices or faces.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sparse
from numpy.typing import ArrayLike

from lesioncurv.descriptors.columns import Column
from lesioncurv.errors import MeshError
from lesioncurv.mesh import components, face_cross, face_volumes, validate_mesh

__all__ = [
    "DEFAULT_SPICULE_HEIGHT",
    "DEFAULT_SPICULE_SCALE",
    "SPICULE_COLUMNS",
    "cotangent_laplacian",
    "heat_smoothed",
    "protrusion_heights",
    "spicule_descriptors",
    "surface_regions",
]

#: Default heat-flow scale of the reference, as a fraction of R_eq.
DEFAULT_SPICULE_SCALE = 0.2
#: Default height threshold of a protrusion, as a fraction of R_eq.
DEFAULT_SPICULE_HEIGHT = 0.05
# A sliver's cotangent is clipped here: it bounds one edge's weight without
# changing any well-shaped triangle (cot 10³ is an angle of 0.06°).
_MAX_COTANGENT = 1e3
# Conjugate gradients: relative residual and an iteration cap (the system is
# M + t·L with t / edge² ≲ 10³; convergence takes tens of iterations).
_CG_TOLERANCE = 1e-6
_CG_MAX_ITERATIONS = 2000


def _mesh(vertices: ArrayLike, faces: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    v, f = validate_mesh(vertices, faces, allow_empty=True, topology=False)
    return v, f.astype(np.int64, copy=False)


def _lumped_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    third = 0.5 * np.linalg.norm(face_cross(vertices, faces), axis=1) / 3.0
    return np.bincount(faces.reshape(-1), weights=np.repeat(third, 3), minlength=len(vertices))


def cotangent_laplacian(
    vertices: ArrayLike, faces: ArrayLike
) -> tuple[sparse.csr_matrix, np.ndarray]:
    """Return ``(L, mass)``: the cotangent stiffness matrix and the lumped vertex areas.

    ``L`` (n × n, symmetric positive semi-definite, rows summing to 0) is the
    linear finite-element Dirichlet matrix, ``(L x)_i = ½ Σ_j (cot α_ij +
    cot β_ij)(x_i − x_j)``; ``mass`` is a third of the area of each vertex's
    faces (mm²), the weights of the descriptors' statistics.
    """
    v, f = _mesh(vertices, faces)
    n = len(v)
    corners = v[f]  # (m, 3 corners, 3 coordinates)
    # the angle at corner c is opposite the edge (c+1, c+2)
    ahead = np.roll(corners, -1, axis=1) - corners
    behind = np.roll(corners, 1, axis=1) - corners
    dots = np.einsum("fci,fci->fc", ahead, behind)
    crosses = np.linalg.norm(np.cross(ahead, behind), axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        cot = np.clip(dots / crosses, -_MAX_COTANGENT, _MAX_COTANGENT)
    cot = np.where(np.isfinite(cot), cot, 0.0)
    i = np.roll(f, -1, axis=1).reshape(-1)
    j = np.roll(f, 1, axis=1).reshape(-1)
    half = 0.5 * cot.reshape(-1)
    weights = sparse.coo_matrix((half, (i, j)), shape=(n, n)).tocsr()
    weights = weights + weights.T
    laplacian = sparse.diags(np.asarray(weights.sum(axis=1)).reshape(-1)) - weights
    return laplacian.tocsr(), _lumped_areas(v, f)


def _block_conjugate_gradients(
    matrix: sparse.csr_matrix, rhs: np.ndarray, start: np.ndarray
) -> np.ndarray:
    """Return the solution of ``matrix @ X = rhs`` (SPD), column by column in one loop.

    Jacobi-preconditioned conjugate gradients on all columns at once (each
    iteration is one sparse product with an (n, k) block); a column stops
    changing once its residual is below the tolerance.
    """
    inverse_diagonal = 1.0 / matrix.diagonal()
    x = start.copy()
    residual = rhs - matrix @ x
    goal = _CG_TOLERANCE * np.maximum(np.linalg.norm(rhs, axis=0), np.finfo(float).tiny)
    z = inverse_diagonal[:, None] * residual
    direction = z.copy()
    rz = np.einsum("ij,ij->j", residual, z)
    for _ in range(_CG_MAX_ITERATIONS):
        active = np.linalg.norm(residual, axis=0) > goal
        if not active.any():
            break
        product = matrix @ direction
        curvature = np.einsum("ij,ij->j", direction, product)
        step = np.where(active, rz / np.where(curvature > 0.0, curvature, 1.0), 0.0)
        x += direction * step
        residual -= product * step
        z = inverse_diagonal[:, None] * residual
        rz_next = np.einsum("ij,ij->j", residual, z)
        beta = np.where(active, rz_next / np.where(rz > 0.0, rz, 1.0), 0.0)
        direction = z + direction * beta
        rz = rz_next
    return x


def _restore_pieces(
    smoothed: np.ndarray, original: np.ndarray, faces: np.ndarray, mass: np.ndarray
) -> np.ndarray:
    """Return ``smoothed`` with each connected piece moved to the original's centroid and
    scaled to its enclosed volume (heat flow shrinks a sphere; this undoes exactly that)."""
    count, piece = components(faces, len(original))
    weight = np.bincount(piece, weights=mass, minlength=count)
    weight = np.where(weight > 0.0, weight, 1.0)

    def centroids(points: np.ndarray) -> np.ndarray:
        sums = [np.bincount(piece, weights=mass * points[:, a], minlength=count) for a in range(3)]
        return np.stack(sums, axis=1) / weight[:, None]

    face_piece = piece[faces[:, 0]]
    before = np.bincount(face_piece, weights=face_volumes(original, faces), minlength=count)
    after = np.bincount(face_piece, weights=face_volumes(smoothed, faces), minlength=count)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = before / after
    factor = np.where(np.isfinite(ratio) & (ratio > 0.0), np.cbrt(ratio), 1.0)
    centre, moved = centroids(original), centroids(smoothed)
    return centre[piece] + (smoothed - moved[piece]) * factor[piece, None]


def heat_smoothed(vertices: ArrayLike, faces: ArrayLike, *, scale_mm: float) -> np.ndarray:
    """Return the vertices after one implicit heat-flow step of time ``scale_mm²``.

    Solves ``(M + t·L) x̃ = M x`` (see :func:`cotangent_laplacian`) by
    conjugate gradients, then restores each connected piece's centroid and
    enclosed volume. ``scale_mm`` 0 returns the vertices unchanged.

    Raises
    ------
    MeshError
        Bad vertex or face arrays, or a negative or non-finite scale.
    """
    v, f = _mesh(vertices, faces)
    if not (math.isfinite(scale_mm) and scale_mm >= 0.0):
        raise MeshError(f"<array>: scale_mm must be a finite number ≥ 0; got {scale_mm!r}")
    if scale_mm == 0.0 or len(f) == 0:
        return v.copy()
    laplacian, mass = cotangent_laplacian(v, f)
    # unreferenced vertices have no area: keep them where they are
    mass = np.where(mass > 0.0, mass, np.max(mass, initial=1.0))
    system = (sparse.diags(mass) + scale_mm**2 * laplacian).tocsr()
    smoothed = _block_conjugate_gradients(system, mass[:, None] * v, v)
    return _restore_pieces(smoothed, v, f, mass)


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    cross = face_cross(vertices, faces)  # area-weighted face normals
    n = len(vertices)
    normals = np.stack(
        [np.bincount(faces.reshape(-1), weights=np.repeat(cross[:, a], 3), minlength=n)
         for a in range(3)],
        axis=1,
    )  # fmt: skip
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return np.divide(normals, length, out=np.zeros_like(normals), where=length > 0.0)


def protrusion_heights(vertices: ArrayLike, faces: ArrayLike, *, scale_mm: float) -> np.ndarray:
    """Return each vertex's signed height (mm) above the heat-smoothed surface.

    The height of vertex i is ``(x_i − x̃_i) · n_i`` with ``x̃`` the
    :func:`heat_smoothed` vertices and ``n`` the surface's own outward
    (area-weighted) vertex normals: ≈ 0 on the body, positive where the
    surface stands out of its smoothed self (most at a spicule's tip, by how
    far the tip retracts at this scale), negative in notches.
    """
    v, f = _mesh(vertices, faces)
    return _heights(v, f, heat_smoothed(v, f, scale_mm=scale_mm))


def _heights(vertices: np.ndarray, faces: np.ndarray, reference: np.ndarray) -> np.ndarray:
    # Along the surface's own normal, not the reference's: where a thin spicule
    # retracts, the reference crumples and its normals point anywhere.
    displacement = vertices - reference
    return np.einsum("ij,ij->i", displacement, _vertex_normals(vertices, faces))


def surface_regions(faces: ArrayLike, selected: ArrayLike) -> tuple[np.ndarray, int]:
    """Return ``(labels, count)``: connected regions of the selected vertices.

    Two selected vertices are in one region when a path of mesh edges joins
    them through selected vertices only. ``labels`` is ``-1`` for the others
    and ``0 … count − 1`` otherwise (numbered by their lowest vertex).
    """
    chosen = np.asarray(selected, dtype=bool).reshape(-1)
    _, labels = components(faces, chosen.size, within=chosen)
    labels = np.where(chosen, labels, -1)
    found, labels[chosen] = np.unique(labels[chosen], return_inverse=True)
    return labels, int(found.size)


def _region_maxima(labels: np.ndarray, count: int, values: np.ndarray) -> np.ndarray:
    """Return the largest value of each region (sorted by label, then a reduceat)."""
    inside = labels >= 0
    order = np.argsort(labels[inside], kind="stable")
    grouped = values[inside][order]
    starts = np.searchsorted(labels[inside][order], np.arange(count))
    return np.maximum.reduceat(grouped, starts) if count else np.zeros(0)


#: Columns of :func:`spicule_descriptors`, in order (name, unit, meaning).
SPICULE_COLUMNS: tuple[Column, ...] = (
    Column(
        "spicule_count",
        "1",
        "spicules: connected regions above the threshold t whose peak stands ≥ 2t above the "
        "heat-smoothed surface (t = max(0.05 R_eq, half the smallest voxel spacing) in a row, "
        "scale 0.2 R_eq)",
    ),
    Column("spicule_area_fraction", "1", "area fraction of the spicules"),
    Column("spicule_height_mean_norm", "1", "mean peak height of the spicules ÷ R_eq (0: none)"),
    Column("spicule_tip_H_norm", "1", "mean over spicules of the largest H·R_eq (0: none)"),
    Column("protrusion_fraction", "1", "area fraction more than t above the heat-smoothed surface"),
    Column(
        "indentation_fraction", "1", "area fraction more than t below the heat-smoothed surface"
    ),
    Column(
        "height_rms_norm", "1", "area-weighted RMS height over the heat-smoothed surface ÷ R_eq"
    ),
    Column("height_max_norm", "1", "largest height over the heat-smoothed surface ÷ R_eq"),
    Column("height_min_norm", "1", "deepest point below the heat-smoothed surface ÷ R_eq (≤ 0)"),
    Column("roughness", "1", "surface area ÷ the heat-smoothed surface's area − 1"),
)


def spicule_descriptors(
    vertices: ArrayLike,
    faces: ArrayLike,
    *,
    r_eq: float,
    mean_curvature: ArrayLike | None = None,
    scale: float = DEFAULT_SPICULE_SCALE,
    height: float = DEFAULT_SPICULE_HEIGHT,
    min_height_mm: float = 0.0,
) -> dict[str, float]:
    """Return the spicule descriptors of one surface (keys: :data:`SPICULE_COLUMNS`).

    Parameters
    ----------
    vertices, faces : array_like
        A closed mesh in mm (outward faces).
    r_eq : float, keyword-only
        Equivalent-sphere radius (mm) that normalises lengths and sets the
        scales; not positive or not finite gives NaN everywhere.
    mean_curvature : (n,) array_like, optional, keyword-only
        Per-vertex H (1/mm) for ``spicule_tip_H_norm`` (NaN without it).
    scale : float, keyword-only
        Heat-flow scale of the reference, × R_eq.
    height : float, keyword-only
        Height threshold of a protrusion (and of a notch), × R_eq.
    min_height_mm : float, keyword-only
        Smallest threshold in mm, against the staircase a voxel grid leaves
        on a smooth surface (a row passes half the smallest voxel spacing).

    Returns
    -------
    dict of str to float
        Counts as floats; an empty mesh gives NaN (count 0).
    """
    v, f = _mesh(vertices, faces)
    names = [column.name for column in SPICULE_COLUMNS]
    if not (math.isfinite(r_eq) and r_eq > 0.0) or len(f) == 0:
        return dict.fromkeys(names, float("nan"))
    reference = heat_smoothed(v, f, scale_mm=scale * r_eq)
    h = _heights(v, f, reference)
    area = _lumped_areas(v, f)
    total = float(area.sum())
    threshold = max(height * r_eq, float(min_height_mm))
    labels, count = surface_regions(f, h > threshold)
    peaks = _region_maxima(labels, count, h)
    spicule = peaks >= 2.0 * threshold
    region_area = np.bincount(labels[labels >= 0], weights=area[labels >= 0], minlength=count)
    tips = np.full(count, np.nan)
    if mean_curvature is not None:
        curvature = np.asarray(mean_curvature, dtype=np.float64).reshape(-1)
        if curvature.shape != (len(v),):
            raise MeshError(
                f"<array>: mean_curvature has shape {curvature.shape}, expected ({len(v)},)"
            )
        tips = _region_maxima(labels, count, np.nan_to_num(curvature, nan=-np.inf) * r_eq)
    any_spicule = bool(spicule.any())
    reference_area = float(np.linalg.norm(face_cross(reference, f), axis=1).sum() / 2.0)
    return {
        "spicule_count": float(spicule.sum()),
        "spicule_area_fraction": float(region_area[spicule].sum() / total),
        "spicule_height_mean_norm": float(peaks[spicule].mean() / r_eq) if any_spicule else 0.0,
        "spicule_tip_H_norm": float(np.mean(tips[spicule])) if any_spicule else 0.0,
        "protrusion_fraction": float(area[h > threshold].sum() / total),
        "indentation_fraction": float(area[h < -threshold].sum() / total),
        "height_rms_norm": float(np.sqrt(np.sum(area * h * h) / total) / r_eq),
        "height_max_norm": float(h.max() / r_eq),
        "height_min_norm": float(h.min() / r_eq),
        "roughness": total / reference_area - 1.0 if reference_area > 0.0 else float("nan"),
    }
