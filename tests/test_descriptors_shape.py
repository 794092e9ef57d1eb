"""IBSI shape features: the digital phantom's reference values and analytic shapes."""

from __future__ import annotations

from pathlib import Path

import nibabel as nib
import numpy as np
import pytest
import trimesh
from skimage.measure import marching_cubes

from lesioncurv.descriptors import (
    SHAPE_FEATURES,
    axis_lengths,
    euler_characteristic,
    maximum_diameter,
    mesh_surface_area,
    mesh_volume,
    shape_feature_names,
    shape_features,
    surface_shape_features,
)
from lesioncurv.errors import MeshError
from lesioncurv.read import read_mask
from lesioncurv.surface import Surface, surface_from_mask

DATA = Path(__file__).parent / "data"


def _ibsi_mesh() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The IBSI recipe: marching cubes at 0.5 on the zero-padded mask, 2 mm voxels."""
    mask = np.asarray(nib.load(DATA / "ibsi" / "mask.nii.gz").dataobj) > 0.5
    padded = np.pad(mask, 1).astype(np.float64)
    vertices, faces, _, _ = marching_cubes(padded, level=0.5, spacing=(2.0, 2.0, 2.0))
    if mesh_volume(vertices, faces) < 0:  # orient the faces outward, consistently
        faces = faces[:, ::-1]
    # Voxel centres in the same (padded, 2 mm) frame as the mesh.
    centres = (np.argwhere(mask) + 1.0) * 2.0
    return vertices, faces.astype(np.int64), centres


# (feature, reference, tolerance) from tests/data/ibsi/REFERENCE.md; where the
# table gives no tolerance, half a unit of its last printed digit.
IBSI_REFERENCE = [
    ("mesh_volume", 556.0, 4.0),
    ("voxel_volume", 592.0, 4.0),
    ("surface_area", 388.0, 3.0),
    ("surface_to_volume_ratio", 0.698, 0.004),
    ("compactness_1", 0.0411, 0.0003),
    ("compactness_2", 0.599, 0.004),
    ("spherical_disproportion", 1.19, 0.01),
    ("sphericity", 0.843, 0.005),
    ("asphericity", 0.186, 0.001),
    ("maximum_3d_diameter", 13.1, 0.1),
    ("major_axis_length", 11.4, 0.05),
    ("minor_axis_length", 9.31, 0.005),
    ("least_axis_length", 8.54, 0.005),
    ("elongation", 0.816, 0.0005),
    ("flatness", 0.749, 0.0005),
    ("volume_density_aabb", 0.869, 0.0005),
    ("area_density_aabb", 0.866, 0.0005),
    ("volume_density_convex_hull", 0.961, 0.0005),
    ("area_density_convex_hull", 1.03, 0.005),
]


@pytest.fixture(scope="module")
def ibsi_surface() -> Surface:
    """The phantom through the package's own reader and raw surface."""
    surfaces = surface_from_mask(read_mask(DATA / "ibsi" / "mask.nii.gz"), mode="raw")
    assert len(surfaces) == 1
    return surfaces[0]


@pytest.fixture(scope="module")
def ibsi_features(ibsi_surface) -> dict[str, float]:
    return surface_shape_features(ibsi_surface)


def test_ibsi_recipe_with_scikit_image_agrees(ibsi_features):
    """The manual's recipe built independently gives the same numbers as the package."""
    vertices, faces, centres = _ibsi_mesh()
    recipe = shape_features(vertices, faces, voxel_centres=centres, voxel_volume=8.0)
    for name, value in recipe.items():
        assert ibsi_features[name] == pytest.approx(value, rel=1e-9, abs=1e-12), name


@pytest.mark.parametrize(("name", "reference", "tolerance"), IBSI_REFERENCE)
def test_ibsi_phantom_matches_reference(ibsi_features, name, reference, tolerance):
    assert abs(ibsi_features[name] - reference) <= tolerance, (name, ibsi_features[name])


