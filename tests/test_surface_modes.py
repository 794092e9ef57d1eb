"""Every surface mode keeps the guarantees (closed, outward, invariant); accuracy, spicules."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lesioncurv import DEFAULT_SURFACE_MODE, SURFACE_MODES, Mask, read_mask, surface_from_mask
from lesioncurv.errors import ConfigError
from lesioncurv.surface.conditioning import area_spread, clear_level, collapse_short_edges
from lesioncurv.surface.levelset import fine_factors
from lesioncurv.surface.modes import MAX_AUTO_NODES_PER_VOXEL, auto_fine_spacing
from lesioncurv.surface.topology import manifold_report, signed_volume, surface_area

DATA = Path(__file__).parent / "data"
PROSTATE = DATA / "pyradiomics" / "prostate_phantom_subvolume-label.nrrd"
SMOOTHING_MODES = [m for m in SURFACE_MODES if m != "raw"]


def _assert_closed_outward(surface) -> None:
    report = manifold_report(surface.vertices, surface.faces)
    assert report.ok, report
    assert signed_volume(surface.vertices, surface.faces) > 0


def _ball(radius: float, spacing, offset=(0.3, 0.2, 0.1)) -> Mask:
    """Return a mask of the voxel centres inside a ball centred at the world origin."""
    spacing = np.asarray(spacing, dtype=float)
    half = np.ceil((radius + 3) / spacing).astype(int)
    axes = [(np.arange(-n, n + 1) + o) * s for n, s, o in zip(half, spacing, offset, strict=True)]
    x, y, z = np.meshgrid(*axes, indexing="ij")
    affine = np.diag([*spacing, 1.0])
    affine[:3, 3] = [a[0] for a in axes]
    return Mask(labels=(x**2 + y**2 + z**2 < radius**2).astype(np.uint8), affine=affine)


def _spiculated(spacing, radius=8.0, length=8.0, base_radius=1.0):
    """Return (mask, tip, radius): a ball with one oblique cone 2 mm wide at its base."""
    direction = np.array([1.0, 0.3, 0.6])
    direction /= np.linalg.norm(direction)
    spacing = np.asarray(spacing, dtype=float)
    half = np.ceil((radius + length + 3) / spacing).astype(int)
    axes = [(np.arange(-n, n + 1) + 0.23) * s for n, s in zip(half, spacing, strict=True)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    along = points @ direction
    across = np.linalg.norm(points - along[..., None] * direction, axis=-1)
    cone = (along > radius - 2) & (across < base_radius * (radius + length - along) / (length + 2))
    inside = (np.einsum("...i,...i->...", points, points) < radius**2) | cone
    affine = np.diag([*spacing, 1.0])
    affine[:3, 3] = [a[0] for a in axes]
    return Mask(labels=inside.astype(np.uint8), affine=affine), direction, radius


def test_mode_registry():
    assert "raw" in SURFACE_MODES
    assert DEFAULT_SURFACE_MODE in SURFACE_MODES
    assert len(SMOOTHING_MODES) >= 3
    for name, spec in SURFACE_MODES.items():
        assert spec.name == name and spec.summary
    with pytest.raises(ConfigError, match="unknown surface mode"):
        surface_from_mask(_ball(3, (1, 1, 1)), mode="nope")
    with pytest.raises(ValueError, match="no option"):
        surface_from_mask(_ball(3, (1, 1, 1)), mode="sdf_gauss", options={"sigma": 1.0})


@pytest.mark.parametrize("mode", SMOOTHING_MODES)
def test_prostate_chains_ibsi_and_border_are_closed_in_every_mode(mode):
    # Labels 1, 7, 8: chains of voxels touching only at edges and corners, all on the border.
    for surface in surface_from_mask(PROSTATE, mode=mode, label=None):
        if surface.label == 9 and mode != "taubin":
            continue  # the large label is covered by raw and taubin; level sets are slow on it
        _assert_closed_outward(surface)
    (ibsi,) = surface_from_mask(DATA / "ibsi" / "mask.nii.gz", mode=mode)
    _assert_closed_outward(ibsi)
    labels = np.zeros((6, 6, 6), np.uint8)
    labels[:3, :, 4:] = 1
    (border,) = surface_from_mask(read_mask(labels, spacing=(0.5, 0.5, 2.0)), mode=mode)
    _assert_closed_outward(border)


@pytest.mark.parametrize("mode", SMOOTHING_MODES)
def test_single_voxel_and_cavity_in_every_mode(mode):
    labels = np.zeros((3, 3, 3), np.uint8)
    labels[1, 1, 1] = 1
    (single,) = surface_from_mask(read_mask(labels, spacing=(0.5, 0.5, 3.0)), mode=mode)
    _assert_closed_outward(single)
    # The cavity (9 mm) is larger than the smoothing modes' 3 mm sigma.
    shell = np.zeros((23, 23, 23), np.uint8)
    shell[1:22, 1:22, 1:22] = 1
    shell[7:16, 7:16, 7:16] = 0
    (hollow,) = surface_from_mask(read_mask(shell, spacing=(1, 1, 1)), mode=mode)
    _assert_closed_outward(hollow)
    normals = np.cross(
        hollow.vertices[hollow.faces[:, 1]] - hollow.vertices[hollow.faces[:, 0]],
        hollow.vertices[hollow.faces[:, 2]] - hollow.vertices[hollow.faces[:, 0]],
    )
    centroid = hollow.vertices[hollow.faces].mean(axis=1) - 11.0
    inner = np.linalg.norm(centroid, axis=1) < 7.0
    radial = np.einsum("ij,ij->i", normals, centroid)
    assert inner.any()
    assert np.mean(radial[inner] < 0) > 0.95  # cavity wall faces point into the cavity
    assert np.mean(radial[~inner] > 0) > 0.95


@pytest.mark.parametrize("mode", SMOOTHING_MODES)
def test_every_mode_is_invariant_under_padding_flips_permutations(mode):
    from tests.test_surface import _lesion, invariance_variants

    labels = _lesion()
    affine = np.diag([0.48, 0.6, 2.75, 1.0])
    affine[:3, 3] = [-30.0, 12.0, 100.0]

    def measure(lab, aff):
        (surface,) = surface_from_mask(read_mask(lab, affine=aff), mode=mode)
        _assert_closed_outward(surface)
        return signed_volume(surface.vertices, surface.faces), surface_area(
            surface.vertices, surface.faces
        )

    volume, area = measure(labels, affine)
    for name, variant, variant_affine in invariance_variants(labels, affine):
        v, a = measure(variant, variant_affine)
        assert v == pytest.approx(volume, rel=1e-9), name
        assert a == pytest.approx(area, rel=1e-9), name


@settings(max_examples=8, deadline=None)
@given(
    labels=arrays(np.uint8, st.tuples(*[st.integers(1, 5)] * 3), elements=st.integers(0, 1)),
    spacing=st.tuples(st.floats(0.4, 1.0), st.floats(0.4, 1.0), st.floats(0.5, 4.0)),
    mode=st.sampled_from(SMOOTHING_MODES),
)
def test_random_masks_are_closed_in_every_mode(labels, spacing, mode):
    if not labels.any():
        return
    mask = Mask(labels=labels, affine=np.diag([*spacing, 1.0]))
    for surface in surface_from_mask(mask, mode=mode, components="split"):
        _assert_closed_outward(surface)


def _sphere_h_error(mode: str, spacing, options=None) -> tuple[float, float]:
    from lesioncurv import curvatures

    (surface,) = surface_from_mask(_ball(10.0, spacing), mode=mode, options=options)
    result = curvatures(surface.vertices, surface.faces, methods=["triangular"], weighting="area")
    relative = (result["H_triangular"] - 0.1) / 0.1
    order = np.argsort(np.abs(relative))
    weights = np.cumsum(result["vertex_area"][order])
    median = np.abs(relative)[order][np.searchsorted(weights, weights[-1] / 2)]
    return float(np.sqrt(np.mean(relative**2))), float(median)


@pytest.mark.parametrize("mode", ["sdf_gauss", "sdf_gauss_spicules"])
def test_smoothing_beats_the_ball_measure_on_the_sphere(mode):
    """Targets of issue 7 (trimesh ball measure at r = 4h: 16% at 1 mm, 38% at 0.48×0.48×2.75)."""
    rmse_iso, median_iso = _sphere_h_error(mode, (1.0, 1.0, 1.0))
    rmse_aniso, median_aniso = _sphere_h_error(mode, (0.48, 0.48, 2.75))
    # Measured (this mask): 8.1% / 9.4%, area-weighted medians 3.5% / 5.2%.
    assert rmse_iso < 0.10
    assert rmse_aniso < 0.15
    assert median_iso < 0.05 and median_aniso < 0.07
    raw_rmse, _ = _sphere_h_error("raw", (0.48, 0.48, 2.75))
    assert raw_rmse > 1.0  # the terraces the smoothing modes exist for


def _largest_sheet(surface):
    from lesioncurv.mesh import components

    _, piece = components(surface.faces, len(surface.vertices))
    return piece == np.argmax(np.bincount(piece))


def test_spicule_survives_spicule_modes_but_not_plain_smoothing():
    from lesioncurv import curvatures

    mask, direction, radius = _spiculated((1.0, 1.0, 1.0))

    def tip(mode):
        (surface,) = surface_from_mask(mask, mode=mode)
        _assert_closed_outward(surface)
        # The tip's last voxel touches the rest only at a corner: a component of
        # its own with a sheet of its own. The spicule is judged on the body's sheet.
        body = _largest_sheet(surface)
        vertices = surface.vertices[body]
        reach = vertices @ direction
        h = curvatures(surface.vertices, surface.faces, methods=["triangular"], weighting="area")
        near_tip = np.linalg.norm(vertices - vertices[np.argmax(reach)], axis=1)
        return float(reach.max()), float(np.nanmax(h["H_triangular"][body][near_tip < 1.5]))

    reach_raw, _ = tip("raw")
    reach_detail, h_detail = tip("sdf_gauss_detail")
    reach_spicules, h_spicules = tip("sdf_gauss_spicules")
    reach_smooth, _ = tip("sdf_gauss")
    assert reach_raw > radius + 2  # measured 10.4 mm
    assert reach_spicules > reach_raw - 0.5  # measured 10.4 mm
    assert h_spicules > 5 * 0.125  # the tip is far more curved than the 8 mm body
    assert reach_detail > radius + 2  # measured 10.1 mm
    assert h_detail > 5 * 0.125
    assert reach_smooth < radius + 0.5  # sigma = 3 mm erases a 2 mm wide spicule


@pytest.mark.parametrize("mode", ["sdf_gauss", "sdf_gauss_detail", "sdf_gauss_spicules"])
def test_detached_voxels_keep_a_sheet_of_their_own(mode):
    """At 2.75 mm slices the same spicule's tip is a separate component: no mode erases it."""
    mask, direction, _ = _spiculated((0.48, 0.48, 2.75))
    (raw,) = surface_from_mask(mask, mode="raw")
    (surface,) = surface_from_mask(mask, mode=mode)
    _assert_closed_outward(surface)
    assert surface.info["components"] == 2
    assert (surface.vertices @ direction).max() > (raw.vertices @ direction).max() - 0.5


