"""Curvature engine on analytic surfaces (issue 2): sphere, torus, plane, saddle, cap, lattices."""

from __future__ import annotations

import numpy as np
import pytest

from lesioncurv.curvature import curvatures, face_curvatures, kappa_gaussian, mesh_geometry
from phantoms import meshes

H_KEYS = ("H_triangular", "H_laplace_beltrami", "H_concentrated", "H_barycentric")
G_KEYS = ("G_triangular", "G_vertex")


@pytest.mark.parametrize("radius", [0.5, 3.0, 40.0])
@pytest.mark.parametrize("subdivisions", [2, 4])
def test_icosphere_curvature(radius: float, subdivisions: int) -> None:
    v, f = meshes.icosphere(subdivisions, radius=radius)
    c = curvatures(v, f)
    # Pointwise error of the tip-normal methods does not vanish on the irregular
    # icosphere (normal error O(h) / edge O(h)); it stays below ~3 % (docs/methods.md).
    for key in (*H_KEYS, "k1_triangular", "k2_triangular"):
        np.testing.assert_allclose(c[key] * radius, 1.0, atol=0.03, err_msg=key)
    for key in G_KEYS:
        np.testing.assert_allclose(c[key] * radius**2, 1.0, atol=0.16, err_msg=key)
    # the area-weighted means converge
    w = c["vertex_area"]
    for key in H_KEYS:
        assert abs(np.average(c[key], weights=w) * radius - 1.0) < 0.015, key
    np.testing.assert_array_equal(c["k1_triangular"], c["k2_triangular"])  # umbilic: H² <= G
    np.testing.assert_allclose(c["H_laplace_beltrami"] * radius, 1.0, atol=2e-4)
    radial = v / np.linalg.norm(v, axis=1)[:, None]
    assert np.einsum("ij,ij->i", c["normal"], radial).min() > 0.9999
    np.testing.assert_allclose(c["projected_angle_sum"], 2 * np.pi, atol=1e-12)
    np.testing.assert_allclose(c["vertex_area"].sum(), face_curvatures(v, f)["area"].sum())


def test_max_normals_are_exact_on_a_sphere() -> None:
    v, f = meshes.icosphere(3, radius=2.0)
    c = curvatures(v, f, normals="max")
    np.testing.assert_allclose(c["normal"], v / 2.0, atol=1e-12)
    np.testing.assert_allclose(c["H_triangular"], 0.5, atol=1e-12)
    np.testing.assert_allclose(c["H_barycentric"], 0.5, atol=1e-12)
    # G_t = ω_t/A_t over-estimates by A_sphere-patch/A_t; it converges
    assert np.abs(c["G_triangular"] * 4.0 - 1.0).max() < 0.01


def test_sphere_error_falls_with_refinement_for_converging_methods() -> None:
    errors = []
    for s in (2, 3, 4):
        v, f = meshes.icosphere(s)
        c = curvatures(v, f)
        errors.append(np.abs(c["H_laplace_beltrami"] - 1.0).max())
    assert errors[0] > 2 * errors[1] > 4 * errors[2]


