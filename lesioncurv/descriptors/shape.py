"""IBSI morphological (shape) features of one lesion.

Definitions follow the Image Biomarker Standardisation Initiative reference
manual (Zwanenburg et al., Radiology 295:328–338, 2020; arXiv:1612.07003),
section "Morphological features", for the mesh-based features; the values of
its digital phantom are reproduced by the tests (``tests/data/ibsi/REFERENCE.md``).

Conventions
-----------
- ``V`` is the **signed** mesh volume ``Σ a·(b × c)/6`` over faces. IBSI takes
  its absolute value; here a consistently outward mesh (the contract of
  :class:`lesioncurv.surface.Surface`) has ``V > 0``, and a negative value
  reveals an inverted mesh instead of hiding it. Features that need a
  positive volume (``r_eq``, the densities) are NaN when ``V ≤ 0``.
- ``A = Σ |ab × ac|/2``.
- Axis lengths are ``4·sqrt(λ)`` of the eigenvalues ``λ_major ≥ λ_minor ≥
  λ_least`` of the covariance of the voxel centres. The default is the
  sample covariance (divided by N − 1): it reproduces the IBSI phantom's
  reference values (11.4 / 9.31 / 8.54 mm; dividing by N gives 11.33 / 9.24 /
  8.48). PyRadiomics divides by N (``covariance_ddof=0`` reproduces its
  values), so its axis lengths are smaller by ``sqrt((N − 1)/N)``.
  Elongation and flatness do not depend on this choice.
- The axis-aligned bounding box (AABB) is taken along ``box_axes`` (default:
  the world axes); :func:`surface_shape_features` uses the image grid's axes.

Bad values
----------
Malformed arrays (wrong shapes, face indices out of range, non-finite
coordinates) raise :class:`lesioncurv.errors.MeshError`. A well-formed but
degenerate input (empty mesh, a flat or single-voxel lesion) never raises:
the undefined features are NaN and ``n_undefined`` (``shape_n_undefined`` in a row)
counts them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from lesioncurv import mesh
from lesioncurv.descriptors.columns import Column

if TYPE_CHECKING:
    from lesioncurv.surface.types import Surface

__all__ = [
    "SHAPE_FEATURES",
    "ShapeFeature",
    "axis_lengths",
    "convex_hull_measures",
    "euler_characteristic",
    "maximum_diameter",
    "mesh_surface_area",
    "mesh_volume",
    "shape_feature_names",
    "shape_features",
    "surface_shape_features",
]


def shape_feature_names(*, prefix: str = "") -> list[str]:
    """Return the ordered column names of :func:`shape_features`."""
    return [prefix + feature.name for feature in SHAPE_FEATURES]


def _check_mesh(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the checked arrays (:func:`lesioncurv.mesh.validate_mesh`; an empty mesh passes,
    its features are NaN, and the edges are not checked: the surfaces' are at meshing)."""
    return mesh.validate_mesh(vertices, faces, allow_empty=True, topology=False)


def mesh_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Return the signed volume ``Σ a·(b × c)/6`` enclosed by a triangle mesh, in mm³.

    Positive for faces counter-clockwise seen from outside; 0 for an empty mesh.
    The tetrahedra have their apex at the world origin, as IBSI writes the sum
    (:func:`lesioncurv.mesh.signed_volume`).
    """
    v, f = _check_mesh(vertices, faces)
    return mesh.signed_volume(v, f, origin=np.zeros(3))


def mesh_surface_area(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Return the area ``Σ |ab × ac|/2`` of a triangle mesh, in mm²."""
    v, f = _check_mesh(vertices, faces)
    return mesh.surface_area(v, f)


def euler_characteristic(vertices: np.ndarray, faces: np.ndarray) -> int:
    """Return ``χ = V − E + F`` of a triangle mesh.

    ``V`` counts the vertices used by some face (unreferenced vertices are not
    part of the surface), ``E`` the distinct undirected edges, ``F`` the faces.
    A closed genus-g surface has ``χ = 2 − 2g``; several shells add up
    (:func:`lesioncurv.mesh.euler_characteristic`).
    """
    _, f = _check_mesh(vertices, faces)
    return mesh.euler_characteristic(f)


def _hull_or_none(points: np.ndarray) -> ConvexHull | None:
    if points.shape[0] < 4:
        return None
    try:
        return ConvexHull(points)
    except (QhullError, ValueError):
        return None