def test_ibsi_phantom_exact_mesh_numbers(ibsi_features):
    # REFERENCE.md: scikit-image's marching cubes gives V = 556.33 mm³ and A = 388.07 mm².
    assert ibsi_features["mesh_volume"] == pytest.approx(556.33, abs=0.005)
    assert ibsi_features["surface_area"] == pytest.approx(388.07, abs=0.005)
    assert ibsi_features["voxel_count"] == 74
    # Outer shell plus the wall of the one-voxel hole: two spheres, χ = 4.
    assert ibsi_features["euler_characteristic"] == 4
    assert ibsi_features["r_eq"] == pytest.approx((3 * 556.33333 / (4 * np.pi)) ** (1 / 3))
    assert ibsi_features["n_undefined"] == 0


def test_population_covariance_matches_pyradiomics():
    """PyRadiomics divides the covariance by N: ddof=0 reproduces its axis lengths."""
    sitk = pytest.importorskip("SimpleITK")
    image = sitk.ReadImage(str(DATA / "pyradiomics" / "breast1_label.nrrd"))
    labels = sitk.GetArrayFromImage(image).transpose(2, 1, 0)
    centres = np.argwhere(labels == 1) * np.asarray(image.GetSpacing())
    lengths, _ = axis_lengths(centres, ddof=0)
    # pyradiomics-3.1.0-shape.csv, breast1: Major/Minor/LeastAxisLength.
    assert lengths == pytest.approx([7.73096, 5.41155, 5.28971], abs=2e-5)
    sample, _ = axis_lengths(centres, ddof=1)
    assert sample == pytest.approx(lengths * np.sqrt(len(centres) / (len(centres) - 1)))


def test_icosphere_volume_area_sphericity():
    R = 10.0
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=R)
    v, f = sphere.vertices, sphere.faces
    assert mesh_volume(v, f) == pytest.approx(sphere.volume, rel=1e-12)
    assert mesh_surface_area(v, f) == pytest.approx(sphere.area, rel=1e-12)
    # An inscribed polyhedron: below the sphere's, converging as h².
    assert mesh_volume(v, f) == pytest.approx(4 / 3 * np.pi * R**3, rel=2e-3)
    assert mesh_surface_area(v, f) == pytest.approx(4 * np.pi * R**2, rel=2e-3)
    features = shape_features(v, f, voxel_centres=v, voxel_volume=1.0)
    assert features["sphericity"] == pytest.approx(1.0, abs=1e-3)
    assert features["asphericity"] == pytest.approx(0.0, abs=1e-3)
    assert features["compactness_2"] == pytest.approx(1.0, abs=3e-3)
    assert features["r_eq"] == pytest.approx(R, rel=1e-3)
    assert features["maximum_3d_diameter"] == pytest.approx(2 * R, rel=1e-12)
    assert features["euler_characteristic"] == 2
    assert features["volume_density_convex_hull"] == pytest.approx(1.0, rel=1e-12)
    assert features["area_density_convex_hull"] == pytest.approx(1.0, rel=1e-12)


def test_inverted_mesh_has_negative_volume_and_undefined_radius():
    sphere = trimesh.creation.icosphere(subdivisions=2)
    inverted = sphere.faces[:, ::-1]
    assert mesh_volume(sphere.vertices, inverted) == pytest.approx(-sphere.volume)
    features = shape_features(
        sphere.vertices, inverted, voxel_centres=sphere.vertices, voxel_volume=1.0
    )
    assert np.isnan(features["r_eq"])
    assert features["n_undefined"] == sum(np.isnan(v) for v in features.values())
    assert features["n_undefined"] > 0


def test_euler_characteristic_of_torus_and_box():
    torus = trimesh.creation.torus(major_radius=3.0, minor_radius=1.0)
    assert euler_characteristic(torus.vertices, torus.faces) == 0
    box = trimesh.creation.box()
    assert euler_characteristic(box.vertices, box.faces) == 2
    # Two disjoint boxes add up; an unreferenced vertex does not count.
    v = np.vstack([box.vertices, box.vertices + 5.0, [[100.0, 0, 0]]])
    f = np.vstack([box.faces, box.faces + len(box.vertices)])
    assert euler_characteristic(v, f) == 4