def _torus_errors(n_major: int) -> dict[str, float]:
    v, f = meshes.torus(n_major, n_major // 2)
    c = curvatures(v, f)
    a = meshes.torus_curvature(v)
    out = {}
    for key in (*H_KEYS, *G_KEYS, "k1_triangular", "k2_triangular"):
        truth = a[key.split("_")[0]]
        out[key] = float(np.sqrt(np.mean((c[key] - truth) ** 2)))
    return out


def test_regular_torus_second_order() -> None:
    coarse, fine = _torus_errors(32), _torus_errors(64)
    for key in coarse:
        order = np.log2(coarse[key] / fine[key])
        assert 1.8 < order < 2.2, (key, order)  # observed 1.97-2.0
        assert fine[key] < 0.01, key


def test_torus_principal_directions() -> None:
    v, f = meshes.torus(96, 48, jitter=0.2, seed=3)
    c = curvatures(v, f)
    a = meshes.torus_curvature(v)
    d = c["principal_direction"]
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", d, c["normal"]), 0.0, atol=1e-12)
    angle = np.degrees(np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", d, a["direction"])), 0, 1)))
    assert angle.mean() < 2.0  # observed ~1.1 deg (jittered), 0.06 deg (regular 96x48)
    assert np.percentile(angle, 95) < 5.0
    fc = face_curvatures(v, f)
    centroid = v[f].mean(axis=1)
    fa = meshes.torus_curvature(centroid)
    face_angle = np.degrees(
        np.arccos(
            np.clip(np.abs(np.einsum("ij,ij->i", fc["principal_direction"], fa["direction"])), 0, 1)
        )
    )
    assert face_angle.mean() < 5.0


def test_plane_is_flat() -> None:
    for kind in ("equilateral", "square", "union_jack"):
        v, f = meshes.plane(kind)
        c = curvatures(v, f)
        for key, value in c.items():
            if key.startswith(("H_", "G_")):
                np.testing.assert_allclose(value, 0.0, atol=1e-12, err_msg=key)
            elif key.startswith(("k1_", "k2_")):
                # k = H ± sqrt(H² − G): a roundoff G of -1e-16 becomes |k| ~ 1e-8
                np.testing.assert_allclose(value, 0.0, atol=1e-7, err_msg=key)


def test_saddle_has_negative_gaussian() -> None:
    v, f, centre = meshes.saddle(size=10, spacing=0.05, curvature=1.0)
    c = curvatures(v, f)
    near = np.linalg.norm(v[:, :2], axis=1) < 0.2
    for key in G_KEYS:
        assert (c[key][near] < 0).all(), key
        assert abs(c[key][centre] + 1.0) < 0.05, key
    for key in H_KEYS:
        assert abs(c[key][centre]) < 0.02, key
    assert c["k1_triangular"][centre] == pytest.approx(1.0, abs=0.05)
    assert c["k2_triangular"][centre] == pytest.approx(-1.0, abs=0.05)


def test_open_spherical_cap_boundary() -> None:
    v, f = meshes.spherical_cap(4, radius=2.0, z_min=0.3)
    c = curvatures(v, f)
    counts = np.zeros((v.shape[0],) * 2, dtype=int)
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    np.add.at(counts, (np.minimum(*edges.T), np.maximum(*edges.T)), 1)  # test only
    boundary_edges = np.argwhere(counts == 1)
    boundary = np.zeros(v.shape[0], dtype=bool)
    boundary[boundary_edges.ravel()] = True
    assert boundary.sum() > 10
    assert (c["projected_angle_sum"][boundary] < 2 * np.pi - 0.1).all()
    np.testing.assert_allclose(c["projected_angle_sum"][~boundary], 2 * np.pi, atol=1e-12)
    for key in (*H_KEYS, *G_KEYS, "normal", "principal_direction"):
        assert np.isfinite(c[key]).all(), key
    # Away from the boundary the values are those of the closed sphere; on it the
    # one-sided normals bias triangular H (observed 0.74-1.0 of the truth) but the
    # φ'-weighted transfer keeps it finite, positive and of the right size.
    ring = boundary[f].any(axis=1)
    near = np.zeros(v.shape[0], dtype=bool)
    near[f[ring].ravel()] = True
    np.testing.assert_allclose(c["H_triangular"][~near] * 2.0, 1.0, atol=0.03)
    assert (c["H_triangular"][boundary] * 2.0 > 0.5).all()
    assert (c["H_triangular"][boundary] * 2.0 < 1.5).all()
    np.testing.assert_allclose(c["G_vertex"][~boundary] * 4.0, 1.0, atol=0.16)
    np.testing.assert_allclose(c["H_laplace_beltrami"][~boundary] * 2.0, 1.0, atol=1e-3)


@pytest.mark.parametrize(
    ("mesh", "chi"),
    [
        (lambda: meshes.icosphere(3, radius=7.0), 2),
        (lambda: meshes.torus(40, 20, jitter=0.3, seed=5), 0),
        (lambda: meshes.perturbed(*meshes.icosphere(2), amplitude=0.03, seed=2), 2),
    ],
)
def test_gauss_bonnet_vertex_gaussian(mesh, chi: int) -> None:
    v, f = mesh()
    for normals in ("tip", "angle", "area", "max"):
        c = curvatures(v, f, normals=normals, methods=["vertex"])
        total = float(np.sum(c["G_vertex"] * c["vertex_area"]))
        assert abs(total - 2 * np.pi * chi) < 1e-9, (normals, total)


def test_triangular_mean_equals_literal_eq5() -> None:
    v, f = meshes.perturbed(*meshes.icosphere(2), amplitude=0.05, seed=7)
    g = mesh_geometry(v, f)
    fc = face_curvatures(v, f, geometry=g)
    a, b, c = (v[f[:, k]] for k in range(3))
    na, nb, nc = (g.vertex_normals[f[:, k]] for k in range(3))
    N = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(N, axis=1)
    nt = N / (2 * area)[:, None]
    literal = np.einsum("ij,ij->i", np.cross(nb - na, c - a) + np.cross(b - a, nc - na), nt) / (
        4 * area
    )
    np.testing.assert_allclose(fc["H_triangular"], literal, rtol=1e-10, atol=1e-12)
    # Eq. 3 / 4 literally (arctan of the ratio, with the branch for a negative denominator)
    num = np.einsum("ij,ij->i", na, np.cross(nb, nc))
    den = 1 + (na * nb).sum(1) + (nb * nc).sum(1) + (nc * na).sum(1)
    omega = 2 * np.arctan(num / den) + np.where(den < 0, 2 * np.pi * np.sign(num), 0.0)
    np.testing.assert_allclose(fc["G_triangular"], omega / area, rtol=1e-10, atol=1e-12)

    # Eq. 21 literally: m_a, m_b and D_t as docs/methods.md reads them ("Principal direction")
    def proj(x: np.ndarray) -> np.ndarray:
        x0 = x / np.linalg.norm(x, axis=-1, keepdims=True)
        return np.eye(3) - x0[..., :, None] * x0[..., None, :]

    ma = np.einsum("mij,mj->mi", proj(b - c), a - c)
    ma /= np.einsum("mi,mi->m", ma, a - c)[:, None]
    mb = np.einsum("mij,mj->mi", proj(a - c), b - c)
    mb /= np.einsum("mi,mi->m", mb, b - c)[:, None]
    D = (na - nc)[:, :, None] * ma[:, None, :] + (nb - nc)[:, :, None] * mb[:, None, :]
    P = proj(nt)
    S = P @ D @ P
    S = 0.5 * (S + np.transpose(S, (0, 2, 1)))
    evals, evecs = np.linalg.eigh(S)
    pick = np.argmax(np.abs(evals), axis=1)
    vt = evecs[np.arange(len(f)), :, pick]
    np.testing.assert_allclose(
        np.abs(np.einsum("ij,ij->i", vt, fc["principal_direction"])), 1.0, atol=1e-8
    )
    np.testing.assert_allclose(0.5 * np.trace(S, axis1=1, axis2=2), fc["H_triangular"], atol=1e-10)


def test_normal_rules_follow_spec() -> None:
    v, f = meshes.perturbed(*meshes.icosphere(2), amplitude=0.05, seed=11)
    g_angle = mesh_geometry(v, f, normals="angle")
    g_tip0 = mesh_geometry(v, f, normals="tip", normal_iterations=0)
    np.testing.assert_array_equal(g_angle.vertex_normals, g_tip0.vertex_normals)
    g_tip = mesh_geometry(v, f, normals="tip", normal_iterations=1)
    # n = (Σ φ'(n⁰) n_t)⁰ and φ' of the result is measured against n
    num = np.zeros((len(v), 3))
    for k in range(3):  # test-only reference assembly
        np.add.at(num, f[:, k], g_tip0.projected_tip_angles[:, k, None] * g_tip.face_normals)
    np.testing.assert_allclose(g_tip.vertex_normals, num / np.linalg.norm(num, axis=1)[:, None])
    assert not np.allclose(g_tip.vertex_normals, g_tip0.vertex_normals, atol=1e-8, rtol=0)
    g_area = mesh_geometry(v, f, normals="area")
    num = np.zeros((len(v), 3))
    for k in range(3):
        np.add.at(num, f[:, k], g_area.face_cross)
    np.testing.assert_allclose(g_area.vertex_normals, num / np.linalg.norm(num, axis=1)[:, None])


# ---------------------------------------------------------------- paper Sec. 3.1 lattices

LATTICES = ("equilateral", "square", "union_jack")


def _w(c: dict[str, np.ndarray], p: int) -> dict[str, float]:
    lb = c["H_laplace_beltrami"][p]
    kv = kappa_gaussian(c["G_vertex"][p])
    return {
        "H_triangular": c["H_triangular"][p] / lb,
        "H_barycentric": c["H_barycentric"][p] / lb,
        "H_concentrated": c["H_concentrated"][p] / lb,
        "G_triangular": kappa_gaussian(c["G_triangular"][p]) / kv,
    }


@pytest.mark.parametrize("kind", LATTICES)
def test_lattice_smooth_apex_undamped(kind: str) -> None:
    v, f, p = meshes.apex(kind, radius=20.0)
    c = curvatures(v, f)
    w = _w(c, p)
    for key in ("H_triangular", "H_barycentric", "H_concentrated"):
        assert w[key] == pytest.approx(1.0, abs=0.03), key
    assert w["G_triangular"] == pytest.approx(1.0, abs=0.2)  # 1.00 (valence 6), 1.16 (valence 8)
    assert c["H_laplace_beltrami"][p] == pytest.approx(1 / 20.0, rel=0.01)


@pytest.mark.parametrize("kind", LATTICES)
@pytest.mark.parametrize("height", [0.05, 0.3])
def test_lattice_single_pike_partially_damped(kind: str, height: float) -> None:
    v, f, p = meshes.pike(kind, height=height)
    c = curvatures(v, f)
    w = _w(c, p)
    for key in ("H_triangular", "H_barycentric", "G_triangular"):
        assert 0.05 < w[key] < 0.5, (key, w[key])  # measured 0.16-0.20
    assert w["H_concentrated"] == pytest.approx(1.0, abs=0.1)
    # the undamped references see the pike at full strength: G_vertex > 0, H_LB > 0
    assert c["G_vertex"][p] > 0 and c["H_laplace_beltrami"][p] > 0


@pytest.mark.parametrize("kind", ["square", "union_jack"])
@pytest.mark.parametrize("height", [0.05, 0.3])
def test_lattice_egg_crate_fully_damped(kind: str, height: float) -> None:
    v, f, _ = meshes.egg_crate(kind, height=height, size=6)
    c = curvatures(v, f)
    fc = face_curvatures(v, f)
    # interior: the whole 1-ring is interior, so every face around the vertex
    # has three vertical normals (boundary normals are not vertical)
    inner = np.abs(v[:, :2]).max(axis=1) <= 6 - 2
    for key in ("H_triangular", "G_triangular", "k1_triangular", "k2_triangular"):
        assert np.abs(c[key][inner]).max() < 1e-12, key
    assert np.abs(c["H_barycentric"][inner]).max() < 1e-12
    np.testing.assert_allclose(
        c["normal"][inner], np.tile([0.0, 0.0, 1.0], (inner.sum(), 1)), atol=1e-15
    )
    assert np.abs(c["H_laplace_beltrami"][inner]).min() > 0.05
    interior_faces = inner[f].all(axis=1)
    assert np.abs(fc["H_triangular"][interior_faces]).max() < 1e-12
