"""The mesh toolkit (lesioncurv.mesh) against exact identities and a brute-force reference."""

from __future__ import annotations

import numpy as np
import pytest

from lesioncurv import mesh
from lesioncurv.curvature import curvatures
from lesioncurv.errors import MeshError
from phantoms import meshes

# the unit tetrahedron, faces counter-clockwise seen from outside
TETRA_V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
TETRA_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def _cube() -> tuple[np.ndarray, np.ndarray]:
    """The unit cube [0, 1]³, two outward triangles per side."""
    v = np.array([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)])
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    f = np.array([[a, b, c] for a, b, c, d in quads] + [[a, c, d] for a, b, c, d in quads])
    return v, f


def _two_spheres() -> tuple[np.ndarray, np.ndarray]:
    v, f = meshes.icosphere(2)
    return np.concatenate([v, v + 3.0, [[9.0, 9, 9]]]), np.concatenate([f, f + len(v)])


def test_validate_mesh_types_and_errors() -> None:
    v, f = mesh.validate_mesh(TETRA_V.astype(np.int32).tolist(), TETRA_F.astype(np.uint8))
    assert v.dtype == np.float64 and f.dtype == np.intp
    assert v.flags.c_contiguous and f.flags.c_contiguous
    same_v, same_f = mesh.validate_mesh(v, f)
    assert same_v is v and same_f is f  # no copy when the types are right
    with pytest.raises(MeshError, match="lesion 3: faces must have shape"):
        mesh.validate_mesh(v, [[0, 1]], name="lesion 3")
    with pytest.raises(MeshError, match="no faces"):
        mesh.validate_mesh(v, np.zeros((0, 3), int))
    empty_v, empty_f = mesh.validate_mesh(np.zeros((0, 3)), [], allow_empty=True)
    assert empty_v.shape == (0, 3) and empty_f.shape == (0, 3) and empty_f.dtype == np.intp
    flipped = TETRA_F.copy()
    flipped[0] = flipped[0, ::-1]
    with pytest.raises(MeshError, match="not consistently oriented"):
        mesh.validate_mesh(TETRA_V, flipped)
    mesh.validate_mesh(TETRA_V, flipped, topology=False)  # arrays only


def test_face_cross_areas_and_normals() -> None:
    v, f = meshes.perturbed(*meshes.icosphere(2), amplitude=0.05)
    a, b, c = (v[f[:, k]] for k in range(3))
    cross = mesh.face_cross(v, f)
    np.testing.assert_array_equal(cross, np.cross(b - a, c - a))  # the same bits
    np.testing.assert_array_equal(mesh.face_areas(v, f), 0.5 * np.linalg.norm(cross, axis=1))
    np.testing.assert_allclose(np.linalg.norm(mesh.face_normals(v, f), axis=1), 1.0)
    right = np.array([[0.0, 0, 0], [2, 0, 0], [0, 3, 0], [1, 0, 0]])
    faces = np.array([[0, 1, 2], [0, 3, 1]])  # the second face is flat (collinear)
    np.testing.assert_array_equal(mesh.face_areas(right, faces), [3.0, 0.0])
    np.testing.assert_array_equal(mesh.face_normals(right, faces), [[0, 0, 1], [0, 0, 0]])
    assert mesh.surface_area(*_cube()) == 6.0
    assert mesh.surface_area(np.zeros((0, 3)), np.zeros((0, 3), int)) == 0.0


def test_volumes_are_exact_on_polyhedra() -> None:
    assert mesh.signed_volume(TETRA_V, TETRA_F) == pytest.approx(1 / 6, rel=1e-15)
    assert mesh.signed_volume(TETRA_V, TETRA_F[:, ::-1]) == pytest.approx(-1 / 6, rel=1e-15)
    cube_v, cube_f = _cube()
    for origin in (None, (0.0, 0.0, 0.0), (5.0, -3.0, 2.0)):
        assert mesh.signed_volume(cube_v, cube_f, origin=origin) == pytest.approx(1.0, rel=1e-15)
        per_face = mesh.face_volumes(cube_v, cube_f, origin=origin)
        assert per_face.sum() == pytest.approx(1.0, rel=1e-15)
    # far from the world origin the centroid apex keeps the digits
    far = cube_v * 1e-3 + 1e4
    assert mesh.signed_volume(far, cube_f) == pytest.approx(1e-9, rel=1e-6)


def test_sphere_volume_and_area() -> None:
    v, f = meshes.icosphere(5, radius=2.0)
    assert mesh.signed_volume(v, f) == pytest.approx(4 / 3 * np.pi * 8, rel=1e-3)
    assert mesh.surface_area(v, f) == pytest.approx(4 * np.pi * 4, rel=1e-3)
    # the same mesh: volume of the polyhedron, whatever the apex
    assert mesh.signed_volume(v, f, origin=(0.0, 0, 0)) == pytest.approx(
        mesh.signed_volume(v, f), rel=1e-12
    )


