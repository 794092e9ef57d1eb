"""Analytic phantoms: exact ground-truth curvature, rendering, NIfTI output, bundled files."""

from __future__ import annotations

import numpy as np
import pytest
from skimage.measure import marching_cubes

from lesioncurv.errors import MaskGeometryError
from phantoms import (
    Ellipsoid,
    Jittered,
    SmoothUnion,
    Sphere,
    Torus,
    bundled_names,
    bundled_path,
    bundled_shape,
    closest_points,
    ground_truth,
    lobulated,
    random_rotation,
    render_bundled,
    render_mask,
    rotation_about,
    spiculated,
    write_nifti,
)
from phantoms.bundled import fibonacci_directions
from phantoms.truth import closest_points_newton

RNG_SEED = 20261212


def _rng() -> np.random.Generator:
    return np.random.default_rng(RNG_SEED)


def _pose(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return random_rotation(rng), rng.uniform(-20, 20, size=3)


def _lesion(rng: np.random.Generator) -> SmoothUnion:
    rotation, centre = _pose(rng)
    return spiculated(
        (9.0, 7.0, 6.0),
        spicule_directions=rng.normal(size=(6, 3)),
        spicule_lengths=rng.uniform(3, 8, 6),
        spicule_widths=rng.uniform(1, 3, 6),
        lobe_directions=rng.normal(size=(3, 3)),
        lobe_radii=(4.0, 3.5, 3.0),
        rotation=rotation,
        centre=centre,
    )


def _mesh_vertices(mask) -> np.ndarray:
    verts, _, _, _ = marching_cubes(np.pad(mask.labels > 0, 1).astype(float), 0.5)
    return (verts - 1) @ mask.affine[:3, :3].T + mask.affine[:3, 3]


def _goldman(grad: np.ndarray, hess: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Goldman (2005) mean and Gaussian curvature, mean flipped to outward (F<0 inside)."""
    norm = np.linalg.norm(grad, axis=1)
    adjugate = np.linalg.inv(hess) * np.linalg.det(hess)[:, None, None]
    gauss = np.einsum("ni,nij,nj->n", grad, adjugate, grad) / norm**4
    ghg = np.einsum("ni,nij,nj->n", grad, hess, grad)
    mean = (norm**2 * np.trace(hess, axis1=1, axis2=2) - ghg) / (2 * norm**3)
    return mean, gauss


# Ground truth against closed forms ---------------------------------------------------


def test_sphere_ground_truth_is_exact_at_posed_sphere():
    rng = _rng()
    rotation, centre = _pose(rng)
    sphere = Sphere(7.5, rotation=rotation, centre=centre)
    points = centre + rng.normal(size=(500, 3)) * 6
    truth = ground_truth(sphere, points)
    np.testing.assert_allclose(truth["H"], 1 / 7.5, rtol=1e-12)
    np.testing.assert_allclose(truth["G"], 1 / 7.5**2, rtol=1e-12)
    np.testing.assert_allclose(truth["k1"], 1 / 7.5, rtol=1e-12)
    np.testing.assert_allclose(truth["k2"], 1 / 7.5, rtol=1e-12)
    radial = np.linalg.norm(points - centre, axis=1)
    np.testing.assert_allclose(truth["signed_distance"], radial - 7.5, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(truth["foot_points"] - centre, axis=1), 7.5)
    np.testing.assert_allclose(truth["normal"], (points - centre) / radial[:, None], atol=1e-12)


def test_torus_ground_truth_matches_known_principal_curvatures():
    rng = _rng()
    rotation, centre = _pose(rng)
    torus = Torus(10.0, 3.0, rotation=rotation, centre=centre)
    points = centre + rng.uniform(-14, 14, size=(2000, 3))
    truth = ground_truth(torus, points)
    local = (truth["foot_points"] - centre) @ rotation
    cos_v = (np.hypot(local[:, 0], local[:, 1]) - 10.0) / 3.0
    along = cos_v / (10.0 + 3.0 * cos_v)
    np.testing.assert_allclose(truth["k1"], np.maximum(1 / 3, along), atol=1e-12)
    np.testing.assert_allclose(truth["k2"], np.minimum(1 / 3, along), atol=1e-12)
    np.testing.assert_allclose(truth["G"], along / 3.0, atol=1e-12)
    # The tube's principal direction lies in the tube's cross-section plane.
    axis = rotation[:, 2]
    tube_dir = truth["d1"][cos_v > 0.1]
    radial = local[cos_v > 0.1].copy()
    radial[:, 2] = 0
    tangent_of_ring = np.cross(axis, radial @ rotation.T)
    assert np.abs(np.einsum("ni,ni->n", tube_dir, tangent_of_ring)).max() < 1e-9


def test_ellipsoid_ground_truth_matches_closed_form_mean_and_gaussian():
    rng = _rng()
    rotation, centre = _pose(rng)
    axes = np.array([12.0, 8.0, 5.0])
    ellipsoid = Ellipsoid(tuple(axes), rotation=rotation, centre=centre)
    points = centre + rng.uniform(-14, 14, size=(3000, 3))
    truth = ground_truth(ellipsoid, points)
    foot = (truth["foot_points"] - centre) @ rotation
    np.testing.assert_allclose(np.sum((foot / axes) ** 2, axis=1), 1.0, atol=1e-12)
    h = np.sqrt(np.sum(foot**2 / axes**4, axis=1))
    gauss = 1 / (np.prod(axes**2) * h**4)
    mean = (np.sum(axes**2) - np.sum(foot**2, axis=1)) / (2 * np.prod(axes**2) * h**3)
    np.testing.assert_allclose(truth["G"], gauss, rtol=1e-10)
    np.testing.assert_allclose(truth["H"], mean, rtol=1e-10)
    assert np.all(truth["k1"] >= truth["k2"])
    # Foot is the nearest point: (x - foot) is normal, and beats random surface points.
    offset = points - truth["foot_points"]
    tangential = offset - np.einsum("ni,ni->n", offset, truth["normal"])[:, None] * truth["normal"]
    assert np.abs(tangential).max() < 1e-9
    sample = centre + (
        (
            fibonacci_directions(4000)
            / np.sqrt(np.sum((fibonacci_directions(4000) / axes) ** 2, 1))[:, None]
        )
        @ rotation.T
    )
    nearest_sampled = np.min(np.linalg.norm(points[:200, None] - sample[None], axis=2), axis=1)
    assert np.all(truth["distance"][:200] <= nearest_sampled + 1e-9)


def test_newton_projection_agrees_with_closed_forms():
    rng = _rng()
    shapes = [
        Sphere(6.0, centre=(1.0, 2.0, 3.0)),
        Torus(9.0, 3.5, rotation=random_rotation(rng)),
        Ellipsoid((11.0, 7.0, 4.0), rotation=random_rotation(rng)),
    ]
    for shape in shapes:
        # Points within a voxel or so of the surface, as mesh vertices are.
        # (Deep inside a flat ellipsoid the gradient-flow start can lead to
        # a farther critical point; such points are flagged, not returned.)
        low, high = shape.bounds()
        points = rng.uniform(low, high, size=(8000, 3))
        points = points[np.abs(shape.value(points)) < 0.7][:500]
        exact = shape.closest_points(points)
        newton, converged = closest_points_newton(shape, points)
        assert converged.all()
        np.testing.assert_allclose(newton, exact, atol=1e-9)


def test_level_set_curvature_matches_goldman_on_lesions():
    rng = _rng()
    for shape in (
        _lesion(rng),
        lobulated(
            (10.0, 8.0, 7.0),
            lobe_directions=rng.normal(size=(5, 3)),
            lobe_radii=rng.uniform(3, 5, 5),
            blend=1.0,
        ),
    ):
        mask = render_mask(shape, spacing=(0.6, 0.6, 1.2), offset=rng.uniform(0, 1, 3))
        vertices = _mesh_vertices(mask)
        truth = ground_truth(shape, vertices)
        assert truth["converged"].all()
        # Mesh vertices lie within a voxel of the surface.
        assert truth["distance"].max() < 1.2
        values, grad, hess = shape.derivatives(truth["foot_points"])
        assert np.abs(values).max() < 1e-9
        mean, gauss = _goldman(grad, hess)
        np.testing.assert_allclose(truth["H"], mean, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(truth["G"], gauss, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(truth["k1"] + truth["k2"], 2 * truth["H"], atol=1e-9)
        np.testing.assert_allclose(truth["k1"] * truth["k2"], truth["G"], rtol=1e-7, atol=1e-9)


def test_jet_derivatives_match_finite_differences():
    rng = _rng()
    shape = _lesion(rng)
    low, high = shape.bounds()
    points = rng.uniform(low, high, size=(300, 3))
    _, grad, hess = shape.derivatives(points)
    step = 1e-5
    for axis in range(3):
        shift = np.zeros(3)
        shift[axis] = step
        fd_grad = (shape.value(points + shift) - shape.value(points - shift)) / (2 * step)
        np.testing.assert_allclose(grad[:, axis], fd_grad, rtol=1e-5, atol=1e-7)
        _, grad_plus, _ = shape.derivatives(points + shift, order=1)
        _, grad_minus, _ = shape.derivatives(points - shift, order=1)
        fd_hess = (grad_plus - grad_minus) / (2 * step)
        np.testing.assert_allclose(hess[:, :, axis], fd_hess, rtol=1e-4, atol=1e-5)


def test_spicule_tip_far_from_body_has_the_needle_tip_curvature():
    # One needle on a sphere body: beyond the blend, the tip is the prolate
    # ellipsoid's tip, whose curvature is half_length / half_width².
    length, width, beta = 4.0, 1.5, 0.5  # short enough for the full buried fraction
    lesion = spiculated(
        (10.0, 10.0, 10.0),
        spicule_directions=[[0.0, 0.0, 1.0]],
        spicule_lengths=[length],
        spicule_widths=[width],
        blend=0.2,
        buried_fraction=beta,
    )
    half_length = length / (1 - beta)
    half_width = 0.5 * width / np.sqrt(1 - beta**2)
    tip = np.array([[0.0, 0.0, 10.0 + length]])
    truth = ground_truth(lesion, tip + [0.0, 0.0, 0.2])
    # exp(-gap/blend) = exp(-4/0.2): the body's pull on the tip is ~1e-9 mm.
    np.testing.assert_allclose(truth["foot_points"], tip, atol=1e-7)
    np.testing.assert_allclose(truth["k1"], half_length / half_width**2, rtol=1e-6)
    np.testing.assert_allclose(truth["k2"], half_length / half_width**2, rtol=1e-6)
    # Where the needle meets the body the fillet makes a saddle (G < 0).
    ring = ground_truth(lesion, [[0.95, 0.0, 10.05]])
    assert ring["G"][0] < 0


def test_closest_points_flags_nothing_on_mesh_of_spiculated_bundled_phantom():
    shape = bundled_shape("spiculated_aniso")
    mask = render_bundled("spiculated_aniso")
    vertices = _mesh_vertices(mask)
    foot, converged = closest_points(shape, vertices)
    assert converged.all()
    assert np.abs(shape.value(foot)).max() < 1e-9


# Rendering ------------------------------------------------------------------------------


def test_render_voxel_is_inside_exactly_when_its_centre_is():
    rng = _rng()
    rotation, centre = _pose(rng)
    shape = Ellipsoid((9.0, 6.0, 4.0), rotation=rotation, centre=centre)
    orientation = rotation_about((1.0, -2.0, 0.5), 0.8) @ np.diag([1.0, 1.0, -1.0])
    mask = render_mask(
        shape, spacing=(0.48, 0.48, 2.75), orientation=orientation, offset=(0.3, 0.6, 0.1), label=3
    )
    np.testing.assert_allclose(mask.spacing, (0.48, 0.48, 2.75))
    np.testing.assert_allclose(mask.affine[:3, :3], orientation @ np.diag((0.48, 0.48, 2.75)))
    assert np.linalg.det(mask.affine[:3, :3]) < 0  # reflected grid kept
    index = np.stack(np.meshgrid(*[np.arange(n) for n in mask.shape], indexing="ij"), -1)
    world = mask.index_to_world(index.reshape(-1, 3))
    local = (world - centre) @ rotation
    expected = np.sum((local / (9.0, 6.0, 4.0)) ** 2, axis=1) < 1
    np.testing.assert_array_equal(mask.labels.reshape(-1) == 3, expected)
    assert set(np.unique(mask.labels)) == {0, 3}
    # The shape's centre sits at integer index + offset.
    centre_index = np.linalg.solve(mask.affine[:3, :3], centre - mask.affine[:3, 3])
    np.testing.assert_allclose(
        centre_index - np.round(centre_index - (0.3, 0.6, 0.1)), (0.3, 0.6, 0.1), atol=1e-9
    )


@pytest.mark.parametrize("margin", [1, 3])
def test_render_keeps_the_margin_empty_and_the_grid_cropped(margin):
    rng = _rng()
    directions = rng.normal(size=(6, 3))
    lengths = np.full(6, 7.0)
    lesion = spiculated(
        (8.0, 7.0, 6.0),
        spicule_directions=directions,
        spicule_lengths=lengths,
        spicule_widths=np.full(6, 2.5),
        rotation=random_rotation(rng),
        centre=(3.0, -4.0, 1.0),
    )
    mask = render_mask(lesion, spacing=(0.7, 0.7, 2.5), margin=margin)
    inside = mask.labels > 0
    for axis in range(3):
        assert not np.take(inside, range(margin), axis=axis).any()
        assert not np.take(
            inside, range(inside.shape[axis] - margin, inside.shape[axis]), axis=axis
        ).any()
    # Cropped: the grid's world box exceeds the shape's true extent (body
    # and spicule tips) by little more than the margin.
    body = fibonacci_directions(2000) * (8.0, 7.0, 6.0)
    normals = directions / np.sqrt(np.sum((directions / (8.0, 7.0, 6.0)) ** 2, 1))[:, None]
    bases = normals
    grads = bases / np.array([8.0, 7.0, 6.0]) ** 2
    tips = bases + 7.0 * grads / np.linalg.norm(grads, axis=1, keepdims=True)
    extent = np.concatenate([body, tips]) @ lesion.rotation.T + lesion.centre
    corners = mask.index_to_world(
        np.array(np.meshgrid(*[[0, n - 1] for n in mask.shape], indexing="ij")).reshape(3, -1).T
    )
    slack = (margin + 1) * mask.spacing.max() + 3.0
    assert np.all(corners.min(axis=0) >= extent.min(axis=0) - slack)
    assert np.all(corners.max(axis=0) <= extent.max(axis=0) + slack)


def test_render_sphere_volume_at_mri_spacing_and_supersampling():
    sphere = Sphere(10.0)
    exact = 4 / 3 * np.pi * 1000
    plain = render_mask(sphere, spacing=(0.48, 0.48, 2.75), offset=(0.25, 0.4, 0.3))
    fine = render_mask(sphere, spacing=(0.48, 0.48, 2.75), offset=(0.25, 0.4, 0.3), supersample=3)
    assert abs(plain.labels.astype(bool).sum() * plain.voxel_volume / exact - 1) < 0.02
    assert abs(fine.labels.astype(bool).sum() * fine.voxel_volume / exact - 1) < 0.02
    assert not np.array_equal(plain.labels, fine.labels)


def test_render_several_labels_and_bad_grids():
    shapes = [Sphere(4.0, centre=(-8.0, 0, 0)), Sphere(3.0, centre=(8.0, 0, 0))]
    mask = render_mask(shapes, spacing=(1, 1, 1), label=[1, 2])
    assert set(np.unique(mask.labels)) == {0, 1, 2}
    with pytest.raises(MaskGeometryError, match="spacing"):
        render_mask(Sphere(3.0), spacing=(1.0, 0.0, 1.0))
    with pytest.raises(MaskGeometryError, match="orthogonal"):
        render_mask(Sphere(3.0), spacing=(1, 1, 1), orientation=np.diag([1.0, 2.0, 1.0]))
    with pytest.raises(ValueError, match="label"):
        render_mask(shapes, spacing=(1, 1, 1), label=[1, 2, 3])


def test_jittered_moves_the_boundary_by_about_the_amplitude():
    rng = _rng()
    base = Sphere(10.0)
    jittered = Jittered.random(base, amplitude=0.5, wavelength=(4.0, 8.0), rng=rng)
    directions = fibonacci_directions(600)
    radii = np.linspace(7.0, 13.0, 301)
    inside = jittered.inside((directions[:, None, :] * radii[None, :, None]).reshape(-1, 3))
    boundary = radii[inside.reshape(600, 301).sum(axis=1) - 1]
    shift = boundary - 10.0
    assert 0.3 < shift.std() < 0.7
    assert np.abs(shift).max() <= jittered.max_displacement + 0.03
    with pytest.raises(NotImplementedError):
        ground_truth(jittered, directions[:3] * 10)


# NIfTI output and bundled files ------------------------------------------------------------


def test_write_nifti_stores_ras_with_codes_and_integer_dtype(tmp_path):
    import nibabel as nib

    mask = render_bundled("sphere_r10_reflected")
    path = write_nifti(mask, tmp_path / "m.nii.gz")
    image = nib.load(str(path))
    np.testing.assert_allclose(image.affine, np.diag([-1, -1, 1, 1]) @ mask.affine, atol=1e-6)
    assert int(image.header["qform_code"]) == 1 and int(image.header["sform_code"]) == 1
    assert np.issubdtype(image.get_data_dtype(), np.integer)
    np.testing.assert_array_equal(np.asarray(image.dataobj), mask.labels)
    with pytest.raises(TypeError, match="integer"):
        write_nifti(mask, tmp_path / "f.nii.gz", dtype=np.float32)


@pytest.mark.parametrize("name", ["sphere_r10_aniso", "sphere_r10_reflected", "torus_oblique"])
def test_write_then_read_mask_round_trips(tmp_path, name):
    from lesioncurv import read_mask

    mask = render_bundled(name)
    read = read_mask(write_nifti(mask, tmp_path / f"{name}.nii.gz"))
    np.testing.assert_array_equal(read.labels, mask.labels)
    np.testing.assert_allclose(read.affine, mask.affine, atol=1e-5)


@pytest.mark.parametrize("name", bundled_names())
def test_bundled_file_is_small_and_regenerates_bit_for_bit(name):
    from lesioncurv import read_mask

    path = bundled_path(name)
    assert path.stat().st_size <= 100 * 1024
    committed = read_mask(path)
    fresh = render_bundled(name)
    np.testing.assert_array_equal(committed.labels, fresh.labels)
    np.testing.assert_allclose(committed.affine, fresh.affine, atol=1e-5)


def test_bundled_sphere_is_the_readme_sphere():
    from lesioncurv import read_mask

    mask = read_mask(bundled_path("sphere_r10_aniso"))
    np.testing.assert_allclose(mask.spacing, (0.48, 0.48, 2.75), atol=1e-6)
    volume = (mask.labels > 0).sum() * mask.voxel_volume
    assert abs(volume / (4 / 3 * np.pi * 1000) - 1) < 0.02
    shape = bundled_shape("sphere_r10_aniso")
    assert isinstance(shape, Sphere) and shape.radius == 10.0
    np.testing.assert_allclose(shape.centre, 0.0)