def test_clear_level_keeps_signs_and_clearance():
    field = np.array([-1.0, -1e-6, 0.0, 1e-6, 0.5])
    cleared = clear_level(field, level=0.0, clearance=0.01)
    np.testing.assert_array_equal(np.sign(cleared[[0, 1, 3, 4]]), np.sign(field[[0, 1, 3, 4]]))
    assert np.all(np.abs(cleared) >= 0.01)
    assert cleared[2] > 0 and cleared[4] == 0.5


def _unconditioned(mask, mode, options):
    """Return the world mesh a mode builds, before surface_from_mask removes its slivers."""
    from lesioncurv.surface.modes import run_mode

    (raw,) = surface_from_mask(mask, mode="raw")
    vertices, faces, _ = run_mode(
        mode, raw.region, raw.region_affine, connectivity=2, options=options
    )
    affine = raw.region_affine
    return vertices @ affine[:3, :3].T + affine[:3, 3], faces


def test_short_edge_collapse_removes_tiny_triangles_and_keeps_the_manifold():
    options = {"relax_iterations": 0, "node_clearance": 0.0001}
    world, triangles = _unconditioned(_ball(6.0, (0.5, 0.5, 2.0)), "sdf_gauss", options)
    before = area_spread(world, triangles)
    # Measured: triangles below 1% of the median area 1.5% -> 0.17%, smallest 2e-5 -> 1.6e-3.
    vertices, faces = collapse_short_edges(world, triangles, min_length=0.05)
    after = area_spread(vertices, faces)
    assert manifold_report(vertices, faces).ok
    assert before["fraction_below_1e-2"] > 0.005
    assert after["fraction_below_1e-2"] < 0.5 * before["fraction_below_1e-2"]
    assert after["min_relative"] > before["min_relative"]
    assert signed_volume(vertices, faces) == pytest.approx(
        signed_volume(world, triangles), rel=0.01
    )
    (surface,) = surface_from_mask(_ball(6.0, (0.5, 0.5, 2.0)), mode="sdf_gauss", options=options)
    (conditioned,) = surface_from_mask(
        _ball(6.0, (0.5, 0.5, 2.0)),
        mode="sdf_gauss",
        options={"relax_iterations": 0, "node_clearance": 0.0001},
        min_edge_fraction=0.1,
    )
    _assert_closed_outward(conditioned)
    assert len(conditioned.faces) < len(surface.faces)