def test_maximum_diameter_equals_brute_force():
    rng = np.random.default_rng(1)
    points = rng.normal(size=(400, 3)) * [3.0, 1.0, 0.5]
    brute = np.sqrt(((points[:, None] - points[None]) ** 2).sum(-1).max())
    assert maximum_diameter(points) == pytest.approx(brute, rel=1e-14)
    # Degenerate hull (coplanar points) falls back to all pairs.
    flat = points.copy()
    flat[:, 2] = 0.0
    brute_flat = np.sqrt(((flat[:, None] - flat[None]) ** 2).sum(-1).max())
    assert maximum_diameter(flat) == pytest.approx(brute_flat, rel=1e-14)


def test_box_density_uses_box_axes():
    box = trimesh.creation.box(extents=(2.0, 3.0, 4.0))
    features = shape_features(box.vertices, box.faces, voxel_centres=box.vertices, voxel_volume=1.0)
    assert features["volume_density_aabb"] == pytest.approx(1.0)
    assert features["area_density_aabb"] == pytest.approx(1.0)
    rotation = trimesh.transformations.rotation_matrix(0.5, [1, 1, 0])[:3, :3]
    turned = box.vertices @ rotation.T
    world = shape_features(turned, box.faces, voxel_centres=turned, voxel_volume=1.0)
    assert world["volume_density_aabb"] < 0.9
    aligned = shape_features(
        turned, box.faces, voxel_centres=turned, voxel_volume=1.0, box_axes=rotation
    )
    assert aligned["volume_density_aabb"] == pytest.approx(1.0)


def test_surface_wrapper_uses_region_and_affine():
    vertices, faces, _ = _ibsi_mesh()
    mask = np.asarray(nib.load(DATA / "ibsi" / "mask.nii.gz").dataobj) > 0.5
    affine = np.diag([2.0, 2.0, 2.0, 1.0])
    affine[:3, 3] = 2.0  # the padded frame of _ibsi_mesh: index 0 of the mask is at 2 mm
    surface = Surface(
        vertices=vertices,
        faces=faces,
        label=1,
        component=0,
        mode="raw",
        source="ibsi",
        region=mask,
        region_affine=affine,
    )
    from_surface = surface_shape_features(surface, prefix="shape_")
    _, _, centres = _ibsi_mesh()
    direct = shape_features(vertices, faces, voxel_centres=centres, voxel_volume=8.0)
    assert list(from_surface) == shape_feature_names(prefix="shape_")
    for name, value in direct.items():
        assert from_surface["shape_" + name] == pytest.approx(value, rel=1e-12), name


def test_degenerate_inputs_give_counted_nans_not_crashes():
    empty = shape_features(
        np.zeros((0, 3)),
        np.zeros((0, 3), dtype=int),
        voxel_centres=np.zeros((0, 3)),
        voxel_volume=1.0,
    )
    assert list(empty) == shape_feature_names()
    assert empty["mesh_volume"] == 0.0 and empty["surface_area"] == 0.0
    assert empty["n_undefined"] == sum(np.isnan(v) for v in empty.values()) > 0
    # A single voxel: a closed cube, but its axis lengths are undefined (one centre).
    cube = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    one = shape_features(
        cube.vertices, cube.faces, voxel_centres=np.zeros((1, 3)), voxel_volume=1.0
    )
    assert one["mesh_volume"] == pytest.approx(1.0)
    assert np.isnan(one["major_axis_length"]) and np.isnan(one["elongation"])
    assert one["n_undefined"] == sum(np.isnan(v) for v in one.values())


def test_malformed_meshes_raise_mesh_error():
    v = np.zeros((3, 3))
    with pytest.raises(MeshError):
        mesh_volume(v, np.array([[0, 1, 3]]))
    with pytest.raises(MeshError):
        mesh_volume(np.zeros((3, 2)), np.array([[0, 1, 2]]))
    with pytest.raises(MeshError):
        mesh_volume(np.full((3, 3), np.nan), np.array([[0, 1, 2]]))
    with pytest.raises(MeshError):
        mesh_volume(v, np.array([[0.0, 1.0, 2.0]]))


def test_feature_table_is_consistent():
    names = [f.name for f in SHAPE_FEATURES]
    assert len(set(names)) == len(names)
    assert all(f.unit and f.meaning for f in SHAPE_FEATURES)
