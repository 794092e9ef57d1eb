"""Surfaces that match the mask: sheets and genus of the mask, mirror images mirrored, volume kept.

Property tests on random masks (hypothesis) and checks on the bundled phantoms
and the PyRadiomics masks; ``benchmarks/bench_surface_quality.py`` prints the
same counts over larger sets.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lesioncurv import curvatures, read_mask, surface_from_mask
from lesioncurv.mesh import signed_volume, surface_area
from lesioncurv.surface.component_mesh import mesh_topology

ROOT = Path(__file__).resolve().parents[1]
MODES = ["raw", "sdf", "sdf_gauss", "sdf_gauss_detail", "sdf_gauss_spicules", "taubin"]
SMOOTH_MODES = ["sdf", "sdf_gauss", "sdf_gauss_detail", "sdf_gauss_spicules"]


def _topology(surface):
    return mesh_topology(surface.vertices, surface.faces)


def _volume_area(surface):
    return signed_volume(surface.vertices, surface.faces), surface_area(
        surface.vertices, surface.faces
    )


def _mirrors(mask):
    """Return the mask's mirror images: world reflected, and array flipped where that is one.

    An array flip mirrors the world only when the affine's columns are
    orthogonal; a float32 oblique affine is not quite (1e-9 of the area).
    """
    reflected = read_mask(mask.labels, affine=np.diag([-1.0, 1.0, 1.0, 1.0]) @ mask.affine)
    columns = mask.affine[:3, :3] / np.linalg.norm(mask.affine[:3, :3], axis=0)
    if np.abs(columns.T @ columns - np.eye(3)).max() > 1e-12:
        return [reflected]
    return [reflected, read_mask(mask.labels[::-1].copy(), affine=mask.affine)]


def _assert_mirrored(mask, mode):
    (surface,) = surface_from_mask(mask, mode=mode)
    volume, area = _volume_area(surface)
    for mirror in _mirrors(mask):
        (twin,) = surface_from_mask(mirror, mode=mode)
        twin_volume, twin_area = _volume_area(twin)
        assert twin_volume == pytest.approx(volume, rel=1e-9, abs=1e-12)
        assert twin_area == pytest.approx(area, rel=1e-9, abs=1e-12)
        assert len(twin.faces) == len(surface.faces)


masks = arrays(
    np.uint8,
    st.tuples(st.integers(2, 6), st.integers(2, 6), st.integers(1, 4)),
    elements=st.integers(0, 1),
)
spacings = st.sampled_from([(1.0, 1.0, 1.0), (0.5, 0.5, 2.0), (0.48, 0.48, 2.75)])


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(labels=masks, spacing=spacings, mode=st.sampled_from(MODES))
def test_random_masks_keep_the_raw_topology_and_mirror(labels, spacing, mode):
    if not labels.any():
        labels[0, 0, 0] = 1
    mask = read_mask(labels, spacing=spacing)
    (raw,) = surface_from_mask(mask, mode="raw")
    (surface,) = surface_from_mask(mask, mode=mode)  # validated closed manifold, V > 0
    assert _topology(surface) == _topology(raw)
    assert np.isfinite(surface.vertices).all()
    _assert_mirrored(mask, mode)


@pytest.mark.parametrize("mode", SMOOTH_MODES)
def test_hollow_sphere_with_a_one_voxel_wall_keeps_its_cavity(mode):
    i, j, k = np.mgrid[-8:9, -8:9, -8:9]
    r = np.sqrt(i**2 + j**2 + k**2)
    mask = read_mask(((r <= 7.5) & (r > 6.5)).astype(np.uint8), spacing=(1.0, 1.0, 1.0))
    (raw,) = surface_from_mask(mask, mode="raw")
    (surface,) = surface_from_mask(mask, mode=mode)
    assert _topology(raw) == _topology(surface)  # two sheets: outside and the cavity
    assert _topology(surface).sheets == 2
    # Too thin for its smoothing: meshed unsmoothed (or raw), never erased or shredded.
    assert signed_volume(surface.vertices, surface.faces) == pytest.approx(
        np.count_nonzero(mask.labels), rel=0.02
    )
    fields = curvatures(surface.vertices, surface.faces, methods=["vertex"])
    integral = float(np.sum(fields["G_vertex"] * fields["vertex_area"]))
    assert integral == pytest.approx(2 * np.pi * _topology(surface).euler_characteristic, abs=1e-9)


def test_a_far_stray_voxel_costs_its_own_crop_only():
    labels = np.zeros((160, 160, 60), dtype=np.uint8)
    i, j, k = np.mgrid[-6:7, -6:7, -6:7]
    labels[4:17, 4:17, 4:17] = (i**2 + j**2 + k**2) <= 36
    labels[150, 150, 55] = 1
    mask = read_mask(labels, spacing=(0.7, 0.7, 2.5))
    (surface,) = surface_from_mask(mask, mode="sdf_gauss_detail")
    assert surface.info["components"] == 2
    assert _topology(surface).sheets == 2
    # The fine grid of the whole bounding box would hold ~40M nodes; each
    # component's own fine grid is what was meshed.
    assert len(surface.faces) < 20_000


@pytest.mark.parametrize(
    "name", ["spiculated_aniso.nii.gz", "lobulated_aniso.nii.gz", "torus_oblique.nii.gz"]
)
@pytest.mark.parametrize("mode", ["sdf_gauss_detail", "sdf_gauss_spicules", "taubin"])
def test_bundled_phantoms_match_their_masks(name, mode):
    mask = read_mask(ROOT / "phantoms" / "data" / name)
    (raw,) = surface_from_mask(mask, mode="raw")
    (surface,) = surface_from_mask(mask, mode=mode)
    assert _topology(surface) == _topology(raw)
    areas = 0.5 * np.linalg.norm(
        np.cross(
            surface.vertices[surface.faces[:, 1]] - surface.vertices[surface.faces[:, 0]],
            surface.vertices[surface.faces[:, 2]] - surface.vertices[surface.faces[:, 0]],
        ),
        axis=1,
    )
    edges = surface.vertices[surface.faces] - surface.vertices[np.roll(surface.faces, 1, axis=1)]
    assert areas.min() > 1e-3 * np.median(np.sum(edges**2, axis=2))  # no sliver
    _assert_mirrored(mask, mode)


@pytest.mark.parametrize(
    "path",
    [
        *sorted((ROOT / "phantoms" / "data").glob("*.nii.gz")),
        *(
            ROOT / "tests" / "data" / "pyradiomics" / name
            for name in ("brain1_label.nrrd", "breast1_label.nrrd", "lung1_label.nrrd")
        ),
    ],
    ids=lambda path: path.name,
)
def test_smoothed_surfaces_keep_the_voxel_volume_within_one_percent(path):
    mask = read_mask(path)
    for surface in surface_from_mask(mask, mode="sdf_gauss_detail"):
        voxels = np.count_nonzero(surface.region) * np.prod(mask.spacing)
        assert signed_volume(surface.vertices, surface.faces) == pytest.approx(voxels, rel=0.01)


@pytest.mark.parametrize("mode", MODES)
def test_a_single_voxel_gets_a_tiny_closed_surface(mode):
    labels = np.zeros((5, 5, 5), dtype=np.uint8)
    labels[2, 2, 2] = 1
    (surface,) = surface_from_mask(read_mask(labels, spacing=(0.5, 0.5, 2.0)), mode=mode)
    assert _topology(surface) == mesh_topology(*_octahedron())
    assert signed_volume(surface.vertices, surface.faces) > 0


def _octahedron():
    (surface,) = surface_from_mask(
        read_mask(np.pad(np.ones((1, 1, 1), dtype=np.uint8), 1), spacing=(1.0, 1.0, 1.0)),
        mode="raw",
    )
    return surface.vertices, surface.faces


@pytest.mark.parametrize("name", ["spiculated_aniso.nii.gz", "two_lesions.nii.gz"])
def test_gauss_bonnet_column_is_each_surfaces_own(name):
    from lesioncurv import extract

    config = {"surfaces": ["raw", "sdf_gauss_detail", "taubin"]}
    for row in extract(ROOT / "phantoms" / "data" / name, config=config):
        for surface in ("raw", "sdf_gauss_detail", "taubin"):
            two_pi_chi = row[f"{surface}_gauss_bonnet_2pi_chi"]
            assert row[f"{surface}_vertex_G_integral"] == pytest.approx(two_pi_chi, abs=1e-9)
            assert two_pi_chi == pytest.approx(2 * np.pi * round(two_pi_chi / (2 * np.pi)))


def test_mirror_images_give_the_same_row_within_the_cohorts_spread(tmp_path):
    """Issue #12's target: every default descriptor within 1e-6 of its spread over a cohort."""
    from lesioncurv import extract
    from lesioncurv.rows import IDENTITY_COLUMNS, TIMING_COLUMNS
    from phantoms.cohort import write_cohort

    write_cohort(tmp_path, n_per_class=2, seed=5, images=False)
    rows, mirrored = [], []
    for path in sorted((tmp_path / "masks").glob("*.nii.gz")):
        mask = read_mask(path)
        (row,) = extract(mask)
        rows.append(row)
        for mirror in _mirrors(mask):
            (twin,) = extract(mirror)
            mirrored.append((row, twin))
    # The descriptors: not where the lesion is (identity, provenance: a reflected
    # affine puts it elsewhere), not how long it took.
    skipped = set(TIMING_COLUMNS) | set(IDENTITY_COLUMNS)
    numeric = [
        key
        for key, value in rows[0].items()
        if isinstance(value, float) and key not in skipped and not key.startswith("diagnostics_")
    ]
    spread = {key: np.nanstd([row[key] for row in rows]) for key in numeric}
    worst = 0.0
    for row, twin in mirrored:
        for key in numeric:
            a, b = row[key], twin[key]
            if np.isnan(a) and np.isnan(b):
                continue
            # A column fixed by topology (∫G dA = 4π on every ball) spreads by
            # rounding only: judge it against its size instead.
            scale = max(spread[key], 1e-6 * max(abs(a), 1.0))
            worst = max(worst, abs(a - b) / scale)
    assert worst <= 1e-6


