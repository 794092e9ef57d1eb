"""Input validation and degenerate meshes (issue 2, docs/methods.md "Degenerate meshes")."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import lesioncurv
from lesioncurv.curvature import CurvatureOptions, curvatures, face_curvatures, mesh_geometry
from lesioncurv.curvature.options import MAX_NORMAL_ITERATIONS
from lesioncurv.errors import ConfigError, MeshError
from lesioncurv.mesh import edge_face_counts
from phantoms import meshes

PER_VERTEX = (
    "H_triangular",
    "G_triangular",
    "k1_triangular",
    "k2_triangular",
    "G_vertex",
    "H_laplace_beltrami",
    "H_concentrated",
    "H_barycentric",
    "normal",
    "principal_direction",
)


def _finite_where_faces(c: dict[str, np.ndarray], mask: np.ndarray) -> None:
    for key, value in c.items():
        assert np.isfinite(value[mask]).all(), key


def test_public_api_names() -> None:
    assert lesioncurv.curvatures is curvatures
    assert lesioncurv.face_curvatures is face_curvatures
    v, f = meshes.icosphere(1)
    c = curvatures(v, f)
    for key in PER_VERTEX:
        assert key in c
    for name in ("laplace_beltrami", "concentrated", "barycentric"):
        assert f"k1_{name}" in c and f"k2_{name}" in c
    assert c["normal"].shape == (len(v), 3) and c["principal_direction"].shape == (len(v), 3)
    assert c["vertex_area"].shape == (len(v),)


@pytest.mark.parametrize(
    ("vertices", "faces", "message"),
    [
        (np.zeros((4, 2)), [[0, 1, 2]], "vertices must have shape"),
        (np.zeros((4, 3)), [[0, 1, 2, 3]], "faces must have shape"),
        (np.zeros((0, 3)), np.zeros((0, 3), int), "no vertices"),
        (np.eye(3), np.zeros((0, 3), int), "no faces"),
        (np.eye(3), [[0, 1, 3]], "outside"),
        (np.eye(3), [[0, -1, 2]], "outside"),
        (np.eye(3), [[0.0, 1.0, 2.0]], "integer"),
        (np.eye(3).astype(complex), [[0, 1, 2]], "real numbers"),
        (np.eye(3).astype(bool), [[0, 1, 2]], "real numbers"),
        (np.array([[0, 0, 0], [1, 0, np.nan], [0, 1, 0]]), [[0, 1, 2]], "non-finite"),
        (np.array([[0, 0, 0], [1, 0, np.inf], [0, 1, 0]]), [[0, 1, 2]], "vertex 1"),
        ([[0, 0], [1, 0, 0]], [[0, 1, 2]], "<array>"),
    ],
)
def test_validation(vertices, faces, message: str) -> None:
    with pytest.raises(MeshError, match=message):
        curvatures(vertices, faces)
    with pytest.raises(ValueError):
        face_curvatures(vertices, faces)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"normals": "vertex"},
        {"weighting": "angle"},
        {"normal_iterations": -1},
        {"normal_iterations": 1.5},
        {"methods": ["gaussian"]},
    ],
)
def test_bad_options(kwargs: dict) -> None:
    v, f = meshes.icosphere(1)
    with pytest.raises(ValueError):
        curvatures(v, f, **kwargs)


@pytest.mark.parametrize("iterations", [MAX_NORMAL_ITERATIONS + 1, 1e9])
def test_engine_obeys_the_configuration_bound(iterations: float) -> None:
    """A direct call refuses what a configuration file refuses (one rule: CurvatureOptions)."""
    v, f = meshes.icosphere(1)
    message = f"'normal_iterations' must be ≤ {MAX_NORMAL_ITERATIONS}"
    with pytest.raises(ConfigError, match=f"curvatures\\(\\): {message}"):
        curvatures(v, f, normal_iterations=iterations)
    with pytest.raises(ConfigError, match=f"mesh_geometry\\(\\): {message}"):
        mesh_geometry(v, f, normal_iterations=iterations)
    with pytest.raises(ConfigError, match=message):
        CurvatureOptions(normal_iterations=iterations)
    assert np.isfinite(
        curvatures(v, f, normal_iterations=MAX_NORMAL_ITERATIONS)["H_triangular"]
    ).all()


def test_integer_and_list_input() -> None:
    v, f = meshes.lattice("square", size=2)[:2]
    a = curvatures(v.astype(np.int32), f.astype(np.uint16))
    b = curvatures(v.tolist(), f.tolist())
    for key in PER_VERTEX:
        np.testing.assert_array_equal(a[key], b[key])


def test_unreferenced_vertices_get_nan_and_zero_area() -> None:
    v, f = meshes.icosphere(2)
    base = curvatures(v, f)
    v2 = np.concatenate([v, v[:1], [[5.0, 5.0, 5.0]]])  # a duplicate and an isolated vertex
    c = curvatures(v2, f)
    n = len(v)
    for key in PER_VERTEX:
        assert np.isnan(c[key][n:]).all(), key
        np.testing.assert_array_equal(c[key][:n], base[key], err_msg=key)
    np.testing.assert_array_equal(c["vertex_area"][n:], 0.0)


def test_zero_area_face_in_closed_mesh() -> None:
    v, f = meshes.icosphere(2)
    # split edge (i, j) of face 0 at its midpoint m on one side only, and close the
    # T-junction with the zero-area face (i, j, m)
    i, j, k = f[0]
    m = len(v)
    v2 = np.concatenate([v, [(v[i] + v[j]) / 2]])
    f2 = np.concatenate([f[1:], [[i, m, k], [m, j, k], [i, j, m]]])
    c = curvatures(v2, f2)
    _finite_where_faces(c, np.ones(len(v2), dtype=bool))
    assert abs(np.sum(c["G_vertex"] * c["vertex_area"]) - 4 * np.pi) < 1e-9
    fc = face_curvatures(v2, f2)
    assert np.isnan(fc["H_triangular"][-1]) and fc["area"][-1] < 1e-15
    assert np.isfinite(fc["H_triangular"][:-1]).all()
    far = np.linalg.norm(v2 - v2[m], axis=1) > 0.6
    np.testing.assert_allclose(c["H_triangular"][far], 1.0, atol=0.03)


def test_coincident_vertices_give_degenerate_faces() -> None:
    v, f = meshes.icosphere(2)
    v2 = np.concatenate([v, v[:1], v[:1]])  # two exact duplicates of vertex 0
    n = len(v)
    f2 = np.concatenate([f, [[n, n + 1, 0]]])  # distinct indices, zero area
    c = curvatures(v2, f2)
    _finite_where_faces(c, np.arange(len(v2)) < n)
    for key in ("H_triangular", "H_laplace_beltrami", "H_concentrated", "H_barycentric"):
        assert np.isnan(c[key][n:]).all()  # only a degenerate face there: documented NaN
    assert c["boundary"][[0, n, n + 1]].all() and c["boundary"].sum() == 3
    fc = face_curvatures(v2, f2)
    assert np.isnan(fc["G_triangular"][-1])
    assert np.isfinite(fc["G_triangular"][:-1]).all()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ([[0, 0, 1]], "1 face.s. repeat a vertex index .first: face 320"),
        ("copy", "repeat the three vertices of another face"),
        ("fin", "1 edge.s. are in more than two faces"),
        ("flip", "not consistently oriented"),
    ],
)
def test_unsound_meshes_raise(extra: object, message: str) -> None:
    v, f = meshes.icosphere(2)
    if extra == "copy":
        f2 = np.concatenate([f, f[7:8]])
    elif extra == "fin":  # a third face on edge (i, j)
        i, j, _ = f[0]
        v = np.concatenate([v, [1.5 * (v[i] + v[j]) / 2]])
        f2 = np.concatenate([f, [[i, j, len(v) - 1]]])
    elif extra == "flip":
        f2 = f.copy()
        f2[0] = f2[0, ::-1]
    else:
        f2 = np.concatenate([f, extra])
    with pytest.raises(MeshError, match=message):
        curvatures(v, f2)
    with pytest.raises(MeshError, match=message):
        face_curvatures(v, f2)


def test_seam_of_duplicated_vertices_acts_as_boundary() -> None:
    v, f = meshes.icosphere(3)
    # unweld vertex 0: faces on one side use a copy
    n = len(v)
    v2 = np.concatenate([v, v[:1]])
    f2 = f.copy()
    around = np.flatnonzero((f == 0).any(axis=1))
    side = around[: len(around) // 2]
    f2[side] = np.where(f2[side] == 0, n, f2[side])
    c = curvatures(v2, f2)
    _finite_where_faces(c, np.ones(len(v2), dtype=bool))
    assert c["projected_angle_sum"][0] < 2 * np.pi and c["projected_angle_sum"][n] < 2 * np.pi
    # every other vertex keeps its faces and its normal, hence its angle deficit and
    # L-B mean; values that use vertex 0's normal change only in its 1-ring
    welded = curvatures(v, f)
    others = np.arange(1, n)
    for key in ("G_vertex", "H_laplace_beltrami"):
        np.testing.assert_allclose(c[key][others], welded[key][others], rtol=1e-12, err_msg=key)
    ring = np.setdiff1d(np.unique(f[around]), [0])
    far = np.setdiff1d(others, ring)
    for key in ("H_triangular", "G_triangular", "H_barycentric"):
        np.testing.assert_allclose(c[key][far], welded[key][far], rtol=1e-12, err_msg=key)
    changed = np.flatnonzero(~np.isclose(c["H_concentrated"][:n], welded["H_concentrated"]))
    assert set(changed) <= set(np.unique(f[around]))


def test_non_manifold_vertex() -> None:
    v, f = meshes.icosphere(2)
    v2 = np.concatenate([v, v + np.array([3.0, 0.0, 0.0])])
    n = len(v)
    # a second sphere touching the first through a shared vertex (non-manifold vertex)
    second = f + n
    second = np.where(second == n, 5, second)
    f2 = np.concatenate([f, second])
    c = curvatures(v2, f2)
    used = np.zeros(len(v2), dtype=bool)
    used[f2.ravel()] = True
    _finite_where_faces(c, used)
    assert np.isnan(c["H_triangular"][n])  # the replaced vertex is unreferenced
    assert not c["boundary"].any()
    far = np.linalg.norm(v2[:n] - v2[5], axis=1) > 0.8
    np.testing.assert_allclose(c["H_concentrated"][:n][far], 1.0, atol=0.03)


def test_open_meshes_are_finite_and_flag_their_boundary() -> None:
    for v, f in (meshes.spherical_cap(3), meshes.plane("square")):
        c = curvatures(v, f)
        _finite_where_faces(c, np.ones(len(v), dtype=bool))
        edges, counts, _ = edge_face_counts(f)
        rim = np.zeros(len(v), dtype=bool)
        rim[edges[counts == 1].ravel()] = True
        np.testing.assert_array_equal(c["boundary"], rim)
        assert (c["projected_angle_sum"][rim] < 2 * np.pi - 1e-6).all()
        fc = face_curvatures(v, f)
        assert all(np.isfinite(value).all() for value in fc.values())


def test_unwelded_triangle_soup_warns_and_welded_or_open_meshes_do_not() -> None:
    v, f = meshes.icosphere(2)
    soup_vertices = v[f].reshape(-1, 3)  # as an STL file stores them
    soup_faces = np.arange(len(soup_vertices)).reshape(-1, 3)
    with pytest.warns(RuntimeWarning, match=r"unwelded triangle soup") as caught:
        c = curvatures(soup_vertices, soup_faces)
    assert caught[0].filename == __file__  # points at the caller's line
    assert c["boundary"].all()
    np.testing.assert_allclose(c["H_triangular"], 0.0, atol=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        curvatures(v, f)
        curvatures(*meshes.spherical_cap(3))
        # Separate triangles that share no position are not a soup of one surface.
        curvatures(
            [[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 0, 0], [6, 0, 0], [5, 1, 0]],
            [[0, 1, 2], [3, 4, 5]],
        )


def test_single_triangle_and_tiny_meshes() -> None:
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    c = curvatures(v, [[0, 1, 2]])
    for key in PER_VERTEX:
        assert np.isfinite(c[key]).all(), key
    np.testing.assert_allclose(c["H_triangular"], 0.0, atol=1e-15)
    np.testing.assert_allclose(c["normal"], [[0, 0, 1]] * 3)
    collinear = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    c = curvatures(collinear, [[0, 1, 2]])  # only a degenerate face
    assert np.isnan(c["H_triangular"]).all()
    np.testing.assert_array_equal(c["vertex_area"], 0.0)
    assert c["boundary"].all()


def test_no_nan_on_tiny_triangles() -> None:
    v, f = meshes.icosphere(3)
    rng = np.random.default_rng(0)
    # move some vertices almost onto a neighbour: triangles of relative area ~1e-10
    picks = rng.choice(len(f), 40, replace=False)
    v2 = v.copy()
    a, b = f[picks, 0], f[picks, 1]
    v2[a] = v2[b] + 1e-5 * (v2[a] - v2[b])
    for weighting in ("paper", "area"):
        c = curvatures(v2, f, weighting=weighting)
        _finite_where_faces(c, np.ones(len(v2), dtype=bool))


def test_geometry_edges_and_incidence() -> None:
    from lesioncurv.curvature import mesh_geometry

    v, f = meshes.icosphere(1)
    g = mesh_geometry(v, f)
    a, b, c = (v[f[:, k]] for k in range(3))
    np.testing.assert_array_equal(g.edges[:, 0], c - b)
    np.testing.assert_array_equal(g.edges[:, 2], b - a)
    np.testing.assert_allclose(g.face_cross, np.cross(b - a, c - a), atol=1e-14)
    inc = g.vertex_face_incidence()
    assert inc.shape == (len(v), len(f))
    np.testing.assert_array_equal(np.asarray(inc.sum(axis=0)).ravel(), 3.0)
    np.testing.assert_allclose(inc @ g.face_areas / 3.0, g.vertex_areas)
    np.testing.assert_allclose(g.cotangents * g.double_face_areas[:, None], g.corner_dots)
