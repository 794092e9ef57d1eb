"""surface_from_mask, raw mode: closed outward manifolds, invariance, reference volumes, areas."""

from __future__ import annotations

import csv
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy import ndimage

from lesioncurv import LabelError, Mask, read_mask, surface_from_mask
from lesioncurv.surface.topology import manifold_report, signed_volume, surface_area

DATA = Path(__file__).parent / "data"
PYRADIOMICS = DATA / "pyradiomics"
CASES = {
    "brain1": PYRADIOMICS / "brain1_label.nrrd",
    "breast1": PYRADIOMICS / "breast1_label.nrrd",
    "lung1": PYRADIOMICS / "lung1_label.nrrd",
    "prostate_phantom": PYRADIOMICS / "prostate_phantom_subvolume-label.nrrd",
}


def _volume_area(surface) -> tuple[float, float]:
    return signed_volume(surface.vertices, surface.faces), surface_area(
        surface.vertices, surface.faces
    )


def _assert_closed_outward(surface) -> None:
    report = manifold_report(surface.vertices, surface.faces)
    assert report.ok, report
    assert signed_volume(surface.vertices, surface.faces) > 0
    assert surface.vertices.dtype == np.float64
    assert surface.faces.dtype == np.int64


def _pyradiomics_reference() -> dict[tuple[str, int], dict[str, float]]:
    with open(PYRADIOMICS / "pyradiomics-3.1.0-shape.csv") as handle:
        return {
            (row["case"], int(row["label"])): {
                k: float(v) for k, v in row.items() if k not in ("case", "label")
            }
            for row in csv.DictReader(handle)
        }


def test_ibsi_phantom_raw_volume_and_area():
    (surface,) = surface_from_mask(DATA / "ibsi" / "mask.nii.gz", mode="raw")
    _assert_closed_outward(surface)
    volume, area = _volume_area(surface)
    assert abs(volume - 556) <= 4, volume
    assert abs(area - 388) <= 3, area
    # The manual's recipe (plain marching cubes at 0.5) gives 556.33 and 388.07.
    assert volume == pytest.approx(556.3333, abs=1e-3)
    assert area == pytest.approx(388.0706, abs=1e-3)
    assert surface.voxel_count == 74