def _spheres(*spheres: tuple[float, float, bool]) -> tuple[np.ndarray, np.ndarray]:
    """Return one mesh of icospheres (radius, x offset, outward?), far enough apart or nested."""
    import trimesh

    all_vertices, all_faces, offset = [], [], 0
    for radius, shift, outward in spheres:
        ball = trimesh.creation.icosphere(subdivisions=2, radius=radius)
        faces = ball.faces if outward else ball.faces[:, ::-1]
        all_vertices.append(ball.vertices + [shift, 0.0, 0.0])
        all_faces.append(faces + offset)
        offset += len(ball.vertices)
    return np.concatenate(all_vertices), np.concatenate(all_faces)


def test_drop_fragments_keeps_the_lesion_and_its_cavity_and_drops_small_outward_pieces():
    from lesioncurv.surface.component_mesh import FRAGMENT_VOLUME_FRACTION, drop_fragments

    body_and_tip = _spheres((8.0, 0.0, True), (1.5, 20.0, True))
    vertices, faces, dropped = drop_fragments(*body_and_tip, outward_sheets=1, sheets=1)
    assert dropped == 1
    assert mesh_topology(vertices, faces) == mesh_topology(*_spheres((8.0, 0.0, True)))
    assert signed_volume(vertices, faces) == pytest.approx(signed_volume(*_spheres((8, 0, True))))
    # A cavity (inward sheet) is the mask's; only the outward fragment goes.
    hollow = _spheres((8.0, 0.0, True), (4.0, 0.0, False), (1.5, 20.0, True))
    vertices, faces, dropped = drop_fragments(*hollow, outward_sheets=1, sheets=2)
    assert dropped == 1
    assert mesh_topology(vertices, faces).sheets == 2
    assert signed_volume(vertices, faces) < signed_volume(*_spheres((8, 0, True)))
    # A piece larger than the fraction is part of the lesion: nothing is dropped.
    assert (1.5 / 8.0) ** 3 < FRAGMENT_VOLUME_FRACTION < (4.0 / 8.0) ** 3
    two_parts = _spheres((8.0, 0.0, True), (4.0, 20.0, True))
    assert drop_fragments(*two_parts, outward_sheets=1, sheets=1)[2] == 0
    # No extra outward sheet, or a count the drop cannot reach: unchanged.
    assert drop_fragments(*body_and_tip, outward_sheets=2, sheets=2)[2] == 0
    assert drop_fragments(*body_and_tip, outward_sheets=1, sheets=3)[2] == 0