def test_sliver_removal_leaves_no_triangle_below_its_fraction():
    from lesioncurv.surface.conditioning import remove_slivers, sliver_faces

    options = {"relax_iterations": 0, "node_clearance": 0.0001}
    world, triangles = _unconditioned(_ball(6.0, (0.5, 0.5, 2.0)), "sdf_gauss", options)
    assert sliver_faces(world, triangles).any()
    vertices, faces = remove_slivers(world, triangles)
    assert manifold_report(vertices, faces).ok
    assert not sliver_faces(vertices, faces).any()
    assert signed_volume(vertices, faces) == pytest.approx(
        signed_volume(world, triangles), rel=1e-3
    )
    # surface_from_mask conditions every mode but raw this way.
    (surface,) = surface_from_mask(_ball(6.0, (0.5, 0.5, 2.0)), mode="sdf_gauss", options=options)
    assert not sliver_faces(surface.vertices, surface.faces).any()


def test_relaxation_conditions_triangles():
    mask = _ball(6.0, (0.5, 0.5, 2.0))
    (plain,) = surface_from_mask(mask, mode="sdf", options={"relax_iterations": 0})
    (relaxed,) = surface_from_mask(mask, mode="sdf")
    assert (
        area_spread(relaxed.vertices, relaxed.faces)["min_relative"]
        > 10 * (area_spread(plain.vertices, plain.faces)["min_relative"])
    )


