"""Spicule descriptors (lesioncurv.descriptors.spicules): analytic cases and invariances."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from skimage.measure import marching_cubes

from lesioncurv.descriptors.spicules import (
    SPICULE_COLUMNS,
    cotangent_laplacian,
    heat_smoothed,
    protrusion_heights,
    spicule_descriptors,
    surface_regions,
)
from lesioncurv.errors import MeshError
from lesioncurv.mesh import signed_volume


def _icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Return a unit icosphere (outward faces) subdivided ``subdivisions`` times."""
    t = (1.0 + 5.0**0.5) / 2.0
    v = np.array(
        [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
         [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]],
        dtype=float,
    )  # fmt: skip
    f = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]],
    )  # fmt: skip
    for _ in range(subdivisions):
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        unique, inverse = np.unique(edges, axis=0, return_inverse=True)
        middle = len(v) + inverse.reshape(3, -1).T  # midpoints of edges 01, 12, 20
        v = np.vstack([v, v[unique].mean(axis=1)])
        a, b, c = f.T
        ab, bc, ca = middle.T
        f = np.concatenate(
            [np.stack(x, axis=1) for x in ((a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca))]
        )
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v, f


SPHERE = _icosphere(5)  # 10 242 vertices, edges ≈ 0.03 of the radius


#: Axis directions of the cones, far apart from each other.
_CONE_AXES = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float
)


@functools.cache
def _ball_with_cones(
    k: int, *, radius: float = 8.0, length: float = 6.0, base: float = 1.0, step: float = 0.35
) -> tuple[np.ndarray, np.ndarray]:
    """Return the marching-cubes mesh (outward faces) of a ball of ``radius`` mm with
    ``k`` thin cones ``length`` mm beyond it, ``base`` mm in radius, on a ``step`` mm grid."""
    grid = np.arange(-radius - length - 2.0, radius + length + 2.0, step)
    points = np.stack(np.meshgrid(grid, grid, grid, indexing="ij"), axis=-1)
    field = np.linalg.norm(points, axis=-1) - radius
    for axis in _CONE_AXES[:k]:
        along = points @ axis
        across = np.linalg.norm(points - along[..., None] * axis, axis=-1)
        cone_radius = base * np.clip((radius + length - along) / (length + 1.0), 0.0, None)
        cone = np.maximum(
            across - cone_radius, np.maximum(along - radius - length, radius - 1 - along)
        )
        field = np.minimum(field, cone)
    vertices, faces, _, _ = marching_cubes(field, 0.0, spacing=(step, step, step))
    vertices += grid[0]
    if signed_volume(vertices, faces) < 0:
        faces = faces[:, ::-1]
    return vertices, np.ascontiguousarray(faces, dtype=np.int64)


def _r_eq(vertices: np.ndarray, faces: np.ndarray) -> float:
    return float(np.cbrt(3.0 * signed_volume(vertices, faces) / (4.0 * np.pi)))


def test_sphere_has_no_spicules_and_stays_itself():
    unit, faces = SPHERE
    vertices = 10.0 * unit
    smoothed = heat_smoothed(vertices, faces, scale_mm=3.0)
    # one heat step shrinks a sphere uniformly; the volume restoration undoes it
    np.testing.assert_allclose(np.linalg.norm(smoothed, axis=1), 10.0, rtol=5e-4)
    assert signed_volume(smoothed, faces) == pytest.approx(signed_volume(vertices, faces))
    heights = protrusion_heights(vertices, faces, scale_mm=3.0)
    assert np.abs(heights).max() < 2e-3
    d = spicule_descriptors(vertices, faces, r_eq=10.0, mean_curvature=np.full(len(unit), 0.1))
    assert list(d) == [column.name for column in SPICULE_COLUMNS]
    assert d["spicule_count"] == 0.0 and d["protrusion_fraction"] == 0.0
    assert d["indentation_fraction"] == 0.0 and d["spicule_tip_H_norm"] == 0.0
    assert d["height_rms_norm"] < 1e-4 and abs(d["roughness"]) < 1e-6


@pytest.mark.parametrize("k", [0, 1, 3, 6])
def test_ball_with_k_thin_cones_has_k_spicules(k):
    vertices, faces = _ball_with_cones(k)
    r_eq = _r_eq(vertices, faces)
    d = spicule_descriptors(vertices, faces, r_eq=r_eq)
    assert d["spicule_count"] == k
    if k == 0:
        assert d["protrusion_fraction"] == 0.0 and d["spicule_height_mean_norm"] == 0.0
        return
    # the 6 mm tips retract by 1-2 mm at the default scale (0.2 R_eq = 1.6 mm)
    assert 1.0 < d["spicule_height_mean_norm"] * r_eq < 2.5
    assert 0.0 < d["spicule_area_fraction"] < 0.01 * k
    assert d["roughness"] > 0.0
    assert np.isnan(d["spicule_tip_H_norm"])  # no mean curvature given


