"""Curvature integrals and slice-axis alignment on analytic fields over an icosphere."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from lesioncurv.descriptors import (
    bending_energy,
    folding_index,
    gaussian_curvature_integral,
    intrinsic_curvature_index,
    mean_curvature_integral,
    slice_axis_alignment,
    slice_axis_from_affine,
)
from lesioncurv.errors import MeshError

R = 6.0


@pytest.fixture(scope="module")
def sphere():
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=R)
    vertex_area = np.zeros(len(mesh.vertices))
    np.add.at(vertex_area, mesh.faces.ravel(), np.repeat(mesh.area_faces / 3.0, 3))
    # Scale the weights to the true sphere's area, so the analytic values are exact.
    exact_area = vertex_area * (4 * np.pi * R**2 / vertex_area.sum())
    return mesh, vertex_area, exact_area


def test_sphere_integrals(sphere):
    mesh, area, exact = sphere
    n = len(mesh.vertices)
    H, G = np.full(n, 1 / R), np.full(n, 1 / R**2)
    k1 = k2 = np.full(n, 1 / R)
    assert mean_curvature_integral(H, exact) == pytest.approx(4 * np.pi * R, rel=1e-12)
    assert gaussian_curvature_integral(G, exact) == pytest.approx(4 * np.pi, rel=1e-12)
    assert bending_energy(k1, k2, exact) == pytest.approx(8 * np.pi, rel=1e-12)
    assert folding_index(k1, k2, exact) == 0.0
    assert intrinsic_curvature_index(G, exact) == pytest.approx(1.0, rel=1e-12)
    # With the mesh's own vertex areas (0.16 % below the sphere's).
    assert mean_curvature_integral(H, area) == pytest.approx(4 * np.pi * R, rel=3e-3)
    assert gaussian_curvature_integral(G, area) == pytest.approx(4 * np.pi, rel=3e-3)


def test_inverted_sphere_mean_curvature_and_abs(sphere):
    mesh, _, exact = sphere
    H = np.full(len(mesh.vertices), -1 / R)
    assert mean_curvature_integral(H, exact) == pytest.approx(-4 * np.pi * R)
    assert mean_curvature_integral(H, exact, absolute=True) == pytest.approx(4 * np.pi * R)


def test_folding_index_orders_by_magnitude():
    area = np.array([4 * np.pi])
    # A cylinder-like point: FI density k²; a concave saddle-free point (−0.1, −0.5):
    # |k_major| = 0.5, |k_minor| = 0.1 → 0.5·0.4 = 0.2, never negative.
    assert folding_index(np.array([1.0]), np.array([0.0]), area) == pytest.approx(1.0)
    assert folding_index(np.array([-0.1]), np.array([-0.5]), area) == pytest.approx(0.2)
    assert folding_index(np.array([0.5]), np.array([-0.5]), area) == 0.0


def test_intrinsic_curvature_index_counts_positive_part_only():
    area = np.full(4, np.pi)
    G = np.array([1.0, 1.0, -5.0, np.nan])
    assert intrinsic_curvature_index(G, area) == pytest.approx(0.5)
    assert gaussian_curvature_integral(G, area) == pytest.approx(-3 * np.pi)


def test_integrals_of_nothing_are_zero():
    assert mean_curvature_integral(np.zeros(0), np.zeros(0)) == 0.0
    assert bending_energy(np.array([np.nan]), np.array([1.0]), np.ones(1)) == 0.0


# --- slice-axis alignment ------------------------------------------------------


def test_alignment_extremes_and_isotropic_expectation(sphere):
    mesh, area, _ = sphere
    unit = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1)[:, None]
    z = np.array([0.0, 0.0, 1.0])
    # e_theta (meridian direction) aligns with z near the equator; e_phi never does.
    e_phi = np.cross(z, unit)
    e_phi_norm = np.linalg.norm(e_phi, axis=1)
    out = slice_axis_alignment(e_phi, area, slice_axis=z)
    assert out["mean_abs_cos"] == pytest.approx(0.0, abs=1e-12)
    assert out["aligned_fraction"] == 0.0
    assert out["n_invalid"] == np.count_nonzero(e_phi_norm == 0)  # the two poles
    along = slice_axis_alignment(np.tile(z, (len(unit), 1)), area, slice_axis=-2 * z)
    assert along["mean_abs_cos"] == pytest.approx(1.0) and along["aligned_fraction"] == 1.0
    # Uniformly random unit vectors: |cos| is uniform on [0, 1].
    rng = np.random.default_rng(0)
    random = rng.normal(size=(200_000, 3))
    iso = slice_axis_alignment(random, np.ones(len(random)), slice_axis=z, angle_degrees=30)
    assert iso["mean_abs_cos"] == pytest.approx(0.5, abs=0.005)
    assert iso["aligned_fraction"] == pytest.approx(1 - np.cos(np.pi / 6), abs=0.005)


def test_slice_axis_from_affine():
    affine = np.diag([0.5, 0.5, -3.0, 1.0])
    np.testing.assert_allclose(slice_axis_from_affine(affine), [0, 0, -1])
    with pytest.raises(MeshError):
        slice_axis_from_affine(np.diag([1.0, 1.0, 0.0, 1.0]))


def test_alignment_with_nothing_valid_is_nan_with_count():
    out = slice_axis_alignment(np.full((3, 3), np.nan), np.ones(3), slice_axis=np.ones(3))
    assert np.isnan(out["mean_abs_cos"]) and out["n_invalid"] == 3