def _exact_sphere_field() -> np.ndarray:
    """Return the exact signed distance of a 10 mm ball on a 1 mm grid (centre off the nodes)."""
    axis = np.arange(-15, 16) + 0.31
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    return 10.0 - np.sqrt(x**2 + y**2 + z**2)


def _median_h_error_of_ball(vertices, faces) -> float:
    from lesioncurv import curvatures

    result = curvatures(vertices, faces, methods=["triangular"], weighting="area")
    relative = np.abs(result["H_triangular"] - 0.1) / 0.1
    order = np.argsort(relative)
    weights = np.cumsum(result["vertex_area"][order])
    return float(relative[order][np.searchsorted(weights, weights[-1] / 2)])


def test_edge_flips_and_spline_projection_lower_curvature_noise_on_an_exact_field():
    """sdf_gauss_spicules' regular triangles: no voxels, so the gain is the mesh's alone."""
    # flips=True also runs the centroidal relaxation (it needs the flipped fans).
    from lesioncurv.mesh import euler_characteristic
    from lesioncurv.surface.modes import _regular_zero_set, _relaxed_zero_set

    spacing = np.ones(3)
    vertices, faces = _relaxed_zero_set(_exact_sphere_field(), spacing, 0.001, 10)
    plain = _median_h_error_of_ball(vertices, faces)
    errors = {}
    for flips, order in [(True, 1), (False, 3), (True, 3)]:
        regular, triangles = _regular_zero_set(
            _exact_sphere_field(), spacing, 0.001, 10, edge_flips=flips, projection_order=order
        )
        assert manifold_report(regular, triangles).ok
        assert euler_characteristic(triangles) == 2
        assert signed_volume(regular, triangles) == pytest.approx(
            signed_volume(vertices, faces), rel=1e-3
        )
        errors[flips, order] = _median_h_error_of_ball(regular, triangles)
    # Measured: 2.8 % relaxed marching cubes; flips and centroidal relaxation 2.0 %, spline
    # projection 2.2 %, all 0.67 %.
    assert errors[True, 1] < plain and errors[False, 3] < plain
    assert errors[True, 3] < 0.4 * plain