def _max_pairwise_distance(points: np.ndarray, *, chunk_entries: int = 4_000_000) -> float:
    if points.shape[0] < 2:
        return 0.0 if points.shape[0] == 1 else np.nan
    # |a − b|² = |a|² + |b|² − 2a·b with BLAS, row chunks of ≤ chunk_entries distances;
    # centring keeps the cancellation error near 1e-16·diameter². The farthest pair
    # found is then measured exactly.
    x = points - points.mean(axis=0)
    squared = np.einsum("ij,ij->i", x, x)
    rows = max(1, chunk_entries // x.shape[0])
    best, best_pair = -np.inf, (0, 0)
    for start in range(0, x.shape[0], rows):
        stop = min(start + rows, x.shape[0])
        # Pairs (i, j) with j ≥ start only: the others were seen by an earlier block.
        d2 = x[start:stop] @ x[start:].T
        d2 *= -2.0
        d2 += squared[start:]
        d2 += squared[start:stop, None]
        i, j = np.unravel_index(int(np.argmax(d2)), d2.shape)
        if d2[i, j] > best:
            best, best_pair = float(d2[i, j]), (start + int(i), start + int(j))
    return float(np.linalg.norm(points[best_pair[0]] - points[best_pair[1]]))


def _diameter_from(points: np.ndarray, hull: ConvexHull | None) -> float:
    candidates = points[hull.vertices] if hull is not None else np.unique(points, axis=0)
    return _max_pairwise_distance(candidates)


def maximum_diameter(vertices: np.ndarray) -> float:
    """Return the largest distance between two vertices, in mm.

    The farthest pair lies on the convex hull, so distances are taken between
    hull vertices only (all pairs, in chunks); when the hull is degenerate
    (coplanar or fewer than four points) all vertices are used. NaN for no
    vertex, 0 for one.
    """
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    return _diameter_from(v, _hull_or_none(v))


def convex_hull_measures(vertices: np.ndarray) -> tuple[float, float]:
    """Return ``(volume, area)`` of the convex hull of the vertices (NaN if degenerate)."""
    hull = _hull_or_none(np.asarray(vertices, dtype=np.float64).reshape(-1, 3))
    if hull is None:
        return (np.nan, np.nan)
    return (float(hull.volume), float(hull.area))


def axis_lengths(voxel_centres: np.ndarray, *, ddof: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Return IBSI ``(lengths, eigenvalues)`` of the voxel-centre distribution.

    Parameters
    ----------
    voxel_centres : ndarray, shape (k, 3)
        World coordinates (mm) of the lesion's voxel centres.
    ddof : int, keyword-only
        The covariance divides by ``k − ddof``: 1 (sample covariance, IBSI's
        reference values) or 0 (population, PyRadiomics).

    Returns
    -------
    lengths : ndarray, shape (3,)
        Major, minor and least axis lengths ``4·sqrt(λ)`` in mm.
    eigenvalues : ndarray, shape (3,)
        ``λ_major ≥ λ_minor ≥ λ_least`` (mm²) of the covariance; tiny
        negative round-off is clipped to 0. NaN when ``k ≤ ddof``.
    """
    x = np.asarray(voxel_centres, dtype=np.float64).reshape(-1, 3)
    if ddof not in (0, 1):
        raise ValueError(f"ddof must be 0 or 1, got {ddof!r}")
    if x.shape[0] <= ddof or x.shape[0] == 0:
        nan3 = np.full(3, np.nan)
        return nan3, nan3.copy()
    centred = x - x.mean(axis=0)
    covariance = centred.T @ centred / (x.shape[0] - ddof)
    eigenvalues = np.clip(np.linalg.eigvalsh(covariance)[::-1], 0.0, None)
    return 4.0 * np.sqrt(eigenvalues), eigenvalues


def _ratio(numerator: float, denominator: float) -> float:
    if not (np.isfinite(numerator) and np.isfinite(denominator)) or denominator == 0.0:
        return np.nan
    return numerator / denominator


class _Measures(NamedTuple):
    """The measures of one lesion that every shape feature is a formula of."""

    volume: float  # signed mesh volume V
    area: float  # mesh area A
    voxel_count: int
    voxel_volume: float
    sphere_term: float  # (36πV²)^(1/3), the area of the sphere of volume V
    lengths: np.ndarray  # major, minor, least axis length
    eigenvalues: np.ndarray  # λ_major ≥ λ_minor ≥ λ_least
    diameter: float
    box_volume: float
    box_area: float
    hull_volume: float
    hull_area: float
    euler_characteristic: int

    @property
    def positive(self) -> bool:
        """Whether V > 0 (the densities and r_eq need it)."""
        return self.volume > 0.0


#: Every shape feature but the NaN count: its column beside its formula, in output order.
_FORMULAS: tuple[tuple[Column, Callable[[_Measures], float]], ...] = (
    (
        Column("mesh_volume", "mm³", "signed mesh volume V = Σ a·(b×c)/6 (IBSI: volume (mesh))"),
        lambda m: m.volume,
    ),
    (
        Column("voxel_volume", "mm³", "voxel count × voxel volume (IBSI: volume (voxel counting))"),
        lambda m: float(m.voxel_count * m.voxel_volume),
    ),
    (
        Column("voxel_count", "1", "number of voxels in the lesion"),
        lambda m: float(m.voxel_count),
    ),
    (
        Column("surface_area", "mm²", "mesh area A = Σ |ab×ac|/2 (IBSI: surface area (mesh))"),
        lambda m: m.area,
    ),
    (
        Column("surface_to_volume_ratio", "1/mm", "A/V"),
        lambda m: _ratio(m.area, m.volume) if m.positive else np.nan,
    ),
    (
        Column("compactness_1", "1", "V/(π^½ A^{3/2})"),
        lambda m: _ratio(m.volume, float(np.sqrt(np.pi) * m.area**1.5)),
    ),
    (
        Column("compactness_2", "1", "36πV²/A³"),
        lambda m: _ratio(36.0 * np.pi * m.volume**2, m.area**3),
    ),
    (
        Column("spherical_disproportion", "1", "A/(36πV²)^{1/3}"),
        lambda m: _ratio(m.area, m.sphere_term),
    ),
    (
        Column("sphericity", "1", "(36πV²)^{1/3}/A (1 for a sphere)"),
        lambda m: _ratio(m.sphere_term, m.area),
    ),
    (
        Column("asphericity", "1", "(A³/(36πV²))^{1/3} − 1 (0 for a sphere)"),
        lambda m: _ratio(m.area, m.sphere_term) - 1.0,
    ),
    (
        Column(
            "maximum_3d_diameter", "mm", "largest distance between two mesh vertices (on the hull)"
        ),
        lambda m: m.diameter,
    ),
    (
        Column("major_axis_length", "mm", "4·sqrt(λ_major) of the voxel-centre covariance"),
        lambda m: float(m.lengths[0]),
    ),
    (
        Column("minor_axis_length", "mm", "4·sqrt(λ_minor) of the voxel-centre covariance"),
        lambda m: float(m.lengths[1]),
    ),
    (
        Column("least_axis_length", "mm", "4·sqrt(λ_least) of the voxel-centre covariance"),
        lambda m: float(m.lengths[2]),
    ),
    (
        Column("elongation", "1", "sqrt(λ_minor/λ_major)"),
        lambda m: float(np.sqrt(_ratio(float(m.eigenvalues[1]), float(m.eigenvalues[0])))),
    ),
    (
        Column("flatness", "1", "sqrt(λ_least/λ_major)"),
        lambda m: float(np.sqrt(_ratio(float(m.eigenvalues[2]), float(m.eigenvalues[0])))),
    ),
    (
        Column(
            "volume_density_aabb", "1", "V / volume of the axis-aligned bounding box of the mesh"
        ),
        lambda m: _ratio(m.volume, m.box_volume) if m.positive else np.nan,
    ),
    (
        Column("area_density_aabb", "1", "A / area of the axis-aligned bounding box of the mesh"),
        lambda m: _ratio(m.area, m.box_area),
    ),
    (
        Column("volume_density_convex_hull", "1", "V / volume of the mesh's convex hull"),
        lambda m: _ratio(m.volume, m.hull_volume) if m.positive else np.nan,
    ),
    (
        Column("area_density_convex_hull", "1", "A / area of the mesh's convex hull"),
        lambda m: _ratio(m.area, m.hull_area),
    ),
    (
        Column(
            "euler_characteristic",
            "1",
            "χ = V − E + F of the mesh (2 per closed sphere-like shell)",
        ),
        lambda m: float(m.euler_characteristic),
    ),
    (
        Column("r_eq", "mm", "radius of the sphere of the same volume, (3V/4π)^{1/3}"),
        lambda m: float((3.0 * m.volume / (4.0 * np.pi)) ** (1.0 / 3.0)) if m.positive else np.nan,
    ),
)
_N_UNDEFINED = Column("n_undefined", "1", "number of NaN shape features in this row")

#: Every shape column, in output order.
SHAPE_FEATURES: tuple[Column, ...] = (*(column for column, _ in _FORMULAS), _N_UNDEFINED)

#: The record of a shape column (the same as every other column's).
ShapeFeature = Column


def shape_features(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    voxel_centres: np.ndarray,
    voxel_volume: float,
    box_axes: np.ndarray | None = None,
    covariance_ddof: int = 1,
    prefix: str = "",
) -> dict[str, float]:
    """Return the IBSI shape features of one lesion as a flat dict of floats.

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
        Mesh vertices in world mm.
    faces : ndarray of int, shape (m, 3)
        Triangles, counter-clockwise seen from outside.
    voxel_centres : ndarray, shape (k, 3), keyword-only
        World coordinates of the lesion's voxel centres (k = voxel count).
    voxel_volume : float, keyword-only
        Volume of one voxel in mm³.
    box_axes : ndarray, shape (3, 3), optional, keyword-only
        Orthonormal columns along which the bounding box is aligned
        (default: the world axes).
    covariance_ddof : int, keyword-only
        See :func:`axis_lengths`: 1 (IBSI, default) or 0 (PyRadiomics).
    prefix : str, keyword-only
        Prepended to every key.

    Returns
    -------
    dict
        Keys :func:`shape_feature_names` in that order; see
        :data:`SHAPE_FEATURES` for units and meanings.
    """
    v, f = _check_mesh(vertices, faces)
    centres = np.asarray(voxel_centres, dtype=np.float64).reshape(-1, 3)
    volume = mesh_volume(v, f)
    area = mesh_surface_area(v, f)
    used = v[np.unique(f)] if f.size else v[:0]
    with np.errstate(divide="ignore", invalid="ignore"):
        sphere_term = (36.0 * np.pi * volume**2) ** (1.0 / 3.0)
        lengths, eigenvalues = axis_lengths(centres, ddof=covariance_ddof)
        hull = _hull_or_none(used)
        hull_volume = float(hull.volume) if hull is not None else np.nan
        hull_area = float(hull.area) if hull is not None else np.nan
        axes = np.eye(3) if box_axes is None else np.asarray(box_axes, dtype=np.float64)
        if used.shape[0]:
            local = used @ axes
            extent = local.max(axis=0) - local.min(axis=0)
            box_volume = float(np.prod(extent))
            box_area = float(
                2.0 * (extent[0] * extent[1] + extent[1] * extent[2] + extent[2] * extent[0])
            )
        else:
            box_volume = box_area = np.nan
        measures = _Measures(
            volume=volume,
            area=area,
            voxel_count=centres.shape[0],
            voxel_volume=float(voxel_volume),
            sphere_term=float(sphere_term),
            lengths=lengths,
            eigenvalues=eigenvalues,
            diameter=_diameter_from(used, hull),
            box_volume=box_volume,
            box_area=box_area,
            hull_volume=hull_volume,
            hull_area=hull_area,
            euler_characteristic=euler_characteristic(v, f),
        )
        row = {prefix + column.name: float(formula(measures)) for column, formula in _FORMULAS}
    row[prefix + _N_UNDEFINED.name] = float(sum(1 for x in row.values() if not np.isfinite(x)))
    return row


def surface_shape_features(surface: Surface, *, prefix: str = "") -> dict[str, float]:
    """Return :func:`shape_features` of a :class:`~lesioncurv.surface.Surface`.

    The voxel centres, voxel volume and box axes (the image grid's axes when
    the region's affine is orthogonal, else the world axes) come from the
    surface's ``region`` and ``region_affine``.
    """
    columns = np.asarray(surface.region_affine, dtype=np.float64)[:3, :3]
    lengths = np.linalg.norm(columns, axis=0)
    box_axes = None
    if np.all(lengths > 0.0):
        unit = columns / lengths
        if np.allclose(unit.T @ unit, np.eye(3), atol=1e-6):
            box_axes = unit
    return shape_features(
        surface.vertices,
        surface.faces,
        voxel_centres=surface.voxel_centres(),
        voxel_volume=surface.voxel_volume,
        box_axes=box_axes,
        prefix=prefix,
    )