def test_a_spicule_tip_cut_off_at_its_neck_is_dropped_not_a_topology_fallback():
    # The detail margin erodes a thin spicule; where it narrows, the tip's
    # eroded core comes off the body as a closed sheet of its own. Dropping
    # that fragment keeps the σ = 3 mm body; falling back to the unsmoothed
    # `sdf` mesh (as before) made the whole surface depend on pose and offset.
    from phantoms.cohort import draw_lesion
    from phantoms.render import render_mask

    shape, _, _ = draw_lesion("spiculated", np.random.default_rng([0, 3, 1]))
    mask = render_mask(shape, spacing=(1.0, 1.0, 1.0), offset=(0.0, 0.0, 0.0), margin=3)
    surface = surface_from_mask(mask)[0]
    raw = surface_from_mask(mask, mode="raw")[0]
    assert surface.info["topology_fallbacks"] == []
    assert surface.info["fragments_removed"] == 1
    assert surface.info["sigma_mm"] == 3.0
    assert mesh_topology(surface.vertices, surface.faces) == mesh_topology(raw.vertices, raw.faces)
    volume = signed_volume(surface.vertices, surface.faces)
    assert volume == pytest.approx(signed_volume(raw.vertices, raw.faces), rel=0.03)


def test_a_surface_far_from_the_voxel_volume_is_warned_in_the_row():
    # A rod two voxels thick: the smoothed surface keeps 41 % of it.
    from lesioncurv import extract

    rod = np.zeros((12, 12, 110), dtype=np.uint8)
    rod[5:7, 5:7, 5:105] = 1
    row = extract(read_mask(rod, spacing=(1.0, 1.0, 1.0)))[0]
    assert row["status"] == "ok"
    assert row["sdf_gauss_detail_mesh_volume"] < 0.5 * row["shape_voxel_volume"]
    assert "sdf_gauss_detail: its volume" in row["warnings"]
    assert "below the voxel volume 400 mm^3" in row["warnings"]
    assert row["warnings"].isascii()  # CSV cells stay readable in any locale and in Excel
    ball = extract(ROOT / "phantoms" / "data" / "sphere_r10_aniso.nii.gz")[0]
    assert ball["warnings"] == ""