def test_flip_edges_keeps_the_manifold_and_follows_the_field():
    from lesioncurv.mesh import euler_characteristic
    from lesioncurv.surface.modes import _relaxed_zero_set
    from lesioncurv.surface.regularize import against_field, field_normals, flip_edges
    from lesioncurv.surface.remesh import FieldSampler

    field = _exact_sphere_field()
    vertices, faces = _relaxed_zero_set(field, np.ones(3), 0.001, 10)
    normals = field_normals(FieldSampler(field), vertices, np.ones(3))
    flipped, count = flip_edges(vertices, faces, normals)
    assert count > 0 and not np.array_equal(flipped, faces)
    assert manifold_report(vertices, flipped).ok
    assert euler_characteristic(flipped) == 2
    assert not against_field(vertices, flipped, normals).any()
    assert np.bincount(flipped.ravel()).min() >= 4


def test_spicule_mode_regularises_its_triangles_by_default():
    defaults = SURFACE_MODES["sdf_gauss_spicules"].defaults
    assert defaults["edge_flips"] is True and defaults["projection_order"] == 3
    _, median = _sphere_h_error("sdf_gauss_spicules", (1.0, 1.0, 1.0))
    _, before = _sphere_h_error(
        "sdf_gauss_spicules", (1.0, 1.0, 1.0), {"edge_flips": False, "projection_order": 1}
    )
    assert median < before


@pytest.mark.parametrize(
    "spacing", [(1.0, 1.0, 1.0), (0.48, 0.48, 2.75), (0.7, 0.7, 5.0), (0.1, 0.1, 4.0)]
)
def test_auto_fine_spacing_is_the_smallest_spacing_when_one_axis_is_thick(spacing):
    assert auto_fine_spacing(np.array(spacing)) == min(spacing)


@pytest.mark.parametrize("spacing", [(5.0, 0.05, 1.0), (3.0, 0.3, 3.0), (0.05, 0.05, 4.0)])
def test_auto_fine_spacing_bounds_the_nodes_per_voxel(spacing):
    spacing = np.array(spacing)
    target = auto_fine_spacing(spacing)
    assert np.prod(fine_factors(spacing, spacing.min())) > MAX_AUTO_NODES_PER_VOXEL
    assert np.prod(fine_factors(spacing, target)) <= MAX_AUTO_NODES_PER_VOXEL
    # The smallest such spacing: a little finer puts more nodes into a voxel.
    assert np.prod(fine_factors(spacing, 0.999 * target)) > MAX_AUTO_NODES_PER_VOXEL


def test_two_thick_axes_mesh_a_bounded_grid():
    # A ball 5 mm across at 5 x 0.05 x 1 mm used to be refined 100 x 1 x 20 times
    # (about 400,000 triangles, over a minute); its surface stays closed.
    spacing = np.array([5.0, 0.05, 1.0])
    centre = np.array([2, 100, 5]) * spacing
    grid = np.indices((5, 201, 11)).transpose(1, 2, 3, 0) * spacing
    labels = (np.linalg.norm(grid - centre, axis=-1) <= 4.0).astype(np.uint8)
    (surface,) = surface_from_mask(Mask(labels=labels, affine=np.diag([*spacing, 1.0])))
    assert np.prod(surface.info["refinement"]) <= MAX_AUTO_NODES_PER_VOXEL
    assert manifold_report(surface.vertices, surface.faces).ok
    voxels = np.count_nonzero(labels) * np.prod(spacing)
    assert abs(signed_volume(surface.vertices, surface.faces) / voxels - 1) < 0.05
