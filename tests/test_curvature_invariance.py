"""Invariances of the curvature engine (issue 2): rigid motion, relabelling, scaling, flips."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lesioncurv.curvature import curvatures
from phantoms import meshes

SCALAR_H = [
    "H_triangular",
    "H_laplace_beltrami",
    "H_concentrated",
    "H_barycentric",
]
SCALAR_G = ["G_triangular", "G_vertex"]
PAIRS = ["triangular", "laplace_beltrami", "concentrated", "barycentric"]
RULES = ["tip", "angle", "area", "max"]


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def _scalar_keys(c: dict[str, np.ndarray]) -> list[str]:
    return [k for k, v in c.items() if v.ndim == 1]


def _assert_same_scalars(a: dict, b: dict, *, rtol: float = 1e-9) -> None:
    for key in _scalar_keys(a):
        scale = np.nanmax(np.abs(a[key])) or 1.0
        np.testing.assert_allclose(b[key], a[key], rtol=rtol, atol=rtol * scale, err_msg=key)


def _assert_same_directions(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> None:
    dots = np.abs(np.einsum("ij,ij->i", a[mask], b[mask]))
    np.testing.assert_allclose(dots, 1.0, atol=1e-6)


def _anisotropic(c: dict[str, np.ndarray]) -> np.ndarray:
    gap = c["k1_triangular"] - c["k2_triangular"]
    return gap > 0.2 * np.abs(c["H_triangular"]).max()


def _torus() -> tuple[np.ndarray, np.ndarray]:
    return meshes.torus(24, 12, jitter=0.3, seed=4)


def _bumpy_sphere(seed: int = 0, amplitude: float = 0.04) -> tuple[np.ndarray, np.ndarray]:
    return meshes.perturbed(*meshes.icosphere(2), amplitude=amplitude, seed=seed)


MESHES = {"torus": _torus, "bumpy_sphere": _bumpy_sphere}


def _check_rigid(v, f, rot, shift, normals="tip", weighting="paper") -> None:
    a = curvatures(v, f, normals=normals, weighting=weighting)
    b = curvatures(v @ rot.T + shift, f, normals=normals, weighting=weighting)
    _assert_same_scalars(a, b, rtol=1e-8)
    np.testing.assert_allclose(b["normal"], a["normal"] @ rot.T, atol=1e-9)
    _assert_same_directions(
        a["principal_direction"] @ rot.T, b["principal_direction"], _anisotropic(a)
    )


def _check_relabel(v, f, rng, normals="tip", weighting="paper") -> None:
    a = curvatures(v, f, normals=normals, weighting=weighting)
    perm = rng.permutation(len(v))  # new vertex j is old vertex perm[j]
    inverse = np.argsort(perm)
    f2 = inverse[f][rng.permutation(len(f))]
    shift = rng.integers(0, 3, size=len(f2))  # cyclic rotation of each face's corners
    cols = (np.arange(3)[None, :] + shift[:, None]) % 3
    f2 = np.take_along_axis(f2, cols, axis=1)
    b = curvatures(v[perm], f2, normals=normals, weighting=weighting)
    back = {k: val[inverse] for k, val in b.items()}
    _assert_same_scalars(a, back, rtol=1e-10)
    np.testing.assert_allclose(back["normal"], a["normal"], atol=1e-12)
    _assert_same_directions(a["principal_direction"], back["principal_direction"], _anisotropic(a))


def _check_scaling(v, f, s, normals="tip") -> None:
    a = curvatures(v, f, normals=normals)
    b = curvatures(v * s, f, normals=normals)
    for key in _scalar_keys(a):
        power = 2 if key.startswith("G_") else 0 if key == "projected_angle_sum" else 1
        if key == "vertex_area":
            power = -2
        scale = np.abs(a[key]).max()
        np.testing.assert_allclose(b[key] * s**power, a[key], rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(b["normal"], a["normal"], atol=1e-12)


def _check_reversal(v, f, normals="tip", weighting="paper") -> None:
    a = curvatures(v, f, normals=normals, weighting=weighting)
    b = curvatures(v, f[:, ::-1], normals=normals, weighting=weighting)
    for key in SCALAR_H:
        scale = np.abs(a[key]).max()
        np.testing.assert_allclose(b[key], -a[key], rtol=1e-9, atol=1e-9 * scale, err_msg=key)
    for key in [*SCALAR_G, "vertex_area", "projected_angle_sum"]:
        scale = np.abs(a[key]).max()
        np.testing.assert_allclose(b[key], a[key], rtol=1e-9, atol=1e-9 * scale, err_msg=key)
    for name in PAIRS:
        scale = np.abs(a[f"k1_{name}"]).max()
        np.testing.assert_allclose(b[f"k1_{name}"], -a[f"k2_{name}"], atol=1e-9 * scale)
    np.testing.assert_allclose(b["normal"], -a["normal"], atol=1e-12)


@pytest.mark.parametrize("mesh", sorted(MESHES))
@pytest.mark.parametrize("normals", RULES)
def test_rigid_motion(mesh: str, normals: str) -> None:
    v, f = MESHES[mesh]()
    rng = np.random.default_rng(1)
    _check_rigid(v, f, _random_rotation(rng), rng.normal(size=3) * 10, normals=normals)


@pytest.mark.parametrize("mesh", sorted(MESHES))
@pytest.mark.parametrize("weighting", ["paper", "area"])
def test_relabelling_and_corner_rotation(mesh: str, weighting: str) -> None:
    v, f = MESHES[mesh]()
    _check_relabel(v, f, np.random.default_rng(2), weighting=weighting)


@pytest.mark.parametrize("mesh", sorted(MESHES))
@pytest.mark.parametrize("s", [0.01, 3.7])
def test_scaling(mesh: str, s: float) -> None:
    v, f = MESHES[mesh]()
    _check_scaling(v, f, s)


@pytest.mark.parametrize("mesh", sorted(MESHES))
@pytest.mark.parametrize("normals", RULES)
def test_reversing_faces_flips_mean_not_gaussian(mesh: str, normals: str) -> None:
    v, f = MESHES[mesh]()
    _check_reversal(v, f, normals=normals)


def test_methods_subset_gives_identical_values() -> None:
    v, f = _torus()
    full = curvatures(v, f)
    for group in ("triangular", "vertex", "laplace_beltrami", "concentrated", "barycentric"):
        part = curvatures(v, f, methods=[group])
        for key, value in part.items():
            np.testing.assert_array_equal(value, full[key], err_msg=key)
    part = curvatures(v, f, methods=["direction"])
    np.testing.assert_array_equal(part["principal_direction"], full["principal_direction"])
    assert "H_triangular" not in part


def test_area_weighting_differs_only_in_transfer() -> None:
    v, f = _bumpy_sphere(5, 0.08)
    a = curvatures(v, f, weighting="paper")
    b = curvatures(v, f, weighting="area")
    for key in ("G_vertex", "H_laplace_beltrami", "H_concentrated"):
        np.testing.assert_array_equal(a[key], b[key])
    np.testing.assert_array_equal(a["principal_direction"], b["principal_direction"])
    assert not np.allclose(a["H_triangular"], b["H_triangular"])


# ----------------------------------------------------------------- property-based

# derandomize: the same examples on every CI run (400 random ones passed when written)
_settings = settings(
    max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)


@_settings
@given(
    seed=st.integers(0, 2**32 - 1),
    amplitude=st.floats(0.0, 0.06),
    normals=st.sampled_from(RULES),
    weighting=st.sampled_from(["paper", "area"]),
)
def test_property_invariances_bumpy_sphere(
    seed: int, amplitude: float, normals: str, weighting: str
) -> None:
    rng = np.random.default_rng(seed)
    v, f = _bumpy_sphere(seed % 1000, amplitude)
    _check_rigid(v, f, _random_rotation(rng), rng.normal(size=3), normals, weighting)
    _check_relabel(v, f, rng, normals, weighting)
    _check_reversal(v, f, normals, weighting)
    _check_scaling(v, f, float(rng.uniform(0.1, 10.0)), normals)
    c = curvatures(v, f, normals=normals, weighting=weighting)
    assert abs(np.sum(c["G_vertex"] * c["vertex_area"]) - 4 * np.pi) < 1e-9


@_settings
@given(seed=st.integers(0, 2**32 - 1), jitter=st.floats(0.0, 0.45))
def test_property_invariances_jittered_torus(seed: int, jitter: float) -> None:
    rng = np.random.default_rng(seed)
    v, f = meshes.torus(20, 10, jitter=jitter, seed=seed)
    _check_rigid(v, f, _random_rotation(rng), rng.normal(size=3) * 5)
    _check_relabel(v, f, rng)
    _check_reversal(v, f)
    c = curvatures(v, f)
    total = np.sum(c["G_vertex"] * c["vertex_area"])
    # Gauss-Bonnet holds exactly on a closed mesh, also where an umbrella folds in
    # projection (jitter > 0.25 here): inside a closed umbrella Σφ' is taken as 2π.
    assert abs(total) < 1e-9