def test_more_cones_more_protrusion():
    few = spicule_descriptors(*_ball_with_cones(1), r_eq=8.0)
    many = spicule_descriptors(*_ball_with_cones(6), r_eq=8.0)
    assert many["protrusion_fraction"] > few["protrusion_fraction"]
    assert many["height_rms_norm"] > few["height_rms_norm"]


def test_invariant_under_rigid_motion():
    vertices, faces = _ball_with_cones(3)
    h = 1.0 / np.linalg.norm(vertices, axis=1)
    rotation = Rotation.from_euler("zyx", [33.0, -71.0, 12.0], degrees=True).as_matrix()
    moved = vertices @ rotation.T + np.array([120.0, -40.0, 7.5])
    before = spicule_descriptors(vertices, faces, r_eq=8.0, mean_curvature=h)
    after = spicule_descriptors(moved, faces, r_eq=8.0, mean_curvature=h)
    assert before["spicule_count"] == 3
    for name, value in before.items():
        # conjugate gradients stop at a relative residual of 1e-6
        assert after[name] == pytest.approx(value, rel=1e-4, abs=1e-6), name


def test_invariant_under_scaling_and_size_normalised():
    vertices, faces = _ball_with_cones(3)
    h = 1.0 / np.linalg.norm(vertices, axis=1)
    before = spicule_descriptors(vertices, faces, r_eq=8.0, mean_curvature=h)
    scale = 2.5
    after = spicule_descriptors(vertices * scale, faces, r_eq=8.0 * scale, mean_curvature=h / scale)
    for name, value in before.items():
        assert after[name] == pytest.approx(value, rel=1e-4, abs=1e-6), name
    # heights in mm grow with the lesion; their _norm values above did not
    raw = protrusion_heights(vertices, faces, scale_mm=2.0)
    scaled = protrusion_heights(vertices * scale, faces, scale_mm=2.0 * scale)
    np.testing.assert_allclose(scaled, raw * scale, rtol=1e-4, atol=1e-5)


def test_min_height_hides_protrusions_lower_than_it():
    vertices, faces = _ball_with_cones(3)
    assert spicule_descriptors(vertices, faces, r_eq=8.0)["spicule_count"] == 3
    assert spicule_descriptors(vertices, faces, r_eq=8.0, min_height_mm=5.0)["spicule_count"] == 0


def test_surface_regions_are_connected_selected_pieces():
    unit, faces = SPHERE
    north, south = unit[:, 2] > 0.9, unit[:, 2] < -0.9
    labels, count = surface_regions(faces, north | south)
    assert count == 2
    assert set(labels[north]) == {labels[north][0]} and labels[north][0] != labels[south][0]
    assert (labels[~(north | south)] == -1).all()
    assert surface_regions(faces, np.zeros(len(unit), bool))[1] == 0


def test_cotangent_laplacian_is_the_mean_curvature_normal():
    unit, faces = SPHERE
    vertices = 5.0 * unit
    laplacian, mass = cotangent_laplacian(vertices, faces)
    assert abs(laplacian - laplacian.T).max() < 1e-12
    np.testing.assert_allclose(np.asarray(laplacian.sum(axis=1)).ravel(), 0.0, atol=1e-9)
    assert mass.sum() == pytest.approx(4 * np.pi * 25.0, rel=1e-3)
    # L x / mass = 2 H n with H = 1/R on a sphere (to 0.5 % away from the 12
    # vertices of valence 5, where the icosphere's triangles are distorted)
    normal_curvature = (laplacian @ vertices) / mass[:, None]
    error = np.linalg.norm(normal_curvature - 2.0 / 5.0 * unit, axis=1)
    assert np.quantile(error, 0.99) < 0.002


def test_bad_input_raises_or_gives_nan():
    vertices, faces = _ball_with_cones(1)
    nan = spicule_descriptors(vertices, faces, r_eq=float("nan"))
    assert all(np.isnan(value) for value in nan.values())
    with pytest.raises(MeshError, match="mean_curvature"):
        spicule_descriptors(vertices, faces, r_eq=10.0, mean_curvature=np.zeros(3))
    with pytest.raises(MeshError, match="scale_mm"):
        heat_smoothed(vertices, faces, scale_mm=-1.0)
    with pytest.raises(MeshError):
        spicule_descriptors(vertices[:, :2], faces, r_eq=10.0)
    empty = spicule_descriptors(np.zeros((0, 3)), np.zeros((0, 3), int), r_eq=1.0)
    assert all(np.isnan(value) for value in empty.values())