# Our raw mesh against PyRadiomics 3.1.0's frozen values (connectivity 2: edge-sharing
# voxels joined). Relative differences measured; "open" marks labels where PyRadiomics'
# marching cubes leaves holes at ambiguous voxel patterns, so its numbers are not a volume
# (label 1 even comes out negative) and ours, from a closed manifold, differ.
PYRADIOMICS_COMPARISON = {
    # (case, label): (our volume mm³, our area mm², PyRadiomics closed?)
    ("brain1", 1): (16156.77, 6438.50, True),
    ("breast1", 1): (124.09, 172.89, True),
    ("lung1", 1): (1330.98, 782.24, True),
    ("prostate_phantom", 9): (6668.62, 6716.12, True),
    ("prostate_phantom", 1): (52.19, 559.63, False),
    ("prostate_phantom", 7): (47.87, 561.77, False),
    ("prostate_phantom", 8): (2028.09, 5898.38, False),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_pyradiomics_masks_are_closed_and_match_where_pyradiomics_is_closed(case):
    reference = _pyradiomics_reference()
    surfaces = surface_from_mask(CASES[case], mode="raw")
    assert surfaces
    for surface in surfaces:
        _assert_closed_outward(surface)
        volume, area = _volume_area(surface)
        ours_volume, ours_area, closed = PYRADIOMICS_COMPARISON[(case, surface.label)]
        assert volume == pytest.approx(ours_volume, abs=0.01)
        assert area == pytest.approx(ours_area, abs=0.01)
        theirs = reference[(case, surface.label)]
        if closed:
            assert volume == pytest.approx(theirs["MeshVolume"], rel=0.01)
            assert area == pytest.approx(theirs["SurfaceArea"], rel=0.01)
        # Our mesh volume is never far from the voxel volume, even where PyRadiomics' is.
        assert 0.3 * theirs["VoxelVolume"] < volume < 1.1 * theirs["VoxelVolume"]


@pytest.mark.parametrize("connectivity", [1, 2, 3])
def test_prostate_chains_are_manifold_for_every_connectivity(connectivity):
    for surface in surface_from_mask(
        CASES["prostate_phantom"], connectivity=connectivity, mode="raw"
    ):
        _assert_closed_outward(surface)
        assert surface.touches_border


def test_plain_marching_cubes_is_not_manifold_on_prostate_label_1():
    """The trap the ambiguity handling exists for: skimage at exactly 0.5 leaves bad edges."""
    from skimage.measure import marching_cubes

    region = np.pad(read_mask(CASES["prostate_phantom"]).labels == 1, 1).astype(np.float32)
    vertices, faces, _, _ = marching_cubes(region, 0.5, method="lewiner")
    assert not manifold_report(vertices, faces).ok


def test_connectivity_decides_whether_edge_neighbours_are_joined():
    labels = np.zeros((4, 4, 3), np.uint8)
    labels[1, 1, 1] = labels[2, 2, 1] = 1  # share one edge
    mask = read_mask(labels, spacing=(1, 1, 1))
    joined = surface_from_mask(mask, connectivity=2, mode="raw")[0]
    apart = surface_from_mask(mask, connectivity=1, mode="raw")[0]
    # Two separate octahedra of volume 1/6 each, or one tube that is larger.
    assert signed_volume(apart.vertices, apart.faces) == pytest.approx(2 / 6)
    assert signed_volume(joined.vertices, joined.faces) > 2 / 6 + 0.01
    assert len(surface_from_mask(mask, components="split", connectivity=1, mode="raw")) == 2
    assert len(surface_from_mask(mask, components="split", connectivity=2, mode="raw")) == 1


def test_single_voxel_lesion_is_an_octahedron():
    labels = np.zeros((3, 3, 3), np.uint8)
    labels[1, 1, 1] = 1
    (surface,) = surface_from_mask(read_mask(labels, spacing=(0.5, 0.5, 3.0)), mode="raw")
    _assert_closed_outward(surface)
    assert len(surface.faces) == 8
    assert signed_volume(surface.vertices, surface.faces) == pytest.approx(0.75 / 6)


def test_lesion_touching_border_is_closed():
    labels = np.zeros((6, 6, 6), np.uint8)
    labels[:3, :, 4:] = 1  # touches five faces of the grid
    (surface,) = surface_from_mask(read_mask(labels, spacing=(1, 1, 1)), mode="raw")
    _assert_closed_outward(surface)
    assert surface.touches_border
    assert (
        surface_from_mask(read_mask(np.pad(labels, 2), spacing=(1, 1, 1)), mode="raw")[
            0
        ].touches_border
        is False
    )


def test_split_orders_components_largest_first_and_merge_keeps_one_surface():
    labels = np.zeros((12, 8, 8), np.uint8)
    labels[1:3, 1:3, 1:3] = 2
    labels[5:10, 2:6, 2:6] = 2
    labels[10, 7, 7] = 3
    mask = read_mask(labels, spacing=(1, 1, 1))
    split = surface_from_mask(mask, label=2, components="split", mode="raw")
    assert [s.component for s in split] == [1, 2]
    assert [s.voxel_count for s in split] == [80, 8]
    merged = surface_from_mask(mask, label=2, mode="raw")
    assert len(merged) == 1 and merged[0].component == 0 and merged[0].voxel_count == 88
    assert [s.label for s in surface_from_mask(mask, mode="raw")] == [2, 3]
    assert sum(signed_volume(s.vertices, s.faces) for s in split) == pytest.approx(
        signed_volume(merged[0].vertices, merged[0].faces)
    )


def test_cavity_faces_point_into_the_cavity():
    labels = np.zeros((9, 9, 9), np.uint8)
    labels[1:8, 1:8, 1:8] = 1
    labels[3:6, 3:6, 3:6] = 0
    (surface,) = surface_from_mask(read_mask(labels, spacing=(1, 1, 1)), mode="raw")
    _assert_closed_outward(surface)
    centroid = surface.vertices[surface.faces].mean(axis=1)
    a, b, c = (surface.vertices[surface.faces[:, n]] for n in range(3))
    normals = np.cross(b - a, c - a)
    centre = np.array([4.0, 4.0, 4.0])
    inner = np.abs(centroid - centre).max(axis=1) < 2.0
    assert inner.any() and (~inner).any()
    radial = np.einsum("ij,ij->i", normals, centroid - centre)
    assert np.all(radial[~inner] > 0)  # outer wall: away from the tissue, outwards
    assert np.all(radial[inner] < 0)  # cavity wall: into the cavity, towards the centre


def test_region_and_affine_describe_the_lesion_voxels():
    mask = read_mask(CASES["prostate_phantom"])
    for surface in surface_from_mask(mask, mode="raw"):
        centres = surface.voxel_centres()
        expected = mask.index_to_world(np.argwhere(mask.labels == surface.label))
        assert len(centres) == len(expected)
        order = np.lexsort(centres.T)
        np.testing.assert_allclose(centres[order], expected[np.lexsort(expected.T)], atol=1e-9)
        assert surface.voxel_volume == pytest.approx(mask.voxel_volume)


# --- invariance ----------------------------------------------------------------


def _lesion() -> np.ndarray:
    rng = np.random.default_rng(7)
    labels = (ndimage.gaussian_filter(rng.random((14, 12, 9)), 1.2) > 0.5).astype(np.uint8)
    return labels


def _measure(labels: np.ndarray, affine: np.ndarray, mode: str = "raw") -> tuple[float, float]:
    surfaces = surface_from_mask(read_mask(labels, affine=affine), mode=mode)
    for surface in surfaces:
        _assert_closed_outward(surface)
    return (
        sum(signed_volume(s.vertices, s.faces) for s in surfaces),
        sum(surface_area(s.vertices, s.faces) for s in surfaces),
    )


def _flip_axis(labels: np.ndarray, affine: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    flipped = affine.copy()
    flipped[:3, 3] = affine[:3, 3] + (labels.shape[axis] - 1) * affine[:3, axis]
    flipped[:3, axis] = -affine[:3, axis]
    return np.flip(labels, axis), flipped


def _permute(labels: np.ndarray, affine: np.ndarray, order) -> tuple[np.ndarray, np.ndarray]:
    permuted = affine.copy()
    permuted[:3, :3] = affine[:3, :3][:, list(order)]
    return labels.transpose(order), permuted


def invariance_variants(labels: np.ndarray, affine: np.ndarray):
    """Return (name, labels, affine) triples that describe the same physical object."""
    variants = [("padded", np.pad(labels, ((3, 1), (0, 2), (4, 4))), affine.copy())]
    variants[0][2][:3, 3] -= affine[:3, :3] @ np.array([3.0, 0.0, 4.0])
    for axis in range(3):
        variants.append((f"flip{axis}", *_flip_axis(labels, affine, axis)))
    variants.append(("permute201", *_permute(labels, affine, (2, 0, 1))))
    variants.append(("permute102", *_permute(labels, affine, (1, 0, 2))))
    # Every flip above gives a left-handed affine of the same object.
    # Oblique: the world rotated by 30 degrees about z and 20 about x.
    rotation = _rotation(30.0, 2) @ _rotation(20.0, 0)
    oblique = affine.copy()
    oblique[:3, :] = rotation @ affine[:3, :]
    variants.append(("oblique", labels, oblique))
    variants.append(("oblique flipped", *_flip_axis(labels, oblique, 1)))
    return variants


def _rotation(degrees: float, axis: int) -> np.ndarray:
    angle = np.radians(degrees)
    c, s = np.cos(angle), np.sin(angle)
    a, b = [n for n in range(3) if n != axis]
    rotation = np.eye(3)
    rotation[a, a], rotation[a, b], rotation[b, a], rotation[b, b] = c, -s, s, c
    return rotation


@pytest.mark.parametrize("mode", ["raw"])
def test_volume_and_area_invariant_under_padding_flips_permutations(mode):
    labels = _lesion()
    affine = np.diag([0.48, 0.6, 2.75, 1.0])
    affine[:3, 3] = [-30.0, 12.0, 100.0]
    volume, area = _measure(labels, affine, mode)
    variants = invariance_variants(labels, affine)
    assert sum(np.linalg.det(a[:3, :3]) < 0 for _, _, a in variants) >= 3
    for name, variant, variant_affine in variants:
        v, a = _measure(variant, variant_affine, mode)
        assert v == pytest.approx(volume, rel=1e-9), name
        assert a == pytest.approx(area, rel=1e-9), name


def test_left_handed_affine_keeps_outward_orientation():
    labels = _lesion()
    left = np.diag([-0.7, 0.7, 3.0, 1.0])
    right = np.diag([0.7, 0.7, 3.0, 1.0])
    v_left, a_left = _measure(labels, left)
    v_right, a_right = _measure(labels, right)
    assert v_left > 0
    assert v_left == pytest.approx(v_right, rel=1e-9)
    assert a_left == pytest.approx(a_right, rel=1e-9)
    # brain1's direction is diag(1, -1, 1): a reflected map in a real file.
    assert np.linalg.det(read_mask(CASES["brain1"]).affine[:3, :3]) < 0


@settings(max_examples=25, deadline=None)
@given(
    labels=arrays(np.uint8, st.tuples(*[st.integers(1, 6)] * 3), elements=st.integers(0, 2)),
    spacing=st.tuples(*[st.floats(0.3, 4.0)] * 3),
    connectivity=st.sampled_from([1, 2, 3]),
)
def test_random_masks_give_closed_outward_manifolds(labels, spacing, connectivity):
    mask = Mask(labels=labels, affine=np.diag([*spacing, 1.0]))
    if not labels.any():
        with pytest.raises(LabelError):
            surface_from_mask(mask, mode="raw")
        return
    for components in ("merge", "split"):
        surfaces = surface_from_mask(
            mask, components=components, connectivity=connectivity, mode="raw"
        )
        for surface in surfaces:
            _assert_closed_outward(surface)
        counted = sum(s.voxel_count for s in surfaces)
        assert counted == np.count_nonzero(labels)


def test_large_volume_is_meshed_on_the_lesion_box_only():
    labels = np.zeros((512, 512, 300), np.uint8)
    i, j, k = np.ogrid[:80, :80, :60]
    labels[200:280, 150:230, 100:160] = (
        (i - 40) ** 2 + (j - 40) ** 2 + (k - 30) ** 2 * 1.5
    ) < 38**2
    mask = read_mask(labels, spacing=(0.7, 0.7, 1.0))
    tracemalloc.start()
    (surface,) = surface_from_mask(mask, mode="raw")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    _assert_closed_outward(surface)
    # The volume is 78.6 MB; a float64 copy would be 629 MB. The box is 0.38 M voxels.
    assert peak < 0.5 * labels.nbytes, peak


def test_reflected_large_volume_is_not_copied():
    # A y-flipped direction (common in DICOM/ITK) makes the canonical view strided.
    labels = np.zeros((400, 400, 200), np.int32)
    labels[100:130, 200:240, 50:60] = 5
    affine = np.diag([0.7, -0.7, 2.0, 1.0])
    mask = read_mask(labels, affine=affine)
    tracemalloc.start()
    (surface,) = surface_from_mask(mask, label=5, mode="raw")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    _assert_closed_outward(surface)
    assert peak < 0.05 * labels.nbytes, peak  # the volume is 128 MB


def test_fans_per_vertex_with_int32_faces_beyond_46341_vertices():
    # (vertex, neighbour) keys reach n_vertices²: int32 faces must not wrap them.
    from lesioncurv.surface.topology import fans_per_vertex

    tetrahedron = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    bow_tie = np.concatenate([tetrahedron, np.where(tetrahedron == 0, 0, tetrahedron + 3)])
    offset, n_vertices = 60_000, 60_010
    faces = (bow_tie + offset).astype(np.int32)
    fans = fans_per_vertex(faces, n_vertices)
    assert fans[offset] == 2  # the shared apex: two fans
    assert np.array_equal(fans, fans_per_vertex(faces.astype(np.int64), n_vertices))
    assert fans.sum() == 2 + 6