def test_edges_euler_and_components() -> None:
    edges, counts, directed = mesh.edge_face_counts(TETRA_F)
    assert edges.tolist() == [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]
    assert (counts == 2).all() and (directed == 1).all()
    assert mesh.euler_characteristic(TETRA_F) == 2
    assert mesh.euler_characteristic(meshes.torus(24, 12)[1]) == 0
    v, f = _two_spheres()
    assert mesh.euler_characteristic(f) == 4  # the unreferenced vertex does not count
    assert mesh.euler_characteristic(np.zeros((0, 3), int)) == 0
    count, labels = mesh.components(f, len(v))
    assert count == 3  # two spheres and the isolated vertex
    n = len(meshes.icosphere(2)[0])
    assert (labels[:n] == 0).all() and (labels[n:-1] == 1).all() and labels[-1] == 2
    open_edges = mesh.edge_face_counts(meshes.spherical_cap(2)[1])[1]
    assert (open_edges == 1).any() and open_edges.max() == 2


@pytest.mark.parametrize(
    ("defect", "message"),
    [
        ("flip", r"3 edge\(s\) are traversed the same way .* not consistently oriented"),
        ("fin", r"1 edge\(s\) are in more than two faces"),
        ("copy", r"2 face\(s\) repeat the three vertices of another face"),
        ("reversed copy", r"1 face\(s\) repeat the three vertices of another face"),
        ("repeated index", r"1 face\(s\) repeat a vertex index \(first: face 80 = \[4, 7, 4\]\)"),
    ],
)
def test_check_edges_names_each_defect(defect: str, message: str) -> None:
    v, f = meshes.icosphere(1)
    n = len(v)
    if defect == "flip":
        f = f.copy()
        f[5] = f[5, ::-1]
    elif defect == "fin":
        f = np.concatenate([f, [[f[0, 0], f[0, 1], n]]])
        n += 1
    elif defect == "copy":
        f = np.concatenate([f, f[3:5]])
    elif defect == "reversed copy":
        f = np.concatenate([f, f[3:4, ::-1]])
    else:
        f = np.concatenate([f, [[4, 7, 4]]])
    with pytest.raises(MeshError, match=message):
        mesh.check_edges(f, n)


def test_sort_corners_groups_each_vertex_in_face_order() -> None:
    start, ahead, behind = mesh.sort_corners(TETRA_F, 5)
    assert start.tolist() == [0, 3, 6, 9, 12, 12]  # vertex 4 is unreferenced
    assert ahead[:3].tolist() == [2, 1, 3] and behind[:3].tolist() == [1, 3, 2]
    assert ahead.dtype == np.int32


def test_two_faces_back_to_back_are_duplicates() -> None:
    with pytest.raises(MeshError, match="repeat the three vertices"):
        mesh.check_edges(np.array([[0, 1, 2], [0, 2, 1]]), 3)


def _reference(faces: np.ndarray, n: int) -> tuple[np.ndarray, bool]:
    """Boundary mask and soundness by sorting every edge (edge_face_counts)."""
    edges, counts, directed = mesh.edge_face_counts(faces)
    boundary = np.zeros(n, dtype=bool)
    boundary[edges[counts == 1].ravel()] = True
    duplicate = len(np.unique(np.sort(faces, axis=1), axis=0)) < len(faces)
    sound = not (duplicate or (counts > 2).any() or ((counts == 2) & (directed != 1)).any())
    return boundary, sound


def test_check_edges_matches_a_sort_of_all_edges() -> None:
    # random holes, flips, copies and a vertex numbering that makes the hash keys collide
    rng = np.random.default_rng(7)
    base_v, base_f = meshes.torus(40, 20)
    for trial in range(60):
        f = base_f[rng.random(len(base_f)) > rng.choice([0.0, 0.1, 0.5])]
        if trial % 3 == 1:
            pick = rng.integers(len(f))
            f = np.concatenate([f, f[pick : pick + 1, ::-1] if trial % 2 else f[pick : pick + 1]])
        if trial % 5 == 2:
            f = f.copy()
            f[0] = f[0, ::-1]
        n = len(base_v) * 1024 if trial % 2 else len(base_v)
        renumber = rng.permutation(n)[: len(base_v)] if trial % 2 else np.arange(n)
        f = renumber[f]
        boundary, sound = _reference(f, n)
        if sound:
            np.testing.assert_array_equal(mesh.check_edges(f, n), boundary)
            with_corners = mesh.check_edges(f, n, corners=mesh.sort_corners(f, n))
            np.testing.assert_array_equal(with_corners, boundary)
        else:
            with pytest.raises(MeshError):
                mesh.check_edges(f, n)


def test_open_mesh_boundary_is_flagged_and_curvature_finite() -> None:
    for v, f in (meshes.spherical_cap(3), meshes.plane("equilateral"), (TETRA_V, TETRA_F[:3])):
        boundary = mesh.check_edges(f, len(v))
        assert boundary.any()
        np.testing.assert_array_equal(boundary, _reference(f, len(v))[0])
        c = curvatures(v, f)
        np.testing.assert_array_equal(c["boundary"], boundary)
        for key, value in c.items():
            assert np.isfinite(value).all(), key
    assert not mesh.check_edges(TETRA_F, 4).any()
